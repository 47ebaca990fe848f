"""Identification experiments on the physics plant: drive the motor-angle commands through the
closed loop's one stepping path (:func:`needlebot.loop.run_loop`, with the commands as a
:class:`CommandSchedule` controller) and record the encoders at the control period.

Timing: at t_k the encoders are read (y(k)), then the command u(k) is applied and held for one
control period Ts (``Ts / timestep`` physics steps). So u(k) first shows in y(k+1): nk >= 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from needlebot.controllers.base import Measurement
from needlebot.core.errors import UserError
from needlebot.identification.arx import AXIS_NAMES
from needlebot.identification.estimation import IdentificationDataError
from needlebot.loop import LoopParams, run_loop


@dataclass(frozen=True, eq=False)
class IdentificationData:
    """One recorded experiment, sampled at ``ts_s``.

    Attributes:
        t_s: (N,) sample times (s).
        u: (N, 4) commanded motor angles (rad), axis order (x_a, y_a, x_b, y_b).
        y: (N, 4) encoder readings of the block positions (m), quantised and noisy.
        y_true: (N, 4) noise-free block positions from the simulation (m).
        ts_s: sample time (s).
        signal: the input signal kind.
    """

    t_s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    ts_s: float
    signal: str

    @property
    def n_samples(self) -> int:
        return len(self.t_s)

    def split(self, validation_fraction: float) -> int:
        """Index of the first held-out sample when the last ``validation_fraction`` is held out."""
        if not 0 < validation_fraction < 1:
            raise UserError(f"validation_fraction must be in (0, 1), got {validation_fraction!r}")
        return int(round(self.n_samples * (1.0 - validation_fraction)))


class CommandSchedule:
    """An open-loop "controller" that sends row k of ``u_rad`` (N, 4) at control instant k."""

    name = "excitation"
    preview_steps = 1

    def __init__(self, u_rad: np.ndarray) -> None:
        self._u = u_rad
        self._k = 0

    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        self._k = 0

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        u = self._u[self._k]
        self._k += 1
        return u

    def stats(self) -> dict[str, float]:
        return {}


def plant_limits(plant: Any) -> tuple[np.ndarray, np.ndarray]:
    """(u_min, u_max) (4,) motor-angle limits (rad) of ``plant`` (its blocks' travel)."""
    lo, hi = (np.asarray(v, dtype=float).reshape(4) for v in plant.u_limits_rad())
    if np.any(hi <= lo):
        raise UserError(f"plant motor-angle limits are empty: {lo} .. {hi}")
    return lo, hi


def steps_per_sample(plant: Any, ts_s: float) -> int:
    """Physics steps per control period; ``ts_s`` must be a whole multiple of the time step."""
    dt = float(plant.timestep_s)
    n = int(round(ts_s / dt))
    if n < 1 or abs(n * dt - ts_s) > 1e-9 * max(ts_s, 1.0):
        raise UserError(f"control period {ts_s} s is not a multiple of the physics step {dt} s")
    return n


def collect(
    plant: Any, u: np.ndarray, ts_s: float, travel_margin: float = 0.05, signal: str = ""
) -> IdentificationData:
    """Drive ``plant`` from rest at the centre of the travel with the commands ``u`` (N, 4) rad,
    one row per control period ``ts_s``, and record the encoders.

    Raises :class:`IdentificationDataError` when a command leaves the plant's limits or a block
    comes within ``travel_margin`` (fraction of its travel) of an end stop: identification
    data must not contain end-stop contacts.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != 4 or len(u) < 2:
        raise UserError(f"u must have shape (N, 4) with N >= 2, got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise IdentificationDataError("u contains NaN or inf")
    lo, hi = plant_limits(plant)
    for i, name in enumerate(AXIS_NAMES):
        if u[:, i].min() < lo[i] or u[:, i].max() > hi[i]:
            raise IdentificationDataError(
                f"excitation of {name} spans {u[:, i].min():.2f}..{u[:, i].max():.2f} rad, beyond "
                f"the plant's limits {lo[i]:.2f}..{hi[i]:.2f} rad"
            )
    steps_per_sample(plant, ts_s)
    m_per_rad = float(plant.m_per_rad)
    centre_m = 0.5 * (lo + hi) * m_per_rad
    travel_m = 0.5 * (hi - lo) * m_per_rad
    n = len(u)
    loop = LoopParams(ts_s=ts_s, duration_s=(n - 1) * ts_s)
    log = run_loop(plant, CommandSchedule(u), np.tile(centre_m, (n, 1)), loop, q0_m=centre_m)
    t, y, y_true = log.t_s[:n], log.measured_m[:n], log.blocks_m[:n]
    excursion = np.max(np.abs(y_true - centre_m), axis=0)
    for i, name in enumerate(AXIS_NAMES):
        if excursion[i] > (1.0 - travel_margin) * travel_m[i]:
            raise IdentificationDataError(
                f"block {name} reached {excursion[i] * 1e3:.2f} mm from centre, within "
                f"{travel_margin:.0%} of its end stop at {travel_m[i] * 1e3:.2f} mm: "
                "reduce the excitation amplitude"
            )
    return IdentificationData(t - t[0], u.copy(), y, y_true, float(ts_s), signal)
