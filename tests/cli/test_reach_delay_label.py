"""``reach`` says the controller learned a delay only when it measured one: with every command
lost (``--loss 1.0``) it says it predicted with its starting delay."""

from __future__ import annotations

import json

import pytest

from needlebot.cli import main
from needlebot.cli.reach import _delay_note


def test_the_label_says_learned_only_for_a_measured_delay():
    assert _delay_note(250.0, True) == "; the controller learned a 250 ms delay"
    unmeasured = _delay_note(300.0, False)
    assert "learned" not in unmeasured and "measured no delay" in unmeasured
    assert "starting 300 ms" in unmeasured
    assert _delay_note(None, False) == ""


@pytest.mark.slow
def test_reach_with_every_command_lost_does_not_claim_a_learned_delay(model_cache, capsys):
    args = ["reach", "--tip-mm=2,0,-50", "--duration-s", "0.5", "--delay-ms", "100"]
    assert main([*args, "--loss", "1.0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["link"]["commands_lost"] == out["link"]["commands_sent"] > 0
    assert out["delay_measured"] is False
    assert main([*args, "--loss", "1.0"]) == 0
    text = capsys.readouterr().out
    assert "learned" not in text and "measured no delay" in text
    assert main(args) == 0  # no loss: the delay is measured and learned
    assert "the controller learned a" in capsys.readouterr().out
