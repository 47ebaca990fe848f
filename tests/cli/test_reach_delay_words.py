"""``needlebot reach`` over a link that loses every command: no echo reaches the controller, so
the report says it kept the delay it started from instead of claiming it learned one."""

from __future__ import annotations

import json

import pytest

from needlebot.cli import main


@pytest.fixture(autouse=True)
def cache(model_cache):
    return model_cache


@pytest.mark.slow
def test_a_link_that_loses_every_command_learns_no_delay(capsys):
    rc = main(["reach", "--tip-mm=5,3,-48", "--loss=1.0", "--duration-s=0.3", "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and res["link"]["commands_lost"] == res["link"]["commands_sent"]
    assert res["delay_learned"] is False and res["delay_estimate_ms"] == 500.0
    rc = main(["reach", "--tip-mm=5,3,-48", "--loss=1.0", "--duration-s=0.3"])
    out = capsys.readouterr().out
    assert "learned" not in out and "no echo reached the controller" in out
    assert "kept the 500 ms it started from" in out


def test_a_link_that_delivers_says_the_delay_was_learned(capsys):
    rc = main(["reach", "--tip-mm=5,3,-48", "--delay-ms=100", "--duration-s=0.6"])
    out = capsys.readouterr().out
    assert rc == 0 and "the controller learned a" in out and "from the link's echoes" in out
