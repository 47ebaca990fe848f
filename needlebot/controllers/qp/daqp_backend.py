"""DAQP native back end: a ``daqp.Model`` workspace set up once, updated and warm-started (the
active set of the previous solve is the starting guess) every call."""

from __future__ import annotations

import time

import numpy as np

from needlebot.controllers.qp.problem import (
    QPError,
    QPProblem,
    QPSettings,
    QPSolution,
    QPSolveError,
    QPSolver,
)

#: DAQP's own "infinite" bound magnitude; larger values (and inf) are clipped to it.
_DAQP_INF = 1e30


class DaqpSolver(QPSolver):
    """Dense dual active-set solver (DAQP), warm-started through a persistent ``daqp.Model``."""

    name = "daqp"

    def __init__(self, problem: QPProblem, settings: QPSettings | None = None) -> None:
        super().__init__(problem, settings)
        try:
            import daqp
        except ImportError as exc:  # pragma: no cover - daqp is a dependency
            raise QPError("QP back end 'daqp' is not installed (pip install daqp)") from exc
        n, m = problem.n, problem.m
        self._n = n
        self._bupper = np.empty(n + m)
        self._blower = np.empty(n + m)
        # the simple and the general rows' parts, clipped into in one call each
        self._parts = (self._bupper[:n], self._blower[:n], self._bupper[n:], self._blower[n:])
        self._fill_bounds(problem.lb, problem.ub, problem.lg, problem.ug)
        self._model = daqp.Model()
        self._model.settings = {
            "primal_tol": self.settings.eps_abs,
            "iter_limit": self.settings.max_iter,
        }
        flag, _ = self._model.setup(
            np.ascontiguousarray(problem.P),
            np.ascontiguousarray(problem.q),
            np.ascontiguousarray(problem.G),
            self._bupper,
            self._blower,
        )
        if flag < 0:
            raise QPError(f"DAQP set-up failed with exit flag {flag}")

    def _fill_bounds(self, lb, ub, lg, ug) -> None:
        bu, bl, gu, gl = self._parts
        np.minimum(ub, _DAQP_INF, out=bu)
        np.maximum(lb, -_DAQP_INF, out=bl)
        if lg is not None:
            np.minimum(ug, _DAQP_INF, out=gu)
            np.maximum(lg, -_DAQP_INF, out=gl)
        else:  # the rows keep what they held, clipped again (as before)
            np.minimum(gu, _DAQP_INF, out=gu)
            np.maximum(gl, -_DAQP_INF, out=gl)

    def solve(self, q, lb, ub, lg=None, ug=None, P=None) -> QPSolution:
        t0 = time.perf_counter()
        self._fill_bounds(lb, ub, lg, ug)
        model = self._model
        if P is not None:
            model.update(H=np.ascontiguousarray(P), f=q, bupper=self._bupper, blower=self._blower)
        else:
            model.update(f=q, bupper=self._bupper, blower=self._blower)
        x, fval, flag, info = model.solve()
        dt = time.perf_counter() - t0
        if flag < 1:
            raise QPSolveError(f"DAQP did not find an optimum (exit flag {flag})")
        return QPSolution(
            x=np.asarray(x),
            found=True,
            status=f"exitflag {flag}",
            iterations=int(info.get("iterations", -1)),
            solve_time_s=dt,
            obj=float(fval),
        )
