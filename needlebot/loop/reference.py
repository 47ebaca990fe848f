"""Reference trajectories for the block coordinates, sampled at the control period.

A reference is an array ``(N, 4)`` of desired block positions (m), row ``k`` at ``t = k * Ts``,
axis order (x_a, y_a, x_b, y_b). The loop holds the last row for any preview past the end.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry


def sample_times(duration_s: float, ts_s: float) -> np.ndarray:
    """Sample instants 0, Ts, ..., duration (inclusive): ``round(duration / Ts) + 1`` of them."""
    if ts_s <= 0 or not np.isfinite(ts_s):
        raise UserError(f"control period must be positive, got {ts_s} s")
    if duration_s <= 0 or not np.isfinite(duration_s):
        raise UserError(f"duration must be positive, got {duration_s} s")
    n = int(round(duration_s / ts_s)) + 1
    return np.arange(n) * ts_s


def paper_sines(
    t_s: np.ndarray | None = None,
    amplitude_m: float = 0.0185,
    clip_m: float = 0.02,
    *,
    duration_s: float | None = None,
    ts_s: float = 0.01,
) -> np.ndarray:
    """The paper's §5 references (SPEC §6): x_a = A sin t, y_a = A sin 2t, x_b = A sin(t + pi),
    y_b = A sin(2t + pi), clipped to +-clip_m. Sampled at the times ``t_s`` (s), or every
    ``ts_s`` over ``duration_s`` (s). Returns (N, 4) (m)."""
    if (t_s is None) == (duration_s is None):
        raise UserError("paper_sines needs either the sample times t_s or a duration_s")
    t = sample_times(duration_s, ts_s) if duration_s is not None else np.asarray(t_s, float)
    ref = amplitude_m * np.column_stack(
        [np.sin(t), np.sin(2 * t), np.sin(t + np.pi), np.sin(2 * t + np.pi)]
    )
    return np.clip(ref, -clip_m, clip_m)


def hold(q_m: ArrayLike, n: int) -> np.ndarray:
    """A constant reference: ``q_m`` (4,) repeated ``n`` times -> (n, 4)."""
    q = np.asarray(q_m, dtype=float)
    if q.shape != (4,):
        raise UserError(f"block coordinates must have 4 values, got shape {q.shape}")
    return np.tile(q, (n, 1))


def check_reference(ref: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Validate a reference array: shape (N, 4), finite, within travel. Returns it as float."""
    ref = np.asarray(ref, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 4:
        raise UserError(f"reference must have shape (N, 4), got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        k = int(np.flatnonzero(~np.all(np.isfinite(ref), axis=1))[0])
        raise UserError(f"reference is not finite at sample {k}")
    over = np.abs(ref) > geometry.q_max + 1e-12
    if over.any():
        k, i = map(int, np.argwhere(over)[0])
        raise UserError(
            f"reference exceeds travel at sample {k}: {geometry.travel_violation(ref[k])}"
        )
    return ref
