"""The physics bound of a sweep: the physics-only probe, the simulated seconds, the efficiency."""

from __future__ import annotations

import dataclasses

import pytest

from needlebot.experiment.assemble import case_setup
from needlebot.experiment.bound import bound, bound_text, physics_only_rtf, simulated_s
from needlebot.experiment.spec import ControllerSpec, ExperimentConfig, cases
from needlebot.loop import LoopParams


def _cfg() -> ExperimentConfig:
    return ExperimentConfig(
        name="b",
        controllers=(ControllerSpec(label="pid"),),
        delays_ms=(0.0, 50.0),
        loop=LoopParams(duration_s=2.0, lead_in_s=0.5),
    )


def test_probe_is_faster_than_real_time_and_takes_its_time() -> None:
    import time

    t0 = time.perf_counter()
    rtf = physics_only_rtf(_cfg(), probe_s=0.3)
    assert 0.3 <= time.perf_counter() - t0 < 5.0
    assert rtf > 1.0  # MuJoCo steps this plant many times faster than real time


def test_simulated_seconds_count_the_lead_in_and_the_samples_run() -> None:
    cfg = _cfg()
    setups = [case_setup(cfg, c) for c in cases(cfg)]
    assert simulated_s(setups, [201, 201]) == pytest.approx(2 * (0.5 + 2.0))
    assert simulated_s(setups, [201, 11]) == pytest.approx(0.5 + 2.0 + 0.5 + 0.1)  # stopped early
    no_lead = [
        dataclasses.replace(s, loop=dataclasses.replace(s.loop, lead_in_s=0.0)) for s in setups
    ]
    assert simulated_s(no_lead, [201, 201]) == pytest.approx(4.0)


def test_bound_and_efficiency() -> None:
    figures = bound(sim_s=2000.0, rtf=80.0, workers=2, runs_s=50.0)
    assert figures["physics_bound_s"] == pytest.approx(12.5)
    assert figures["efficiency"] == pytest.approx(0.25)
    assert "efficiency 0.25" in bound_text(figures, 50.0)
    nothing = bound(sim_s=0.0, rtf=80.0, workers=2, runs_s=0.1)  # every case resumed
    assert nothing["efficiency"] is None and "resumed" in bound_text(nothing, 0.1)
