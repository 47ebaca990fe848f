"""The MPC's QPs: one group per axis (block tracking, decoupled) or one coupled group of the four
axes (tip tracking), each with its Hessian and a warm-started back end built lazily."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg as sla

from needlebot.controllers.qp import QPProblem, QPSolveError, QPSolver, make_solver


def _finite(x: np.ndarray) -> bool:
    """Whether every entry of ``x`` is finite."""
    return math.isfinite(x.dot(x)) or bool(np.isfinite(x).all())


def build_block_groups(mpc: Any) -> None:
    """One QP group per axis (decoupled), and the unconstrained gain ``mpc._K``."""
    s, nc, npred = mpc.settings, mpc.settings.nc_steps, mpc.settings.np_steps
    ns = mpc._ns
    mpc._K_xi = np.zeros((4 * nc, ns + 4))
    mpc._K_e = np.zeros((4 * nc, 4 * npred))
    for i in range(4):
        th = mpc._theta[i]
        H = s.output_weight * th.T @ th + mpc._r_diag
        M_e = s.output_weight * th.T  # g = M_e (Psi xi + d - r)
        cho = sla.cho_factor(H)
        K = -sla.cho_solve(cho, M_e)  # (Nc, Np)
        rows = slice(i * nc, (i + 1) * nc)
        cols = slice(i * npred, (i + 1) * npred)
        mpc._K_e[rows, cols] = K
        mpc._K_xi[rows] = K @ mpc._psi_all[cols]
        mpc._groups.append(QPGroup(mpc, axes=(i,), H=H))
    # dU = K [xi; d; r_g]: one matrix-vector product per step.
    mpc._K = np.hstack([mpc._K_xi, mpc._K_e @ mpc._D, mpc._K_e @ mpc._E])


def build_tip_group(mpc: Any) -> None:
    """One coupled QP group of the four axes (tip tracking); its Hessian is set each step."""
    nc = mpc.settings.nc_steps
    # T[a, b] = Theta_a^T Theta_b (Nc, Nc): the Hessian's blocks before the Jacobian weights.
    mpc._T = np.einsum("anc,bnd->abcd", mpc._theta, mpc._theta)
    H = np.kron(np.eye(4), np.eye(nc))  # replaced at the first step
    mpc._groups.append(QPGroup(mpc, axes=(0, 1, 2, 3), H=H))


class QPGroup:
    """One QP: the axes it covers, its Hessian and its back end (built lazily, warm-started)."""

    def __init__(self, mpc: Any, axes: tuple[int, ...], H: np.ndarray) -> None:
        self.mpc = mpc
        self.axes = axes
        if tuple(axes) != tuple(range(axes[0], axes[0] + len(axes))):
            raise ValueError(f"a QP group's axes must be consecutive, got {axes}")
        self.rows = slice(axes[0], axes[0] + len(axes))  # the axes as a slice (views per step)
        nc = mpc.settings.nc_steps
        k = len(axes)
        self._u_min = mpc._u_min[self.rows].copy()
        self._u_max = mpc._u_max[self.rows].copy()
        self.H = H
        self._neg_H = -H  # the linear term of a block group is (-H) dU0 (see linear_term)
        self.cho = self._built_cho = sla.cho_factor(H)
        self._G = np.kron(np.eye(k), mpc._L)
        du = mpc._du_max
        self._lb = np.full(k * nc, -du)
        self._ub = np.full(k * nc, du)
        self._lg = np.empty(k * nc)
        self._ug = np.empty(k * nc)
        self._x_shape = (k * nc,)  # the solution's
        self._bind_bounds()
        self._solver: QPSolver | None = None
        self._new_hessian = False
        self._built_H = H  # the Hessian the back end is first set up with
        self._set_up = False
        self._make_solver(np.zeros(k * nc), np.zeros(k))  # set-up cost outside the steps

    def copy_for(self, mpc: Any) -> QPGroup:
        """This group, as just built, for ``mpc`` (a copy of the core it belongs to): the same
        Hessian and constraint matrices, new bounds, and a back end of its own, set up as this
        one was at its first solve (not before: most copies never solve a QP)."""
        twin = object.__new__(QPGroup)
        twin.__dict__.update(self.__dict__)
        twin.mpc = mpc
        twin.H, twin.cho = self._built_H, self._built_cho
        twin._neg_H = -twin.H
        twin._lg, twin._ug = np.empty_like(self._lg), np.empty_like(self._ug)
        twin._bind_bounds()
        twin._solver = None
        twin._new_hessian = False
        twin._set_up = True
        return twin

    def _bind_bounds(self) -> None:
        """(k, Nc) views of the travel rows' bounds, and the travel (k, 1) they start from."""
        k, nc = len(self.axes), self.mpc.settings.nc_steps
        self._lg_rows, self._ug_rows = self._lg.reshape(k, nc), self._ug.reshape(k, nc)
        self._u_min_col, self._u_max_col = self._u_min[:, None], self._u_max[:, None]
        self._u_min_one, self._u_max_one = self._u_min[0], self._u_max[0]  # np.float64

    def _make_solver(self, g: np.ndarray, u_prev: np.ndarray, H: np.ndarray | None = None) -> None:
        mpc = self.mpc
        nc = mpc.settings.nc_steps
        ax = list(self.axes)
        self._lg[:] = np.repeat(mpc._u_min[ax] - u_prev, nc)
        self._ug[:] = np.repeat(mpc._u_max[ax] - u_prev, nc)
        problem = QPProblem(
            self.H if H is None else H,
            g,
            lb=self._lb,
            ub=self._ub,
            G=self._G,
            lg=self._lg,
            ug=self._ug,
        )
        self._solver = make_solver(mpc.settings.backend, problem, mpc._qp_settings)
        self._new_hessian = False

    def reset(self) -> None:
        """Nothing to clear: the solver's warm start from a previous run is harmless."""

    def set_hessian(self, H: np.ndarray) -> None:
        self.H = H
        self._neg_H = -H
        self.cho = sla.cho_factor(H)
        self._new_hessian = True

    def linear_term(self, du_free: np.ndarray) -> np.ndarray:
        """The QP's linear term ``-H du_free`` (k Nc,) for the unconstrained optimum
        ``du_free`` (k Nc,): ``(-H) @ du_free`` by the same gemv (``dot`` has less overhead
        than the matmul ufunc, with or without an output buffer)."""
        return self._neg_H.dot(du_free)

    def solve(self, g: np.ndarray, u_prev: np.ndarray) -> np.ndarray | None:
        """Solve for ΔU (k Nc,) given the linear term and the previous commands; None on failure."""
        mpc = self.mpc
        if self._set_up:  # a copy's first solve: its back end set up first as a new group's
            k = len(self.axes)
            self._set_up, pending = False, self._new_hessian
            self._make_solver(np.zeros(k * mpc.settings.nc_steps), np.zeros(k), self._built_H)
            self._new_hessian = pending
        if len(self.axes) == 1:  # one float difference, filled in (the same IEEE subtraction)
            up = u_prev[0]
            self._lg.fill(self._u_min_one - up)
            self._ug.fill(self._u_max_one - up)
        else:
            u_col = u_prev[:, None]
            np.subtract(self._u_min_col, u_col, out=self._lg_rows)
            np.subtract(self._u_max_col, u_col, out=self._ug_rows)
        mpc._qp_calls += 1
        try:
            solver = self._solver
            if solver is None:
                self._make_solver(g, u_prev)
                solver = self._solver
                assert solver is not None
            P = None
            if self._new_hessian:
                P, self._new_hessian = self.H, False
            x = solver.solve_rows(g, self._lg, self._ug, P=P)
            # x.x finite is the cheap sufficient test (a nan or inf in x makes it so); the
            # exact one only when it fails
            if x.shape != self._x_shape or not _finite(x):
                need = self._x_shape[0]
                raise QPSolveError(f"back end returned {x.size} values, need {need} finite ones")
            return x
        except Exception as exc:  # noqa: BLE001 - any back-end failure must not crash the run
            mpc._fallback(exc)
            self._solver = None  # rebuild next time (the workspace may be corrupt)
            return None
