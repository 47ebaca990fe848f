"""The MPC of the four axes: offset-free, delay-aware, with a fast path that calls the QP back
end only when the unconstrained optimum breaks a bound (the formulation is in
``docs/controllers.md``)."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as sla

from needlebot.controllers.base import ControlContext, Measurement
from needlebot.controllers.mpc.fastpath import FastPath
from needlebot.controllers.mpc.naive import naive_step
from needlebot.controllers.mpc.prediction import build_axis, error_matrix
from needlebot.controllers.mpc.qpgroup import QPGroup, build_block_groups, build_tip_group
from needlebot.controllers.mpc.settings import (
    MPCConfigError,
    MPCSettings,
    motor_speed_bound_rad_s,
    resolved_delay_s,
)
from needlebot.controllers.qp import QPSettings
from needlebot.core.errors import RunError

if TYPE_CHECKING:  # pragma: no cover
    from needlebot.identification.arx import PlantModel

log = logging.getLogger(__name__)

#: Fallback warnings: the first few are all logged, then one in this many.
_WARN_FIRST = 5
_WARN_EVERY = 100
#: Relative change of the tip Jacobian that makes the tip-mode Hessian be rebuilt.
_JAC_REBUILD_RTOL = 1e-3
_MAX, _MIN, _ANY = np.maximum.reduce, np.minimum.reduce, np.logical_or.reduce
#: Every axis violating (no fast-path test: every group's QP is solved).
_ALL_AXES = np.ones(4, dtype=bool)


# ---------------------------------------------------------------------------------- controller
class MPC:
    """Offset-free, delay-aware MPC of the four axes (see the module docstring).

    Build with :func:`make_mpc` or directly: ``MPC(context, MPCSettings(...), name="mpc")``.
    """

    #: the unconstrained gain, dU = K z (block tracking; set by ``build_block_groups``)
    _K: np.ndarray
    #: Theta_a^T Theta_b blocks of the tip-mode Hessian (set by ``build_tip_group``)
    _T: np.ndarray

    def __init__(
        self, context: ControlContext, settings: MPCSettings | None = None, name: str = "mpc"
    ):
        self.name = name
        self.settings = s = settings or MPCSettings()
        model = _check_context(context)
        self.context = context
        self.rho = float(context.m_per_rad)
        nc, npred = s.nc_steps, s.np_steps
        delay_s = resolved_delay_s(context, s)
        self.axes = [build_axis(ax, delay_s, context.ts_s, s) for ax in model.axes]
        self.preview_steps = max(ax.j0 for ax in self.axes) + npred

        # Stacked layout: xi = [s_0, s_1, s_2, s_3, u_prev (4)].
        sizes = [ax.A.shape[0] for ax in self.axes]
        self._s_off = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        ns = int(self._s_off[-1])
        self._ns = ns
        self._A_all = sla.block_diag(*[ax.A for ax in self.axes])
        self._B_all = sla.block_diag(*[ax.B for ax in self.axes])
        self._y_slot = self._s_off[:4].copy()  # index of y(k) of each axis in s
        # Slots of the measured outputs y(k..k-na+1) and past inputs in s, per axis.
        self._y_slots = [
            np.arange(o, o + ax.na) for o, ax in zip(self._s_off[:4], self.axes, strict=True)
        ]
        self._u_slots = [
            np.arange(o + ax.na, o + sz)
            for o, ax, sz in zip(self._s_off[:4], self.axes, sizes, strict=True)
        ]

        # Scaled (rad-equivalent) prediction: outputs / rho.
        self._psi_all = np.zeros((4 * npred, ns + 4))
        self._theta = np.stack([ax.theta / self.rho for ax in self.axes])  # (4, Np, Nc)
        for i, ax in enumerate(self.axes):
            rows = slice(i * npred, (i + 1) * npred)
            self._psi_all[rows, self._s_off[i] : self._s_off[i + 1]] = ax.psi[:, :-1] / self.rho
            self._psi_all[rows, ns + i] = ax.psi[:, -1] / self.rho
        # Reference gather: row j0_i + t of axis i, flattened axis-major.
        self._ref_idx = np.concatenate(
            [(ax.j0 + np.arange(npred)) * 4 + i for i, ax in enumerate(self.axes)]
        )
        # Scaled error of the free response, e = D d + E r_g (4 Np): the disturbance, minus the
        # reference, plus the tail moves' response (module doc), all / rho.
        self._E = error_matrix(self.axes, s, self.rho)
        self._D = np.kron(np.eye(4), np.ones((npred, 1))) / self.rho
        self._r_diag = s.du_weight * np.eye(nc)  # (rho du)^2 / rho^2 = du^2 in rad units
        self._L = np.tril(np.ones((nc, nc)))

        self._set_bounds()
        self._qp_settings = QPSettings(eps_abs=s.eps_abs, eps_rel=s.eps_abs, max_iter=s.max_iter)
        self._groups: list[QPGroup] = []
        self._jw: np.ndarray | None = None
        if s.naive:
            pass
        elif s.track == "blocks":
            build_block_groups(self)
        else:
            build_tip_group(self)
        self._set_buffers()
        self._fast = FastPath.build(self)  # the unconstrained step as one product per axis
        self._fallbacks = 0
        self._qp_calls = 0
        self._times: list[float] = []
        self._last_time = 0.0
        self._active_steps = 0
        self._was_bad = False  # the last _violations test found a bound broken
        self._initialised = False

    # ------------------------------------------------------------------ set-up
    def _set_bounds(self) -> None:
        """The Δu bound (rad per period) and the travel (rad), or none."""
        self._du_max = motor_speed_bound_rad_s(self.context, self.settings) * self.context.ts_s
        if self.settings.travel_bounds:
            self._u_min = np.asarray(self.context.u_min_rad, dtype=float).copy()
            self._u_max = np.asarray(self.context.u_max_rad, dtype=float).copy()
        else:
            self._u_min = np.full(4, -np.inf)
            self._u_max = np.full(4, np.inf)
        if (
            self._u_min.shape != (4,)
            or self._u_max.shape != (4,)
            or np.any(self._u_min > self._u_max)
        ):
            raise MPCConfigError("u_min_rad/u_max_rad must be (4,) with u_min <= u_max")

    def _set_buffers(self) -> None:
        # One buffer z = [s (ns), u_prev (4), d (4), r_g (4 Np)]: the gain K multiplies it as a
        # whole; xi = [s, u_prev] is its head. The views are written in place, never rebound.
        # z is the head of w = [z, y (4), 1], the fast path's input, so that it is never copied.
        ns, npred = self._ns, self.settings.np_steps
        nz = ns + 8 + 4 * npred
        self._w = np.zeros(nz + 5)
        self._w[-1] = 1.0
        self._z = self._w[:nz]
        self._xi = self._z[: ns + 4]
        self._s = self._z[:ns]
        self._u_prev = self._z[ns : ns + 4]
        self._d = self._z[ns + 4 : ns + 8]
        self._r_g = self._z[ns + 8 :]
        self._travel_room = (self._u_min - self._u_prev, self._u_max - self._u_prev)

    def _tip_weights(self, q_ref: np.ndarray) -> np.ndarray:
        s = self.settings
        J = self.context.geometry.jacobian(q_ref)
        return s.output_weight * (J.T @ J) + s.tip_block_weight * s.output_weight * np.eye(4)

    # ------------------------------------------------------------------ protocol
    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        """Start at rest: outputs ``measurement.blocks_m`` (4,) m, command ``u0_rad`` (4,) held
        (and in flight) since long ago."""
        y = _vec4(measurement.blocks_m, "measurement.blocks_m")
        u0 = _vec4(u0_rad, "u0_rad")
        self._z[:] = 0.0
        self._u_prev[:] = u0
        for i, ax in enumerate(self.axes):
            self._s[self._u_slots[i]] = u0[i]
            if self.settings.offset_free:
                # The model at its own equilibrium for u0; the disturbance takes the rest.
                y_model = ax.gain * u0[i]
                self._s[self._y_slots[i]] = y_model
                self._d[i] = y[i] - y_model
            else:
                self._s[self._y_slots[i]] = y[i]
        for g in self._groups:
            g.reset()
        self.clear_counters()
        self._jw = None
        self._initialised = True

    def clear_counters(self) -> None:
        """Forget the step times and counters of the run so far."""
        self._times.clear()
        self._fallbacks = 0
        self._qp_calls = 0
        self._active_steps = 0

    def reset_from(self, other: MPC, commands_rad: list[np.ndarray]) -> None:
        """Take over a run from ``other`` (the same model at another delay): its model outputs
        and disturbance estimate, and the commands so far (``commands_rad``, oldest first, each
        (4,) rad; the last one the previous command), which this core's delay reads as in flight
        or applied."""
        self._z[:] = 0.0
        past = commands_rad[::-1]  # newest first: u(k-1), u(k-2), ...
        for i in range(4):
            self._s[self._y_slots[i]] = other._s[other._y_slots[i]]
            slots = self._u_slots[i]
            for j, slot in enumerate(slots):
                self._s[slot] = past[min(j, len(past) - 1)][i]
        self._u_prev[:] = past[0]
        self._d[:] = other._d
        self._jw = None
        self._initialised = True

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        """The (4,) motor-angle command (rad) for this period; ``reference_m`` is
        (preview_steps, 4) desired block positions (m), row i at t_k + i Ts."""
        t0 = time.perf_counter()
        if not self._initialised:
            raise RunError(f"{self.name}: step() called before reset()")
        ref = np.asarray(reference_m, dtype=float)
        shape = ref.shape
        if len(shape) != 2 or shape[1] != 4 or shape[0] < self.preview_steps:
            raise RunError(
                f"{self.name}: reference_m must have shape ({self.preview_steps}, 4), "
                f"got {ref.shape}"
            )
        fast = self._fast
        if fast is not None and fast.step(measurement.blocks_m, ref.ravel()):
            u = self._u_prev.copy()
            self._last_time = dt = time.perf_counter() - t0
            self._times.append(dt)
            return u
        y = np.asarray(measurement.blocks_m, dtype=float)
        s = self._s
        if self.settings.offset_free:
            self._d += self.settings.disturbance_gain * (y - s[self._y_slot] - self._d)
        else:
            s[self._y_slot] = y
        # z = [s, u_prev, d, r_g]: s, u_prev and d are views of it; r_g, the tracked reference
        # rows (axis-major, 4 Np), is gathered into it
        ref.ravel().take(self._ref_idx, out=self._r_g)
        self._travel_room = (self._u_min - self._u_prev, self._u_max - self._u_prev)
        if self.settings.naive:
            du0 = naive_step(self, ref)
        else:
            du0 = self._moves(self._xi, self._r_g, ref)
        u = self._apply(du0)
        s[:] = self._A_all.dot(s) + self._B_all.dot(u)  # .dot: matmul's gemv, less overhead
        dt = time.perf_counter() - t0
        self._last_time = dt
        self._times.append(dt)
        return u

    def counters(self) -> dict[str, float]:
        """The run's counts: QP fallbacks, QP solves and steps with an active bound."""
        return {
            "fallbacks": float(self._fallbacks),
            "qp_solves": float(self._qp_calls),
            "constrained_steps": float(self._active_steps),
        }

    def stats(self) -> dict[str, float]:
        """Counters and step times (s) of the run so far."""
        t = np.asarray(self._times) if self._times else np.zeros(1)
        return {
            "steps": float(len(self._times)),
            **self.counters(),
            "solve_time_median_s": float(np.median(t)),
            "solve_time_p99_s": float(np.percentile(t, 99)),
            "solve_time_max_s": float(t.max()),
            "last_solve_time_s": float(self._last_time),
        }

    @property
    def step_times_s(self) -> np.ndarray:
        """Wall time (s) of every step of the run so far."""
        return np.asarray(self._times)

    # ------------------------------------------------------------------ per step
    def _moves(self, xi: np.ndarray, r_g: np.ndarray, ref: np.ndarray) -> np.ndarray:
        s, nc = self.settings, self.settings.nc_steps
        if s.track == "blocks":
            dU = self._K.dot(self._z)
            g_all = None
        else:
            group = self._groups[0]
            q_ref = ref[max(ax.j0 for ax in self.axes)]
            jw = self._tip_weights(q_ref)
            if self._jw is None or np.max(np.abs(jw - self._jw)) > _JAC_REBUILD_RTOL * np.max(
                np.abs(jw)
            ):
                self._jw = jw
                H = np.einsum("ab,abcd->acbd", jw, self._T).reshape(4 * nc, 4 * nc)
                H += np.kron(np.eye(4), self._r_diag)
                group.set_hessian(H)
            err = (self._psi_all @ xi + self._D @ self._d + self._E @ r_g).reshape(4, s.np_steps)
            g_all = np.einsum("anc,an->ac", self._theta, self._jw @ err).ravel()
            dU = -sla.cho_solve(group.cho, g_all)
        dU = dU.reshape(4, nc)
        bad = self._violations(dU) if s.fast_path else _ALL_AXES
        if bad is None:
            return dU[:, 0]
        self._active_steps += 1
        # only the first moves are used: the QPs' solutions go into dU's first column
        first = dU[:, 0]
        flags = bad.tolist()  # Python bools: a group's test is then no numpy call
        for group in self._groups:
            ax = group.rows  # a slice: views, not the copies an index array makes
            if not any(flags[ax]):
                continue
            g = g_all if g_all is not None else group.linear_term(dU[ax.start])
            sol = group.solve(g, self._u_prev[ax])
            # a fallback holds the previous command (clipped in _apply)
            first[ax] = 0.0 if sol is None else sol[::nc]
        return first

    def _violations(self, dU: np.ndarray) -> np.ndarray | None:
        """(4,) True for the axes whose planned moves dU (4, Nc) break a Δu or u bound, or None
        when none does."""
        # The whole-array test first: it decides the common case with a few reductions, and
        # when it passes, every axis passes its own test below (so skipping it after a step
        # that broke a bound, as the next one most likely does too, gives the same answer).
        # The ufuncs' reductions, not np.max or the array methods (Python wrappers).
        lo, hi = self._travel_room
        travel = dU.cumsum(axis=1)  # u - u_prev over the control horizon
        step_abs = abs(dU)
        if not self._was_bad and _MAX(step_abs, None) <= self._du_max:
            if _MIN(travel, None) >= _MAX(lo) and _MAX(travel, None) <= _MIN(hi):
                return None
        bad = _MAX(step_abs, 1) > self._du_max
        bad |= _MIN(travel, 1) < lo
        bad |= _MAX(travel, 1) > hi
        self._was_bad = was_bad = bool(_ANY(bad))
        return bad if was_bad else None

    def _apply(self, du0: np.ndarray) -> np.ndarray:
        """Project the first move onto {|Δu| <= du_max} ∩ {u_min <= u_prev + Δu <= u_max}; when
        the previous command lies outside the travel, move towards it at the Δu limit."""
        up = self._u_prev
        room_lo, room_hi = self._travel_room
        lo = np.maximum(room_lo, -self._du_max)
        hi = np.minimum(room_hi, self._du_max)
        empty = lo > hi
        if _ANY(empty):
            toward = np.clip(
                np.clip(up, self._u_min, self._u_max) - up, -self._du_max, self._du_max
            )
            lo = np.where(empty, toward, lo)
            hi = np.where(empty, toward, hi)
        u = up + np.minimum(np.maximum(du0, lo), hi)
        up[:] = u
        return u

    def _fallback(self, exc: Exception) -> None:
        self._fallbacks += 1
        n = self._fallbacks
        if n <= _WARN_FIRST or n % _WARN_EVERY == 0:
            msg = "%s: QP back end %r failed (%s); holding the previous command (fallback #%d)"
            log.warning(msg, self.name, self.settings.backend, exc, n)


def _check_context(context: ControlContext) -> PlantModel:
    """The context's identified model, checked against the control period."""
    if context.model is None:
        raise MPCConfigError(
            "the MPC needs an identified plant model (ControlContext.model); "
            "run identification first"
        )
    model = context.model
    if abs(model.ts_s - context.ts_s) > 1e-12:
        raise MPCConfigError(
            f"model Ts = {model.ts_s} s differs from the control period {context.ts_s} s"
        )
    if not context.m_per_rad > 0:
        raise MPCConfigError(f"m_per_rad must be > 0, got {context.m_per_rad}")
    return model


def _vec4(x: Any, what: str) -> np.ndarray:
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise RunError(f"{what} must be 4 finite values, got {np.asarray(x)!r}")
    return v.copy()
