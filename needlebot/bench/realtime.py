"""The real-time factors of the benchmark: the physics alone and the closed loop with the MPC
and the PID, measured in turn, round after round, on one CPU."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from needlebot.bench.mpc_timing import _mpc_settings, _reference, _run, _warm
from needlebot.bench.params import MPC_CONTROLLER, PID_CONTROLLER, BenchParams
from needlebot.experiment.assemble import make_plant
from needlebot.experiment.spec import ExperimentConfig
from needlebot.identification.arx import PlantModel


@contextmanager
def pinned_to_one_cpu() -> Iterator[int | None]:
    """Run the block on one CPU (the highest this process may use), as benchmark harnesses
    do: the scheduler then cannot move the process between cores in some rounds and not in
    others. Yields the CPU, or None where affinity cannot be set; restores it afterwards."""
    get = getattr(os, "sched_getaffinity", None)
    set_ = getattr(os, "sched_setaffinity", None)
    if get is None or set_ is None:
        yield None
        return
    allowed = get(0)
    cpu = max(allowed)
    try:
        set_(0, {cpu})
    except OSError:
        yield None
        return
    try:
        yield cpu
    finally:
        set_(0, allowed)


def realtime_factors(
    cfg: ExperimentConfig, model: PlantModel | None, params: BenchParams
) -> dict[str, dict[str, Any]]:
    """{"physics_only" | "mpc" | "pid": {"factor", "factors", "cpu_factor", ...}}: simulated
    seconds per wall second (and per CPU second of this process) of the physics alone (the same
    plant and start as the closed-loop runs, the command held, stepped one control period per
    call: no controller, no loop) and of whole closed-loop runs (``run_loop``, physics included,
    no rendering) with the MPC and the PID, each of ``params.realtime_duration_s``. The three
    are measured in turn, round after round (``params.realtime_repeats`` rounds, after one
    warm-up of each), so that they share the machine's load. Each factor is that of its fastest
    round (a shared machine's load only ever slows a run down); the ratios to the physics are
    of those, and also the medians of the ratios within a round. The runs are pinned to one
    CPU (:func:`pinned_to_one_cpu`); ``out["physics_only"]["pinned_cpu"]`` says which."""
    with pinned_to_one_cpu() as cpu:
        out = _realtime_rounds(cfg, model, params)
    out["physics_only"]["pinned_cpu"] = cpu
    return out


def _realtime_rounds(
    cfg: ExperimentConfig, model: PlantModel | None, params: BenchParams
) -> dict[str, dict[str, Any]]:
    plant = make_plant(cfg)
    _, q0, _ = _reference(params, 2)
    n_sub = int(round(params.ts_s / plant.timestep_s))
    periods = int(round(params.realtime_duration_s / params.ts_s))

    def physics() -> tuple[float, float, float]:
        plant.reset(q0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(periods):
            plant.step(n_sub)
        return periods * params.ts_s, time.perf_counter() - t0, time.process_time() - c0

    n = periods + 1
    loops = {"mpc": (MPC_CONTROLLER, _mpc_settings(params)), "pid": (PID_CONTROLLER, {})}
    ctrls = {k: _warm(cfg, model, name, st, params) for k, (name, st) in loops.items()}

    def closed(key: str) -> tuple[float, float, float]:
        name, st = loops[key]
        _, log, (wall, cpu) = _run(cfg, model, name, st, params, n, ctrl=ctrls[key])
        return (len(log.t_s) - 1) * params.ts_s, wall, cpu

    measure = {"physics_only": physics, "mpc": lambda: closed("mpc"), "pid": lambda: closed("pid")}
    for fn in measure.values():  # warm-up round
        fn()
    runs: dict[str, list[tuple[float, float, float]]] = {k: [] for k in measure}
    for _ in range(params.realtime_repeats):
        for key, fn in measure.items():
            runs[key].append(fn())
    out: dict[str, dict[str, Any]] = {}
    _, base_wall, base_cpu = np.array(runs["physics_only"]).T
    best = {}
    for key, rows in runs.items():
        sim, wall, cpu = np.array(rows).T  # (rounds,) each
        # The fastest round: the load of a shared machine only ever adds time to a run.
        best[key] = (float(np.max(sim / wall)), float(np.max(sim / cpu)))
        out[key] = {
            "factor": best[key][0],
            "cpu_factor": best[key][1],
            "factors": (sim / wall).tolist(),
            "median_factor": float(np.median(sim / wall)),
        }
        if key != "physics_only":
            out[key].update(
                simulated_s=float(sim[0]),
                wall_s=float(np.min(wall)),
                vs_physics_only=best[key][0] / best["physics_only"][0],
                vs_physics_only_cpu=best[key][1] / best["physics_only"][1],
                # paired: the physics-only run of the same round over this one (equal sim time)
                vs_physics_only_paired_median=float(np.median(base_wall / wall)),
                vs_physics_only_cpu_paired_median=float(np.median(base_cpu / cpu)),
            )
    return out
