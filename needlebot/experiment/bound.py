"""How fast a sweep could go: the physics-only rate of this machine and the bound it sets.

The sweep cannot run faster than its physics: ``simulated_s`` of MuJoCo over ``workers``
parallel workers at ``physics_only_rtf`` simulated seconds per wall second each takes
``physics_bound_s = simulated_s / (physics_only_rtf * workers)``; the ``efficiency`` of a run
is that bound over its runs' wall time (1: nothing but physics; the rest is the controllers,
the loop, the link, start-up and writing).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from needlebot.experiment.assemble import CaseSetup, make_plant
from needlebot.experiment.spec import ExperimentConfig

#: Wall time of the physics-only probe (s) and the simulated time of each of its rounds (s).
PROBE_S = 1.0
PROBE_ROUND_S = 0.25


def physics_only_rtf(cfg: ExperimentConfig, probe_s: float = PROBE_S) -> float:
    """Simulated seconds per wall second of the experiment's nominal plant, the command held,
    stepped one control period per call (as ``needlebot bench``'s physics_only), for about
    ``probe_s`` of wall time: the fastest of its rounds (a shared machine's load only adds
    time)."""
    plant = make_plant(cfg)
    plant.reset(np.zeros(4))
    n_sub = max(int(round(cfg.loop.ts_s / plant.timestep_s)), 1)
    periods = max(int(round(PROBE_ROUND_S / cfg.loop.ts_s)), 1)
    plant.step(n_sub)  # warm-up
    best = 0.0
    end = time.perf_counter() + probe_s
    while True:
        t0 = time.perf_counter()
        for _ in range(periods):
            plant.step(n_sub)
        now = time.perf_counter()
        best = max(best, periods * n_sub * plant.timestep_s / (now - t0))
        if now >= end:
            return best


def simulated_s(setups: Sequence[CaseSetup], samples: Sequence[int]) -> float:
    """Seconds of physics the cases simulated: each its lead-in and its logged samples (a case
    that stopped early counts what it ran)."""
    total = 0.0
    for setup, n in zip(setups, samples, strict=True):
        loop = setup.loop_params()
        total += loop.lead_in_s + max(n - 1, 0) * loop.ts_s
    return total


def bound(sim_s: float, rtf: float, workers: int, runs_s: float) -> dict[str, Any]:
    """timing.json's figures: ``simulated_s``, ``physics_only_rtf``, ``workers``,
    ``physics_bound_s`` and ``efficiency`` (None when nothing ran)."""
    bound_s = sim_s / (rtf * max(workers, 1)) if rtf > 0 else None
    efficiency = bound_s / runs_s if bound_s is not None and sim_s > 0 and runs_s > 0 else None
    return {
        "simulated_s": sim_s,
        "physics_only_rtf": rtf,
        "workers": workers,
        "physics_bound_s": bound_s,
        "efficiency": efficiency,
    }


def bound_text(figures: dict[str, Any], runs_s: float) -> str:
    """One line for the run's summary."""
    if figures["efficiency"] is None:
        return "physics bound: nothing simulated in this run (every case resumed)"
    return (
        f"physics bound: {figures['simulated_s']:.0f} s simulated / "
        f"({figures['physics_only_rtf']:.0f}x real time physics-only x {figures['workers']} "
        f"workers) = {figures['physics_bound_s']:.1f} s; runs took {runs_s:.1f} s: "
        f"efficiency {figures['efficiency']:.2f}"
    )
