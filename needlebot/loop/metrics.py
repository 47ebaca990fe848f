"""Figures of merit computed from a run's log (SI in, the unit in each name out)."""

from __future__ import annotations

import numpy as np

from needlebot.kinematics import Geometry
from needlebot.loop.log import LoopLog, solver_metrics, tracking_metrics

__all__ = ["solver_metrics", "tracking_metrics"]  # defined beside LoopLog.metrics


def tip_errors_m(log: LoopLog, tip_target_m: np.ndarray) -> np.ndarray:
    """(N,) distance of the physics tip from a fixed target (m)."""
    return np.linalg.norm(log.tip_m - np.asarray(tip_target_m)[None, :], axis=1)


def settling_time_s(t_s: np.ndarray, error: np.ndarray, tolerance: float) -> float:
    """First time after which ``error`` (N,) stays within ``tolerance``; NaN if it never does."""
    outside = np.flatnonzero(np.abs(error) > tolerance)
    if len(outside) == 0:
        return float(t_s[0])
    if outside[-1] == len(error) - 1:
        return float("nan")
    return float(t_s[outside[-1] + 1])


def step_metrics(
    log: LoopLog,
    tip_target_m: np.ndarray,
    settle_tolerance_m: float = 0.05e-3,
) -> dict[str, float]:
    """Step-response figures of a reach: settling time (s) of the tip into ``settle_tolerance_m``,
    overshoot (%) of the tip along the move direction, and the final (static) tip error (mm)."""
    tip_target = np.asarray(tip_target_m, dtype=float)
    err = tip_errors_m(log, tip_target)
    start = log.tip_m[0]
    move = tip_target - start
    dist = float(np.linalg.norm(move))
    if dist > 1e-9:
        progress = (log.tip_m - start) @ (move / dist)
        overshoot = max(0.0, float(np.max(progress) - dist)) / dist * 100.0
    else:
        overshoot = 0.0
    return {
        "settle_time_s": settling_time_s(log.t_s, err, settle_tolerance_m),
        "overshoot_pct": overshoot,
        "static_tip_error_mm": float(err[-1] * 1e3),
        "move_mm": dist * 1e3,
    }


def static_tip_error_mm(log: LoopLog, geometry: Geometry, from_s: float) -> float:
    """The static tip error (mm): the largest distance of the physics tip from the reference's
    tip over the samples at ``t >= from_s`` (s) (a stretch where the reference is at rest)."""
    keep = log.t_s >= from_s - 1e-9
    if not keep.any():
        raise ValueError(f"no sample at t >= {from_s:g} s (the run ends at {log.t_s[-1]:g} s)")
    err = np.linalg.norm(log.tip_m[keep] - geometry.forward(log.reference_m[keep]), axis=1)
    return float(np.max(err) * 1e3)


def cold_start_floor_std_cm(reference_m: np.ndarray, ts_s: float, delay_s: float) -> float:
    """The physical floor of Table 1's figure without a lead-in (cm): the std (N - 1) of the y_a
    error if the block stays at its start at every sample up to and including t = ``delay_s``
    (the first command takes effect at t = delay_s, so nothing has moved the block by then) and
    tracks the reference (N, 4) (m, rows ``ts_s`` apart) exactly after it."""
    ya = np.asarray(reference_m, dtype=float)[:, 1]
    t = np.arange(len(ya)) * ts_s
    err = np.where(t <= delay_s + 1e-9, ya - ya[0], 0.0)
    return float(np.std(err, ddof=1) * 100.0)
