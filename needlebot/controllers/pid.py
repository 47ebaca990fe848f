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
    """Four independent PID loops on the block positions; ``preview_steps = 1``.

    The per-step arithmetic is on plain floats, axis by axis: the same IEEE operations, in the
    same order, as numpy's elementwise ones on the 4-vectors (so the same bits), without numpy's
    per-call cost on arrays of four."""

    preview_steps = 1

    def __init__(
        self, context: ControlContext, settings: PIDSettings | None = None, name: str = "pid"
    ):
        if not context.m_per_rad > 0:
            raise PIDConfigError(f"m_per_rad must be > 0, got {context.m_per_rad}")
        self.name = name
        self.settings = s = settings or PIDSettings()
        self.context = context
        self._ts = ts = float(context.ts_s)
        self._rho = float(context.m_per_rad)
        limits = s.travel_limits
        self._u_min = np.asarray(context.u_min_rad, float).tolist() if limits else [-math.inf] * 4
        self._u_max = np.asarray(context.u_max_rad, float).tolist() if limits else [math.inf] * 4
        self._alpha = s.derivative_tau_s / (s.derivative_tau_s + ts)
        self._slow_m = s.integral_speed_m_s * ts  # block travel per period (m) of a resting block
        self._bleed = s.tracking_gain_per_s * ts
        self._on_measurement = s.derivative_on == "measurement"
        self._feedforward = s.form == "position" and s.feedforward
        self._velocity = s.form == "velocity"
        self._saturated_steps = 0
        self._steps = 0
        self._ready = False

    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        """Start at rest at ``measurement.blocks_m`` (4,) holding ``u0_rad`` (4,)."""
        y = np.asarray(measurement.blocks_m, dtype=float).reshape(4).tolist()
        u0 = np.asarray(u0_rad, dtype=float).reshape(4)
        self._integral = [0.0] * 4  # ∫e dt (m s)
        self._d_filt = [0.0] * 4  # filtered derivative (m/s)
        self._x_prev = list(y)  # previous derivative input (y or e)
        self._y_prev = list(y)  # previous measurement (m)
        self._rest_time = [0.0] * 4  # how long each block has been (nearly) still (s)
        self._e_prev_set = False
        self._p = (u0 * self._rho).tolist()  # velocity form: the integrated commanded position (m)
        self._steps = 0
        self._saturated_steps = 0
        self._ready = True

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        """(4,) motor-angle command (rad) from the block measurement and reference row 0."""
        if not self._ready:
            raise RunError(f"{self.name}: step() called before reset()")
        ref = np.asarray(reference_m, dtype=float)
        r = (ref.reshape(-1, 4)[0] if ref.ndim > 1 else ref.reshape(4)).tolist()
        y = np.asarray(measurement.blocks_m, dtype=float).reshape(4).tolist()
        first = not self._e_prev_set
        self._e_prev_set = True
        u = [0.0] * 4
        any_saturated = False
        for i in range(4):
            ui, saturated = self._axis(i, r[i], y[i], first)
            u[i] = ui
            any_saturated = any_saturated or saturated
        self._steps += 1
        self._saturated_steps += int(any_saturated)
        return np.array(u)

    def _axis(self, i: int, r: float, y: float, first: bool) -> tuple[float, bool]:
        """Axis ``i``'s command (rad) from its reference and measurement (m), its state moved
        on; and whether the command saturated."""
        s, ts, rho = self.settings, self._ts, self._rho
        e = r - y
        x = -y if self._on_measurement else e
        if first:
            self._x_prev[i] = x  # no derivative kick from the first sample
        alpha = self._alpha
        d = alpha * self._d_filt[i] + (1.0 - alpha) * (x - self._x_prev[i]) / ts
        self._d_filt[i] = d
        self._x_prev[i] = x
        # integral separation: integrate where the error is within the band, or where the block
        # has (nearly) stopped; the servo's own lag during a large move is not an offset to
        # integrate away, but an error the block rests at is
        rest = self._rest_time[i] + ts if abs(y - self._y_prev[i]) <= self._slow_m else 0.0
        self._rest_time[i] = rest
        self._y_prev[i] = y
        integral = self._integral[i]
        active = abs(e) <= s.integral_band_m or rest >= s.integral_rest_s
        integral_new = integral + (e * ts if active else 0.0)
        v = s.kp * e + s.kd * d + s.ki * integral_new
        if self._velocity:
            p_unsat = self._p[i] + ts * v
        else:
            p_unsat = (r if self._feedforward else 0.0) + v
        u_unsat = p_unsat / rho
        u = _clip(u_unsat, self._u_min[i], self._u_max[i])
        excess = u_unsat - u
        saturated = excess != 0.0
        if s.anti_windup == "clamp":
            # Freeze the integrator on an axis saturated with the error pushing further out.
            outwards = (excess > 0.0 and e > 0.0) or (excess < 0.0 and e < 0.0)
            self._integral[i] = integral if saturated and outwards else integral_new
        elif s.anti_windup == "back-calculation" and s.ki > 0:
            bled = integral_new - self._bleed * excess * rho / s.ki
            # The bleed only shrinks the integral (to zero at most): with a feed-forward
            # beyond the travel it would otherwise wind the integral up the other way.
            crossed = _sign(bled) != _sign(integral_new)
            self._integral[i] = 0.0 if crossed and saturated else bled
        else:
            self._integral[i] = integral_new
        if self._velocity:
            self._p[i] = u * rho
        return u, saturated

    def stats(self) -> dict[str, float]:
        return {"steps": float(self._steps), "saturated_steps": float(self._saturated_steps)}


def _clip(x: float, low: float, high: float) -> float:
    """``np.clip`` of one float: a NaN stays NaN, a bound is returned when reached."""
    if x != x:
        return x
    x = x if x > low else low
    return x if x < high else high


def _sign(x: float) -> float:
    """``np.sign`` of one float: -1, 0 or 1 (a NaN stays NaN)."""
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else x if x != x else 0.0


def make_pid(context: ControlContext, name: str = "pid", **settings: Any) -> PID:
    """A :class:`PID` from keyword settings (names of :class:`PIDSettings` fields), checked by
    the package's one settings validator."""
    return PID(context, build(PIDSettings, settings, source=f"controller {name!r}"), name=name)
