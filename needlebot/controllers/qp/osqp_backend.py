"""OSQP native back end: set up once (sparse, upper-triangular P), then ``update(q, l, u)`` and a
warm-started ``solve()`` per call. Tolerances are tight by default: at OSQP's own default (1e-3)
the solution misses small Δu bounds by more than the bound itself."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from needlebot.controllers.qp.problem import (
    QPError,
    QPProblem,
    QPSettings,
    QPSolution,
    QPSolveError,
    QPSolver,
)
from needlebot.controllers.qp.quiet import solver_output_silenced

#: OSQP's "infinite" bound magnitude; larger values (and inf) are clipped to it.
_OSQP_INF = 1e30


class OsqpSolver(QPSolver):
    """ADMM solver (OSQP) with a persistent workspace; the constraint matrix is ``[I; G]``."""

    name = "osqp"

    def __init__(self, problem: QPProblem, settings: QPSettings | None = None) -> None:
        super().__init__(problem, settings)
        try:
            import osqp
        except ImportError as exc:  # pragma: no cover - osqp is a dependency
            raise QPError("QP back end 'osqp' is not installed (pip install osqp)") from exc
        self._osqp = osqp
        n, m = problem.n, problem.m
        self._n = n
        # A dense upper-triangle pattern, so that a new P can be written by value later; the
        # CSC data of an upper triangle are P[i, j], i <= j, in column-major order.
        self._P_pattern = np.triu(np.ones((n, n), dtype=bool))
        P = sp.csc_matrix(self._P_pattern.astype(float))
        P.data[:] = problem.P.T[self._P_pattern.T]
        self._A = sp.vstack([sp.eye(n, format="csc"), sp.csc_matrix(problem.G)], format="csc")
        self._l = np.empty(n + m)
        self._u = np.empty(n + m)
        self._fill_bounds(problem.lb, problem.ub, problem.lg, problem.ug)
        s = self.settings
        self._solver = osqp.OSQP()
        self._solver.setup(
            P,
            problem.q.copy(),
            self._A,
            self._l.copy(),
            self._u.copy(),
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            max_iter=s.max_iter,
            polishing=s.polish,
            polish_refine_iter=s.polish_refine_iter,
            warm_starting=True,
            verbose=False,
        )
        self._solved = osqp.SolverStatus.OSQP_SOLVED

    def _fill_bounds(self, lb, ub, lg, ug) -> None:
        n = self._n
        np.clip(ub, -_OSQP_INF, _OSQP_INF, out=self._u[:n])
        np.clip(lb, -_OSQP_INF, _OSQP_INF, out=self._l[:n])
        if lg is not None:
            np.clip(ug, -_OSQP_INF, _OSQP_INF, out=self._u[n:])
            np.clip(lg, -_OSQP_INF, _OSQP_INF, out=self._l[n:])

    def solve(self, q, lb, ub, lg=None, ug=None, P=None) -> QPSolution:
        t0 = time.perf_counter()
        self._fill_bounds(lb, ub, lg, ug)
        if P is not None:
            self._solver.update(Px=np.asarray(P).T[self._P_pattern.T])
        self._solver.update(q=q, l=self._l, u=self._u)
        with solver_output_silenced():
            res = self._solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        if res.info.status_val != self._solved or res.x is None or not np.all(np.isfinite(res.x)):
            raise QPSolveError(f"OSQP did not solve the QP: {res.info.status}")
        return QPSolution(
            x=np.array(res.x),
            found=True,
            status=str(res.info.status),
            iterations=int(res.info.iter),
            solve_time_s=dt,
            obj=float(res.info.obj_val),
        )
