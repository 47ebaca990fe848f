"""Model predictive control of the four axes (paper §4, SPEC §4), fast and exact.

Formulation (per axis, from the identified ARX model; paper eqs. 41–55):

- plant state, measurable: ``s(k) = [y(k), …, y(k-na+1), u(k-1), …, u(k-M)]`` (m and rad), with
  ``y(k+1) = C A s(k) + …`` from the ARX equation; the input delay of the model is at least one
  sample (a model with ``nk = 0`` — the paper's feedthrough — is read as ``y(k)`` being the encoder
  one sample after ``u(k)`` took effect, i.e. it is used with ``nk = 1``);
- Δu augmentation (eqs. 41–47): ``ξ = [s; u(k-1)]``, ``A_m = [[A, B], [0, 1]]``, ``B_m = [B; 1]``,
  ``C_m = [C, 0]``; condensed prediction ``Y = Ψ ξ + Θ ΔU`` (eqs. 48–51) over ``Np`` outputs and
  ``Nc`` moves;
- beyond ``Nc`` (``input_tail``): ``"hold"`` is the paper's reading, Δu = 0 after ``Nc`` (the
  input held); ``"reference"`` (the default of ``mpc``) lets the input follow the reference
  instead, ``Δu(k+m) = (r(k+j0+m) - r(k+j0+m-1)) / G`` for ``Nc <= m < Np`` (``G`` the model's
  static gain, ``j0`` the input delay), i.e. zero moves relative to the reference input
  ``u_ref = r / G`` from the preview. These moves are known, so they only add
  ``Θ_tail ΔU_tail(r)`` to the free response: the decision variables, the Hessian and the bounds
  are those of the paper. With the input held, a moving reference makes the plan put a large jump
  into its last moves, which breaks the Δu bound in almost every step (a QP per step); following
  the reference, the plan has no such jump and the unconstrained optimum is usually feasible;
- cost (eqs. 52–54): ``Σ w_y (ŷ - r)² + Σ w_Δu (ρ Δu)²`` with ``ρ = m_per_rad``, i.e. the Δu
  penalty is on the block travel the move is worth, so ``w_y = w_Δu = 1`` is the paper's
  identity weighting in consistent units; internally outputs are scaled by ``1/ρ`` so that the
  QP is well conditioned in rad;
- constraints: ``|Δu| <= du_max`` (a motor-speed limit times Ts) and
  ``u_min <= u(k-1) + cumsum(ΔU) <= u_max`` (the travel).

Delay-aware (``delay_compensation``): with the command transport delay ``τ = (D + f) Ts``
(D whole periods, 0 <= f < 1) the applied input over a period is ``(1-f) u(k-D) + f u(k-D-1)``,
so the model's input polynomial becomes ``conv(b, [1-f, f])`` and its input delay ``nk + D``. The
commands in flight, which the controller remembers, are then part of ``s``; the prediction runs
through them and the cost tracks the outputs that the current move can still change, against
the reference preview rows ``nk+D … nk+D+Np-1``. A delay that is a multiple of Ts is exact; a
fractional one is the linear interpolation of the two commands it straddles.

Offset-free (``offset_free``): the state is that of the model run in parallel with the plant on
the commands sent, and an output disturbance ``d̂ ← d̂ + g (y - ŷ_model - d̂)`` is added to every
prediction. At a steady state ``d̂`` equals the plant–model mismatch exactly, so a constant
disturbance, friction or a gain error leaves no steady-state error. Without it the plant state is
filled with the measured outputs (the paper's reading, eq. 43) and there is no disturbance
model.

Speed: every constant (Ψ, Θ, Hessians, the unconstrained gains, the solvers' set-up) is built
once. Per step: the state update, one matrix-vector product (block tracking) that gives the
unconstrained optimum, a bounds check, and — only for an axis whose optimum violates a bound — a
warm-started QP solve. The applied move is finally projected onto the intersection of the Δu
and u boxes, so the bounds hold exactly whatever the back end's tolerance. A back-end failure
falls back to the previous command (clipped) and is counted (``stats()["fallbacks"]``).

``naive=True`` is the authors' approach, for the benchmark: rebuild the whole 4-axis QP
(prediction matrices, Hessian, constraints) every step and call ``qpsolvers.solve_qp`` on it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from needlebot.arx import ARXModel
from needlebot.controllers.base import ControlContext, Measurement
from needlebot.controllers.qp import QPProblem, QPSettings, QPSolveError, make_solver

log = logging.getLogger(__name__)

#: Fallback warnings: the first few are all logged, then one in this many.
_WARN_FIRST = 5
_WARN_EVERY = 100
#: Relative change of the tip Jacobian that makes the tip-mode Hessian be rebuilt.
_JAC_REBUILD_RTOL = 1e-3
#: A fractional delay below this (in periods) is treated as a whole number of periods.
_FRACTION_EPS = 1e-6


#: Prediction of the input beyond the control horizon (see the module doc).
INPUT_TAILS: tuple[str, ...] = ("reference", "hold")


class MPCConfigError(ValueError):
    """Bad MPC settings or a model the MPC cannot use."""


@dataclass(frozen=True)
class MPCSettings:
    """MPC settings (SI units).

    Attributes:
        np_steps: prediction horizon Np (control periods).
        nc_steps: control horizon Nc (moves), 1 <= Nc <= Np.
        input_tail: the input beyond Nc in the prediction: ``"reference"`` (follows the
            reference, ``Δu = Δr / G``; see the module doc) or ``"hold"`` (the paper: held).
        track: ``"blocks"`` (block coordinates; four decoupled QPs) or ``"tip"`` (the needle tip
            through the Jacobian of the kinematics at the reference; one coupled QP).
        output_weight: weight w_y on the squared output error (block or tip, m²).
        du_weight: weight w_Δu on the squared block travel of a move, (ρ Δu)² (m²).
        tip_block_weight: tip mode only: weight on the block error, which fixes the redundant
            degree of freedom (relative to ``output_weight``).
        max_motor_speed_rad_s: motor speed limit (rad/s); the Δu bound is this times Ts
            (inf: no Δu bound).
        travel_bounds: enforce the context's u_min/u_max (the blocks' travel).
        delay_compensation: predict through the context's command delay (see the module doc).
        offset_free: parallel model plus output-disturbance estimate (see the module doc).
        disturbance_gain: filter gain g of the disturbance estimate, 0 < g <= 1 (1: no filter).
        backend: QP back end: ``"daqp"``, ``"osqp"`` or a qpsolvers solver name
            (``"qpsolvers:<name>"``).
        eps_abs: back-end tolerance (the applied move is projected onto the bounds anyway).
        max_iter: back-end iteration limit.
        fast_path: use the unconstrained optimum when it violates no bound (exact: it is then
            the QP's solution) and call the back end only otherwise.
        naive: rebuild the whole QP and call ``qpsolvers.solve_qp`` every step (benchmark).
        naive_solver: the qpsolvers solver of the naive path.
    """

    np_steps: int = 60
    nc_steps: int = 30
    input_tail: str = "reference"
    track: str = "blocks"
    output_weight: float = 1.0
    du_weight: float = 0.02
    tip_block_weight: float = 1e-3
    max_motor_speed_rad_s: float = 100.0 * math.pi
    travel_bounds: bool = True
    delay_compensation: bool = True
    offset_free: bool = True
    disturbance_gain: float = 0.5
    backend: str = "daqp"
    eps_abs: float = 1e-9
    max_iter: int = 4000
    fast_path: bool = True
    naive: bool = False
    naive_solver: str = "osqp"

    def __post_init__(self) -> None:
        if self.np_steps < 1 or self.nc_steps < 1 or self.nc_steps > self.np_steps:
            raise MPCConfigError(
                f"need 1 <= nc_steps <= np_steps, got nc_steps={self.nc_steps}, "
                f"np_steps={self.np_steps}"
            )
        if self.input_tail not in INPUT_TAILS:
            raise MPCConfigError(
                f"input_tail must be one of {', '.join(map(repr, INPUT_TAILS))}, "
                f"got {self.input_tail!r}"
            )
        if self.track not in ("blocks", "tip"):
            raise MPCConfigError(f"track must be 'blocks' or 'tip', got {self.track!r}")
        if not self.output_weight > 0 or not self.du_weight > 0:
            raise MPCConfigError("output_weight and du_weight must be > 0")
        if self.tip_block_weight < 0:
            raise MPCConfigError("tip_block_weight must be >= 0")
        if not self.max_motor_speed_rad_s > 0:
            raise MPCConfigError("max_motor_speed_rad_s must be > 0 (inf for no limit)")
        if not 0 < self.disturbance_gain <= 1:
            raise MPCConfigError(f"disturbance_gain must be in (0, 1], got {self.disturbance_gain}")


#: The paper's formulation (``mpc-paper``): identity weights (in consistent units), measured
#: outputs in the state, no disturbance model, the delay ignored, the input held after Nc.
PAPER_MPC_SETTINGS: dict[str, object] = {
    "input_tail": "hold",
    "output_weight": 1.0,
    "du_weight": 1.0,
    "delay_compensation": False,
    "offset_free": False,
}


# ---------------------------------------------------------------------------------- model
@dataclass(frozen=True, eq=False)
class AxisPrediction:
    """One axis's matrices. ``A, B, C``: plant realisation (state ``s``, see module doc);
    ``psi`` (Np, n+1) and ``theta`` (Np, Nc): condensed prediction of the tracked outputs
    ``y(k+j0) … y(k+j0+Np-1)`` from ``ξ = [s; u(k-1)]`` and ΔU; ``theta_tail`` (Np, Np-Nc): their
    response to the moves ``Δu(k+Nc) … Δu(k+Np-1)`` (later moves cannot reach them); ``j0`` the
    first tracked lag (the input delay); ``gain`` the static gain (m/rad)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    psi: np.ndarray
    theta: np.ndarray
    theta_tail: np.ndarray
    j0: int
    na: int
    n_inputs: int
    gain: float


def effective_arx(arx: ARXModel, delay_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(a, b, nk) of ``arx`` seen from the controller: nk >= 1, and a command delay
    ``delay_s`` (s) folded in as ``nk += D`` and ``b = conv(b, [1-f, f])`` (delay = (D+f) Ts)."""
    a = arx.a.copy() if arx.na else np.zeros(1)
    b = arx.b.copy()
    nk = max(int(arx.nk), 1)
    if delay_s < 0:
        raise MPCConfigError(f"delay_s must be >= 0, got {delay_s}")
    periods = delay_s / ts_s
    whole = int(math.floor(periods + _FRACTION_EPS))
    frac = periods - whole
    if frac > _FRACTION_EPS:
        b = np.convolve(b, [1.0 - frac, frac])
    return a, b, nk + whole


def axis_realisation(
    a: np.ndarray, b: np.ndarray, nk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State space (A (n,n), B (n,1), C (1,n)) with ``s(k) = [y(k..k-na+1), u(k-1..k-M)]``,
    ``M = max(nk + nb - 2, 1)``, for ``y(k) + Σ a_i y(k-i) = Σ b_j u(k-nk-j)``, nk >= 1."""
    na, nb = len(a), len(b)
    m = max(nk + nb - 2, 1)
    n = na + m
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    A[0, :na] = -a
    for j, bj in enumerate(b):
        lag = nk + j - 1  # y(k+1) needs u(k - lag)
        if lag == 0:
            B[0, 0] += bj
        else:
            A[0, na + lag - 1] += bj
    A[1:na, : na - 1] = np.eye(na - 1)
    B[na, 0] = 1.0
    A[na + 1 :, na : n - 1] = np.eye(m - 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, B, C


def condensed_prediction(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, j0: int, np_steps: int, nc_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 45–51 for one axis: (Ψ (Np, n+1), Θ (Np, Nc)) such that the outputs
    ``y(k+j0) … y(k+j0+Np-1) = Ψ ξ(k) + Θ ΔU`` with ``ξ = [s; u(k-1)]`` and
    ``ΔU = [Δu(k) … Δu(k+Nc-1)]`` (Nc may be up to Np, which gives the tail's columns too)."""
    n = A.shape[0]
    Am = np.block([[A, B], [np.zeros((1, n)), np.ones((1, 1))]])
    Bm = np.vstack([B, np.ones((1, 1))])
    Cm = np.hstack([C, np.zeros((1, 1))])
    last = j0 + np_steps - 1
    # Markov parameters h[i] = Cm Am^i Bm and free responses Cm Am^j.
    rows = np.empty((last + 1, n + 1))
    markov = np.empty(last + 1)
    power = np.eye(n + 1)
    for i in range(last + 1):
        markov[i] = (Cm @ power @ Bm)[0, 0]
        power = Am @ power
        rows[i] = (Cm @ power)[0]  # Cm Am^(i+1)
    psi = rows[j0 - 1 : last]  # lags j0..last
    theta = np.zeros((np_steps, nc_steps))
    for r, j in enumerate(range(j0, last + 1)):
        for i in range(min(j, nc_steps)):
            theta[r, i] = markov[j - 1 - i]
    return psi, theta


def build_axis(arx: ARXModel, delay_s: float, ts_s: float, s: MPCSettings) -> AxisPrediction:
    """The per-axis prediction matrices for settings ``s`` (delay 0 unless compensated)."""
    a, b, nk = effective_arx(arx, delay_s if s.delay_compensation else 0.0, ts_s)
    A, B, C = axis_realisation(a, b, nk)
    # Every move up to Δu(k+Np-1): the first Nc are the decision variables, the rest the tail.
    psi, theta_all = condensed_prediction(A, B, C, nk, s.np_steps, s.np_steps)
    gain = float(b.sum() / (1.0 + a.sum()))
    if s.input_tail == "reference" and not (math.isfinite(gain) and gain != 0.0):
        raise MPCConfigError(
            f"input_tail='reference' needs a finite non-zero static gain, the model has {gain}"
        )
    theta, tail = theta_all[:, : s.nc_steps].copy(), theta_all[:, s.nc_steps :].copy()
    return AxisPrediction(A, B, C, psi, theta, tail, nk, len(a), A.shape[0] - len(a), gain)


def tail_response(ax: AxisPrediction, nc_steps: int, tail: str) -> np.ndarray:
    """(Np, Np) matrix T: the outputs' response to the tail moves is ``T r_g`` (m), with ``r_g``
    (Np,) the reference rows ``j0 … j0+Np-1`` (m) of the axis; zero for ``tail="hold"``."""
    npred = ax.theta.shape[0]
    T = np.zeros((npred, npred))
    if tail == "hold" or nc_steps >= npred:
        return T
    # Δu(k+m) = (r_g[m] - r_g[m-1]) / G for m = Nc .. Np-1.
    diff = np.zeros((npred - nc_steps, npred))
    m = np.arange(nc_steps, npred)
    diff[m - nc_steps, m] = 1.0
    diff[m - nc_steps, m - 1] = -1.0
    return ax.theta_tail @ diff / ax.gain


# ---------------------------------------------------------------------------------- controller
class MPC:
    """Offset-free, delay-aware MPC of the four axes (see the module docstring).

    Build with :func:`make_mpc` or directly: ``MPC(context, MPCSettings(...), name="mpc")``.
    """

    def __init__(
        self, context: ControlContext, settings: MPCSettings | None = None, name: str = "mpc"
    ):
        self.name = name
        self.settings = s = settings or MPCSettings()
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
        self.context = context
        self.rho = float(context.m_per_rad)
        nc, npred = s.nc_steps, s.np_steps
        self.axes = [build_axis(ax, context.delay_s, context.ts_s, s) for ax in model.axes]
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
        self._E = self._error_matrix(self.axes)
        self._D = np.kron(np.eye(4), np.ones((npred, 1))) / self.rho
        self._r_diag = s.du_weight * np.eye(nc)  # (rho du)^2 / rho^2 = du^2 in rad units
        self._L = np.tril(np.ones((nc, nc)))

        # Bounds.
        self._du_max = s.max_motor_speed_rad_s * context.ts_s
        if s.travel_bounds:
            self._u_min = np.asarray(context.u_min_rad, dtype=float).copy()
            self._u_max = np.asarray(context.u_max_rad, dtype=float).copy()
        else:
            self._u_min = np.full(4, -np.inf)
            self._u_max = np.full(4, np.inf)
        if (
            self._u_min.shape != (4,)
            or self._u_max.shape != (4,)
            or np.any(self._u_min > self._u_max)
        ):
            raise MPCConfigError("u_min_rad/u_max_rad must be (4,) with u_min <= u_max")
        self._qp_settings = QPSettings(eps_abs=s.eps_abs, eps_rel=s.eps_abs, max_iter=s.max_iter)
        self._groups: list[_Group] = []
        self._jw: np.ndarray | None = None
        if s.naive:
            pass
        elif s.track == "blocks":
            self._build_block_groups()
        else:
            self._build_tip_group()
        self._fallbacks = 0
        self._qp_calls = 0
        self._times: list[float] = []
        self._last_time = 0.0
        self._active_steps = 0
        self._initialised = False

    # ------------------------------------------------------------------ set-up
    def _error_matrix(self, axes: list[AxisPrediction]) -> np.ndarray:
        """E (4 Np, 4 Np), block diagonal: the scaled free-response error's dependence on the
        gathered reference, ``(T_i - I) / rho`` per axis (T from :func:`tail_response`)."""
        s = self.settings
        eye = np.eye(s.np_steps)
        return sla.block_diag(
            *[(tail_response(ax, s.nc_steps, s.input_tail) - eye) / self.rho for ax in axes]
        )

    def _build_block_groups(self) -> None:
        s, nc, npred = self.settings, self.settings.nc_steps, self.settings.np_steps
        ns = self._ns
        self._K_xi = np.zeros((4 * nc, ns + 4))
        self._K_e = np.zeros((4 * nc, 4 * npred))
        for i in range(4):
            th = self._theta[i]
            H = s.output_weight * th.T @ th + self._r_diag
            M_e = s.output_weight * th.T  # g = M_e (Psi xi + d - r)
            cho = sla.cho_factor(H)
            K = -sla.cho_solve(cho, M_e)  # (Nc, Np)
            rows = slice(i * nc, (i + 1) * nc)
            cols = slice(i * npred, (i + 1) * npred)
            self._K_e[rows, cols] = K
            self._K_xi[rows] = K @ self._psi_all[cols]
            self._groups.append(_Group(self, axes=(i,), H=H))
        # dU = K [xi; d; r_g]: one matrix-vector product per step.
        self._K = np.hstack([self._K_xi, self._K_e @ self._D, self._K_e @ self._E])

    def _build_tip_group(self) -> None:
        nc = self.settings.nc_steps
        # T[a, b] = Theta_a^T Theta_b (Nc, Nc): the Hessian's blocks before the Jacobian weights.
        self._T = np.einsum("anc,bnd->abcd", self._theta, self._theta)
        H = np.kron(np.eye(4), np.eye(nc))  # replaced at the first step
        self._groups.append(_Group(self, axes=(0, 1, 2, 3), H=H))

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
        self._s = np.zeros(self._ns)
        self._u_prev = u0.copy()
        self._d = np.zeros(4)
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
        self._times.clear()
        self._fallbacks = 0
        self._qp_calls = 0
        self._active_steps = 0
        self._jw = None
        self._initialised = True

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        """The (4,) motor-angle command (rad) for this period; ``reference_m`` is
        (preview_steps, 4) desired block positions (m), row i at t_k + i Ts."""
        t0 = time.perf_counter()
        if not self._initialised:
            raise RuntimeError("MPC.step called before reset")
        ref = np.asarray(reference_m, dtype=float)
        if ref.ndim != 2 or ref.shape[1] != 4 or ref.shape[0] < self.preview_steps:
            raise ValueError(
                f"reference_m must have shape ({self.preview_steps}, 4), got {ref.shape}"
            )
        y = np.asarray(measurement.blocks_m, dtype=float)
        s = self._s
        if self.settings.offset_free:
            self._d += self.settings.disturbance_gain * (y - s[self._y_slot] - self._d)
        else:
            s[self._y_slot] = y
        xi = np.concatenate([s, self._u_prev])
        r_g = ref.ravel()[self._ref_idx]  # the tracked reference rows, axis-major (4 Np)
        if self.settings.naive:
            du0 = self._naive_moves(xi, r_g, ref)
        else:
            du0 = self._moves(xi, r_g, ref)
        u = self._apply(du0)
        self._s = self._A_all @ s + self._B_all @ u
        dt = time.perf_counter() - t0
        self._last_time = dt
        self._times.append(dt)
        return u

    def stats(self) -> dict[str, float]:
        """Counters and step times (s) of the run so far."""
        t = np.asarray(self._times) if self._times else np.zeros(1)
        return {
            "steps": float(len(self._times)),
            "fallbacks": float(self._fallbacks),
            "qp_solves": float(self._qp_calls),
            "constrained_steps": float(self._active_steps),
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
            dU = self._K @ np.concatenate([xi, self._d, r_g])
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
        bad = self._violations(dU) if s.fast_path else np.ones(4, dtype=bool)
        if not bad.any():
            return dU[:, 0]
        self._active_steps += 1
        for group in self._groups:
            ax = group.idx
            if not bad[ax].any():
                continue
            g = g_all if g_all is not None else -group.H @ dU[ax[0]]
            sol = group.solve(g, self._u_prev[ax])
            if sol is None:
                dU[ax] = 0.0  # fallback: hold the previous command (clipped in _apply)
            else:
                dU[ax] = sol.reshape(len(ax), nc)
        return dU[:, 0]

    def _violations(self, dU: np.ndarray) -> np.ndarray:
        """(4,) True for the axes whose planned moves dU (4, Nc) break a Δu or u bound."""
        # Array methods, not np.any/np.clip: these run every step on tiny arrays.
        up = self._u_prev
        travel = dU.cumsum(axis=1)  # u - u_prev over the control horizon
        bad = abs(dU).max(axis=1) > self._du_max
        bad |= travel.min(axis=1) < self._u_min - up
        bad |= travel.max(axis=1) > self._u_max - up
        return bad

    def _apply(self, du0: np.ndarray) -> np.ndarray:
        """Project the first move onto {|Δu| <= du_max} ∩ {u_min <= u_prev + Δu <= u_max}; when
        the previous command lies outside the travel, move towards it at the Δu limit."""
        up = self._u_prev
        lo = np.maximum(self._u_min - up, -self._du_max)
        hi = np.minimum(self._u_max - up, self._du_max)
        empty = lo > hi
        if empty.any():
            toward = np.clip(
                np.clip(up, self._u_min, self._u_max) - up, -self._du_max, self._du_max
            )
            lo = np.where(empty, toward, lo)
            hi = np.where(empty, toward, hi)
        u = up + np.minimum(np.maximum(du0, lo), hi)
        self._u_prev = u
        return u.copy()

    def _fallback(self, exc: Exception) -> None:
        self._fallbacks += 1
        n = self._fallbacks
        if n <= _WARN_FIRST or n % _WARN_EVERY == 0:
            log.warning(
                "%s: QP back end %r failed (%s); holding the previous command (fallback #%d)",
                self.name,
                self.settings.backend,
                exc,
                n,
            )

    # ------------------------------------------------------------------ naive (benchmark)
    def _naive_moves(self, xi: np.ndarray, r_g: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """The authors' approach: build everything from the ARX models and solve one 4-axis QP
        with ``qpsolvers.solve_qp`` from scratch."""
        import qpsolvers

        from needlebot.controllers.qp.qpsolvers_backend import quiet_qpsolvers

        s, nc, npred = self.settings, self.settings.nc_steps, self.settings.np_steps
        ctx = self.context
        thetas, psis, axes = [], [], []
        for arx in ctx.model.axes:
            ax = build_axis(arx, ctx.delay_s, ctx.ts_s, s)
            axes.append(ax)
            thetas.append(ax.theta / self.rho)
            psis.append(ax.psi / self.rho)
        e = np.repeat(self._d / self.rho, npred) + self._error_matrix(axes) @ r_g
        theta = sla.block_diag(*thetas)
        psi = np.zeros((4 * npred, self._ns + 4))
        for i in range(4):
            rows = slice(i * npred, (i + 1) * npred)
            psi[rows, self._s_off[i] : self._s_off[i + 1]] = psis[i][:, :-1]
            psi[rows, self._ns + i] = psis[i][:, -1]
        if s.track == "blocks":
            jw = s.output_weight * np.eye(4)
        else:
            jw = self._tip_weights(ref[max(ax.j0 for ax in self.axes)])
        W = np.kron(jw, np.eye(npred))
        R = np.kron(np.eye(4), s.du_weight * np.eye(nc))
        H = theta.T @ W @ theta + R
        g = theta.T @ W @ (psi @ xi + e)
        L = np.kron(np.eye(4), np.tril(np.ones((nc, nc))))
        u_prev = np.repeat(self._u_prev, nc)
        ub_u = np.repeat(self._u_max, nc) - u_prev
        lb_u = np.repeat(self._u_min, nc) - u_prev
        G = np.vstack([L, -L])
        h = np.concatenate([ub_u, -lb_u])
        fin = np.isfinite(h)
        lb = np.full(4 * nc, -self._du_max)
        ub = np.full(4 * nc, self._du_max)
        if not np.isfinite(self._du_max):
            lb = ub = None
        self._qp_calls += 1
        try:
            with quiet_qpsolvers():
                x = qpsolvers.solve_qp(
                    H,
                    g,
                    G[fin] if fin.any() else None,
                    h[fin] if fin.any() else None,
                    lb=lb,
                    ub=ub,
                    solver=s.naive_solver,
                    **_naive_tolerances(s.naive_solver, s.eps_abs, s.max_iter),
                )
        except Exception as exc:  # noqa: BLE001 - any back-end failure falls back
            x = None
            err = exc
        else:
            err = RuntimeError("no solution")
        if x is None or not np.all(np.isfinite(x)):
            self._fallback(err)
            return np.zeros(4)
        return np.asarray(x).reshape(4, nc)[:, 0]


class _Group:
    """One QP: the axes it covers, its Hessian and its back end (built lazily, warm-started)."""

    def __init__(self, mpc: MPC, axes: tuple[int, ...], H: np.ndarray) -> None:
        self.mpc = mpc
        self.axes = axes
        self.idx = np.asarray(axes, dtype=int)  # index array, built once (used every step)
        nc = mpc.settings.nc_steps
        k = len(axes)
        self._u_min = mpc._u_min[self.idx]
        self._u_max = mpc._u_max[self.idx]
        self.H = H
        self.cho = sla.cho_factor(H)
        self._G = np.kron(np.eye(k), mpc._L)
        du = mpc._du_max
        self._lb = np.full(k * nc, -du)
        self._ub = np.full(k * nc, du)
        self._lg = np.empty(k * nc)
        self._ug = np.empty(k * nc)
        self._solver = None
        self._new_hessian = False
        self._make_solver(np.zeros(k * nc), np.zeros(k))  # set-up cost outside the steps

    def _make_solver(self, g: np.ndarray, u_prev: np.ndarray) -> None:
        mpc = self.mpc
        nc = mpc.settings.nc_steps
        ax = list(self.axes)
        self._lg[:] = np.repeat(mpc._u_min[ax] - u_prev, nc)
        self._ug[:] = np.repeat(mpc._u_max[ax] - u_prev, nc)
        problem = QPProblem(
            self.H, g, lb=self._lb, ub=self._ub, G=self._G, lg=self._lg, ug=self._ug
        )
        self._solver = make_solver(mpc.settings.backend, problem, mpc._qp_settings)
        self._new_hessian = False

    def reset(self) -> None:
        """Nothing to clear: the solver's warm start from a previous run is harmless."""

    def set_hessian(self, H: np.ndarray) -> None:
        self.H = H
        self.cho = sla.cho_factor(H)
        self._new_hessian = True

    def solve(self, g: np.ndarray, u_prev: np.ndarray) -> np.ndarray | None:
        """Solve for ΔU (k Nc,) given the linear term and the previous commands; None on failure."""
        mpc = self.mpc
        nc = mpc.settings.nc_steps
        k = len(self.axes)
        self._lg.reshape(k, nc)[:] = (self._u_min - u_prev)[:, None]
        self._ug.reshape(k, nc)[:] = (self._u_max - u_prev)[:, None]
        mpc._qp_calls += 1
        try:
            if self._solver is None:
                self._make_solver(g, u_prev)
            P = None
            if self._new_hessian:
                P, self._new_hessian = self.H, False
            sol = self._solver.solve(g, self._lb, self._ub, self._lg, self._ug, P=P)
            if sol.x is None or not np.isfinite(sol.x).all():
                raise QPSolveError("back end returned no finite solution")
            return sol.x
        except Exception as exc:  # noqa: BLE001 - any back-end failure must not crash the run
            mpc._fallback(exc)
            self._solver = None  # rebuild next time (the workspace may be corrupt)
            return None


def _naive_tolerances(solver: str, eps: float, max_iter: int) -> dict:
    if solver == "osqp":
        return {
            "eps_abs": eps,
            "eps_rel": eps,
            "max_iter": max_iter,
            "polishing": True,
            "verbose": False,
        }
    if solver == "daqp":
        return {"primal_tol": eps, "iter_limit": max_iter}
    return {}


def _vec4(x, what: str) -> np.ndarray:
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what} must be 4 finite values, got {np.asarray(x).shape}")
    return v.copy()


def make_mpc(context: ControlContext, name: str = "mpc", **settings) -> MPC:
    """An :class:`MPC` from keyword settings (names of :class:`MPCSettings` fields)."""
    from needlebot.controllers.registry import settings_from_kwargs

    return MPC(context, settings_from_kwargs(MPCSettings, settings, name), name=name)
