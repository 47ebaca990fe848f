"""PID per axis on block position, with a filtered derivative, output limits and anti-windup.

Per axis, with the error ``e = r - y`` (m) and ``ρ = m_per_rad``:

- ``form = "position"`` (default): the commanded block position is
  ``p = f r + Kp e + Ki ∫e dt + Kd dy_f/dt`` (m), the command ``u = p / ρ`` (rad), with the
  feed-forward ``f`` = 1 or 0 (``feedforward``). Units: Kp dimensionless (m/m), Ki 1/s, Kd s.
- ``form = "velocity"``: the same sum is a commanded block *speed* (m/s) that the controller
  integrates into the command, ``p(k) = p(k-1) + Ts (Kp e + Ki ∫e dt + Kd de_f/dt)``. Units: Kp
  1/s, Ki 1/s², Kd dimensionless.

The derivative acts on the measurement (``derivative_on = "measurement"``, no kick at a
reference step; its sign is flipped so that Kd > 0 damps) or on the error, through a first-order
low-pass of time constant ``derivative_tau_s`` (backward Euler). The command is clipped to the
travel ``u_min/u_max``. Anti-windup: ``"clamp"`` (conditional integration: the integrator
freezes while the output is saturated and the error drives it further) or
``"back-calculation"`` (the integrator is bled by ``tracking_gain_per_s`` times the saturation
excess, never past zero; ``"none"`` for comparison).

Tuning the gains against the physics is ``needlebot tune`` (:mod:`needlebot.tuning`), over the
search space the PID declares in its registration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from needlebot.controllers.base import ControlContext, Measurement
from needlebot.core.checks import bounds, check_fields
from needlebot.core.config import build
from needlebot.core.errors import RunError, UserError
from needlebot.core.limits import MAX_DURATION_S

#: The paper's gains (§5.2): Kp = 13, Ki = 2, Kd = 0; the paper's PID has no feed-forward.
PAPER_PID_GAINS: dict[str, object] = {
    "kp": 13.0,
    "ki": 2.0,
    "kd": 0.0,
    "feedforward": False,
    # The paper's PID drove an integrating plant, 0.5/(s^2 + 6s): its output acts as a speed.
    "form": "velocity",
    "integral_band_m": math.inf,  # a plain PID
}


class PIDConfigError(UserError):
    """Bad PID settings."""


@dataclass(frozen=True)
class PIDSettings:
    """PID settings (SI; gains' units depend on ``form``, see the module docstring).

    The defaults are the preset chosen on the MuJoCo plant (feed-forward of the reference, a
    small proportional term, integral action only near the reference); how it was chosen is in
    ``docs/controllers.md``.

    Attributes:
        kp: proportional gain.
        ki: integral gain.
        kd: derivative gain.
        derivative_tau_s: time constant of the derivative's low-pass filter (s), > 0.
        derivative_on: ``"measurement"`` or ``"error"``.
        feedforward: add the reference itself to the commanded position (position form only).
        form: ``"position"`` or ``"velocity"``.
        anti_windup: ``"clamp"``, ``"back-calculation"`` or ``"none"`` (for comparison).
        tracking_gain_per_s: back-calculation gain (1/s).
        travel_limits: clip the command to the context's u_min/u_max.
        integral_band_m: integrate the error only where |e| <= this (m; integral separation),
            or where the block has rested (moved slower than ``integral_speed_m_s``) for
            ``integral_rest_s``; inf integrates always.
        integral_speed_m_s: block speed (m/s) below which a block counts as resting.
        integral_rest_s: how long (s) a block must rest before its error is integrated whatever
            its size (so that a block resting off target is always brought in).
    """

    kp: float = field(default=0.05, metadata=bounds(0.0, 1e6))
    ki: float = field(default=8.0, metadata=bounds(0.0, 1e6))
    kd: float = field(default=0.0, metadata=bounds(0.0, 1e6))
    derivative_tau_s: float = field(default=0.02, metadata=bounds(0.0, 10.0, "s", low_open=True))
    derivative_on: Literal["measurement", "error"] = "measurement"
    feedforward: bool = True
    form: Literal["position", "velocity"] = "position"
    anti_windup: Literal["clamp", "back-calculation", "none"] = "clamp"
    tracking_gain_per_s: float = field(default=20.0, metadata=bounds(0.0, 1e6, "1/s"))
    travel_limits: bool = True
    integral_band_m: float = field(
        default=1.0e-3, metadata=bounds(0.0, math.inf, "m", low_open=True)
    )
    integral_speed_m_s: float = field(default=1.0e-3, metadata=bounds(0.0, 10.0, "m/s"))
    integral_rest_s: float = field(default=0.1, metadata=bounds(0.0, MAX_DURATION_S, "s"))

    def __post_init__(self) -> None:
        check_fields(self, "pid")


class PID:
    """Four independent PID loops on the block positions; ``preview_steps = 1``."""

    preview_steps = 1

    def __init__(
        self, context: ControlContext, settings: PIDSettings | None = None, name: str = "pid"
    ):
        if not context.m_per_rad > 0:
            raise PIDConfigError(f"m_per_rad must be > 0, got {context.m_per_rad}")
        self.name = name
        self.settings = settings or PIDSettings()
        self.context = context
        self._ts = float(context.ts_s)
        self._rho = float(context.m_per_rad)
        s = self.settings
        self._u_min = (
            np.asarray(context.u_min_rad, float) if s.travel_limits else np.full(4, -np.inf)
        )
        self._u_max = (
            np.asarray(context.u_max_rad, float) if s.travel_limits else np.full(4, np.inf)
        )
        self._alpha = s.derivative_tau_s / (s.derivative_tau_s + self._ts)
        self._saturated_steps = 0
        self._steps = 0
        self._ready = False

    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        """Start at rest at ``measurement.blocks_m`` (4,) holding ``u0_rad`` (4,)."""
        y = np.asarray(measurement.blocks_m, dtype=float).reshape(4)
        u0 = np.asarray(u0_rad, dtype=float).reshape(4)
        self._integral = np.zeros(4)  # ∫e dt (m s)
        self._d_filt = np.zeros(4)  # filtered derivative (m/s)
        self._x_prev = y.copy()  # previous derivative input (y or e)
        self._y_prev = y.copy()  # previous measurement (m)
        self._rest_time = np.zeros(4)  # how long each block has been (nearly) still (s)
        self._e_prev_set = False
        self._p = u0 * self._rho  # velocity form: the integrated commanded position (m)
        self._steps = 0
        self._saturated_steps = 0
        self._ready = True

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        """(4,) motor-angle command (rad) from the block measurement and reference row 0."""
        if not self._ready:
            raise RunError(f"{self.name}: step() called before reset()")
        s, ts = self.settings, self._ts
        ref = np.asarray(reference_m, dtype=float)
        r = ref.reshape(-1, 4)[0] if ref.ndim > 1 else ref.reshape(4)
        y = np.asarray(measurement.blocks_m, dtype=float).reshape(4)
        e = r - y
        x = -y if s.derivative_on == "measurement" else e
        if s.derivative_on == "error" and not self._e_prev_set:
            self._x_prev = e.copy()  # no derivative kick from the first sample
        if s.derivative_on == "measurement" and not self._e_prev_set:
            self._x_prev = -y
        self._e_prev_set = True
        self._d_filt = self._alpha * self._d_filt + (1.0 - self._alpha) * (x - self._x_prev) / ts
        self._x_prev = x
        # integral separation: integrate where the error is within the band, or where the block
        # has (nearly) stopped; the servo's own lag during a large move is not an offset to
        # integrate away, but an error the block rests at is
        slow = np.abs(y - self._y_prev) <= s.integral_speed_m_s * ts
        self._y_prev = y
        self._rest_time = np.where(slow, self._rest_time + ts, 0.0)
        active = (np.abs(e) <= s.integral_band_m) | (self._rest_time >= s.integral_rest_s)
        integral_new = self._integral + np.where(active, e * ts, 0.0)
        terms_wo_i = s.kp * e + s.kd * self._d_filt

        def output(integral: np.ndarray) -> np.ndarray:
            v = terms_wo_i + s.ki * integral
            if s.form == "position":
                return (r if s.feedforward else 0.0) + v
            return self._p + ts * v

        p_unsat = output(integral_new)
        u_unsat = p_unsat / self._rho
        u = np.clip(u_unsat, self._u_min, self._u_max)
        excess = u_unsat - u
        saturated = excess != 0.0
        if s.anti_windup == "clamp":
            # Freeze the integrator on axes saturated with the error pushing further out.
            windup = saturated & (np.sign(excess) == np.sign(e))
            self._integral = np.where(windup, self._integral, integral_new)
        elif s.anti_windup == "back-calculation":
            self._integral = integral_new
            if s.ki > 0:
                bled = integral_new - s.tracking_gain_per_s * ts * excess * self._rho / s.ki
                # The bleed only shrinks the integral (to zero at most): with a feed-forward
                # beyond the travel it would otherwise wind the integral up the other way.
                crossed = np.sign(bled) != np.sign(integral_new)
                self._integral = np.where(crossed & saturated, 0.0, bled)
        else:
            self._integral = integral_new
        if s.form == "velocity":
            self._p = u * self._rho
        self._steps += 1
        self._saturated_steps += int(np.any(saturated))
        return u

    def stats(self) -> dict[str, float]:
        return {"steps": float(self._steps), "saturated_steps": float(self._saturated_steps)}


def make_pid(context: ControlContext, name: str = "pid", **settings: Any) -> PID:
    """A :class:`PID` from keyword settings (names of :class:`PIDSettings` fields), checked by
    the package's one settings validator."""
    return PID(context, build(PIDSettings, settings, source=f"controller {name!r}"), name=name)
