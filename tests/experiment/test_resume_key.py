"""A case's resume key holds what its result depends on beyond the file: the controller's
settings defaults and its preset (a new default must not resume results of the old one)."""

from __future__ import annotations

from pathlib import Path

from needlebot.experiment.assemble import case_setup, controller_defaults
from needlebot.experiment.spec import cases, load_experiment

STEP_REACH = Path(__file__).resolve().parents[2] / "experiments" / "step_reach.toml"


def test_the_key_holds_the_controllers_defaults_and_preset():
    mpc, paper = controller_defaults("mpc"), controller_defaults("mpc-paper")
    assert "initial_delay_ms" in mpc["settings_type"] and mpc["preset"] == {}
    assert paper["preset"]["delay_compensation"] == "off" and mpc != paper
    cfg = load_experiment(STEP_REACH)
    case = next(c for c in cases(cfg) if c.label == "mpc")
    assert case_setup(cfg, case).key_data()["controller_defaults"] == mpc


def test_a_new_default_changes_the_key():
    from dataclasses import dataclass

    from needlebot.controllers import registry

    @dataclass(frozen=True)
    class Old:
        gain: float = 1.0

    @dataclass(frozen=True)
    class New:
        gain: float = 2.0

    def factory(context, **settings):  # never built here
        raise AssertionError

    try:
        registry.register("key-test", factory, settings_type=Old)
        old = controller_defaults("key-test")
        registry.register("key-test", factory, settings_type=New, replace=True)
        assert controller_defaults("key-test") != old
        assert old["settings_type"] == {"gain": 1.0}
    finally:
        registry.unregister("key-test")
