"""The naive MPC step, for the benchmark: rebuild the whole 4-axis QP from the ARX models every
step and solve it with ``qpsolvers.solve_qp`` from scratch (the authors' approach)."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla

from needlebot.controllers.base import ControlContext
from needlebot.controllers.mpc.prediction import build_axis, error_matrix
from needlebot.controllers.mpc.settings import MPCSettings, resolved_delay_s
from needlebot.controllers.qp import QPSettings, QPSolveError
from needlebot.controllers.qp.qpsolvers_backend import quiet_qpsolvers, solver_tolerances


def naive_moves(
    context: ControlContext,
    s: MPCSettings,
    xi: np.ndarray,
    d: np.ndarray,
    r_g: np.ndarray,
    output_weights: np.ndarray,
    u_prev: np.ndarray,
    u_min: np.ndarray,
    u_max: np.ndarray,
    du_max: float,
) -> np.ndarray:
    """The (4,) first moves Δu(k) (rad) of the QP built from scratch.

    ``xi`` is the stacked state ``[s_0..s_3, u(k-1) (4)]``, ``d`` (4,) the disturbance estimate
    (m), ``r_g`` (4 Np,) the tracked reference rows (m), ``output_weights`` (4, 4) the output
    weight matrix (block or tip mode), ``u_prev``/``u_min``/``u_max`` (4,) rad, ``du_max`` the
    Δu bound (rad). Raises :class:`QPSolveError` when the solver finds no finite optimum.
    """
    import qpsolvers

    assert context.model is not None  # the MPC checked it
    nc, npred = s.nc_steps, s.np_steps
    rho = float(context.m_per_rad)
    delay_s = resolved_delay_s(context, s)
    axes = [build_axis(arx, delay_s, context.ts_s, s) for arx in context.model.axes]
    sizes = [ax.A.shape[0] for ax in axes]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    ns = int(offsets[-1])
    e = np.repeat(d / rho, npred) + error_matrix(axes, s, rho) @ r_g
    theta = sla.block_diag(*[ax.theta / rho for ax in axes])
    psi = np.zeros((4 * npred, ns + 4))
    for i, ax in enumerate(axes):
        rows = slice(i * npred, (i + 1) * npred)
        psi[rows, offsets[i] : offsets[i + 1]] = ax.psi[:, :-1] / rho
        psi[rows, ns + i] = ax.psi[:, -1] / rho
    W = np.kron(output_weights, np.eye(npred))
    R = np.kron(np.eye(4), s.du_weight * np.eye(nc))
    H = theta.T @ W @ theta + R
    g = theta.T @ W @ (psi @ xi + e)
    L = np.kron(np.eye(4), np.tril(np.ones((nc, nc))))
    u_prev_all = np.repeat(u_prev, nc)
    G = np.vstack([L, -L])
    h = np.concatenate([np.repeat(u_max, nc) - u_prev_all, u_prev_all - np.repeat(u_min, nc)])
    fin = np.isfinite(h)
    lb: np.ndarray | None = np.full(4 * nc, -du_max)
    ub: np.ndarray | None = np.full(4 * nc, du_max)
    if not np.isfinite(du_max):
        lb = ub = None
    tolerances = QPSettings(eps_abs=s.eps_abs, eps_rel=s.eps_abs, max_iter=s.max_iter)
    with quiet_qpsolvers():
        x = qpsolvers.solve_qp(
            H,
            g,
            G[fin] if fin.any() else None,
            h[fin] if fin.any() else None,
            lb=lb,
            ub=ub,
            solver=s.naive_solver,
            **solver_tolerances(s.naive_solver, tolerances),
        )
    if x is None:
        raise QPSolveError(f"qpsolvers/{s.naive_solver} found no solution")
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (4 * nc,) or not np.isfinite(x).all():
        raise QPSolveError(
            f"qpsolvers/{s.naive_solver} returned {x.shape[0]} values (need {4 * nc} finite)"
        )
    return x.reshape(4, nc)[:, 0]


def naive_step(mpc: Any, ref: np.ndarray) -> np.ndarray:
    """The first moves (4,) rad of ``mpc``'s naive path (:func:`naive_moves` on its state, the
    reference rows ``ref`` (preview, 4) m giving the tip weights); zero on a solver failure."""
    s = mpc.settings
    jw = (
        s.output_weight * np.eye(4)
        if s.track == "blocks"
        else mpc._tip_weights(ref[max(ax.j0 for ax in mpc.axes)])
    )
    mpc._qp_calls += 1
    try:
        return naive_moves(
            mpc.context,
            s,
            mpc._xi,
            mpc._d,
            mpc._r_g,
            jw,
            mpc._u_prev,
            mpc._u_min,
            mpc._u_max,
            mpc._du_max,
        )
    except Exception as exc:  # noqa: BLE001 - any back-end failure falls back
        mpc._fallback(exc)
        return np.zeros(4)
