"""Single closed-loop runs of the benchmark and the MPC's step times over one of them."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from needlebot.bench.params import MPC_CONTROLLER, BenchError, BenchParams
from needlebot.controllers import registry
from needlebot.experiment.assemble import make_context, make_plant
from needlebot.experiment.spec import ExperimentConfig
from needlebot.identification.arx import PlantModel
from needlebot.loop import run_loop
from needlebot.loop.reference import paper_sines, sample_times


def _reference(params: BenchParams, n_steps: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(reference (n_steps, 4) m, start q (4,) m, duration s) of a run of ``n_steps`` samples."""
    duration = (n_steps - 1) * params.ts_s
    ref = paper_sines(sample_times(duration, params.ts_s), params.amplitude_m, params.clip_m)
    q0 = np.clip(
        ref[0] + np.asarray(params.start_offset_m, dtype=float), -params.clip_m, params.clip_m
    )
    return ref, q0, duration


def _mpc_settings(params: BenchParams, **extra: Any) -> dict[str, Any]:
    return {
        "np_steps": params.np_steps,
        "nc_steps": params.nc_steps,
        "max_motor_speed_rad_s": params.max_motor_speed_rad_s,
        **extra,
    }


def _run(
    cfg: ExperimentConfig,
    model: PlantModel | None,
    name: str,
    settings: dict[str, Any],
    params: BenchParams,
    n_steps: int,
    ctrl=None,
):
    """One closed-loop run of ``n_steps`` samples on a fresh plant; returns
    (controller, log, (wall time, CPU time of this process) of run_loop in s). ``ctrl`` reuses
    a (warmed-up) controller."""
    plant = make_plant(cfg)
    if ctrl is None:
        ctx = make_context(cfg, plant, model, 0.0)
        ctrl = registry.create(name, ctx, **settings)
    ref, q0, duration = _reference(params, n_steps)
    loop = dataclasses.replace(cfg.loop, duration_s=duration, command_delay_ms=0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    log = run_loop(plant, ctrl, ref, loop, q0_m=q0)
    return ctrl, log, (time.perf_counter() - t0, time.process_time() - c0)


def _warm(cfg, model, name, settings, params):
    """A controller built and run for ``warmup_steps`` (or 2) steps."""
    ctrl, _, _ = _run(cfg, model, name, settings, params, max(params.warmup_steps, 2))
    return ctrl


def summarise_us(times_s: np.ndarray) -> dict[str, float]:
    """{"median", "p99", "max"} of step times given in s, in µs."""
    t = np.asarray(times_s, dtype=float) * 1e6
    if t.size == 0:
        raise BenchError("no step times to summarise")
    return {
        "median": float(np.median(t)),
        "p99": float(np.percentile(t, 99)),
        "max": float(t.max()),
    }


def time_mpc(
    cfg: ExperimentConfig,
    model: PlantModel,
    params: BenchParams,
    backend: str,
    n_steps: int | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """Step times (µs) of the MPC with QP back end ``backend`` over ``n_steps`` (default
    ``params.steps``) closed-loop steps, plus the bound activity of the run.

    Returns {"median", "p99", "max" (µs), "mean" (µs), "steps", "constrained_fraction" (steps
    whose planned moves hit a bound, so a QP was solved), "first_move_at_du_bound_fraction"
    (steps whose applied move is at the Δu bound), "qp_solves", "fallbacks"}.
    """
    n = params.steps if n_steps is None else n_steps
    settings = _mpc_settings(params, backend=backend, **extra)
    ctrl = _warm(cfg, model, MPC_CONTROLLER, settings, params)
    ctrl, log, _ = _run(cfg, model, MPC_CONTROLLER, settings, params, n, ctrl=ctrl)
    times = np.asarray(ctrl.step_times_s)
    stats = ctrl.stats()
    steps = max(float(stats["steps"]), 1.0)
    du = np.abs(np.diff(log.command_sent_rad, axis=0))
    du_max = params.max_motor_speed_rad_s * params.ts_s
    at_bound = np.any(du >= du_max * (1 - 1e-9), axis=1)
    return {
        **summarise_us(times),
        "mean": float(times.mean() * 1e6),
        "steps": int(len(times)),
        "constrained_fraction": float(stats["constrained_steps"]) / steps,
        "first_move_at_du_bound_fraction": float(at_bound.mean()) if len(at_bound) else 0.0,
        "qp_solves": int(stats["qp_solves"]),
        "fallbacks": int(stats["fallbacks"]),
        "_commands": log.command_sent_rad,
    }
