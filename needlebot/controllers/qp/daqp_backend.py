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
        self._own_simple = True  # the simple rows hold the problem's bounds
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
        # the simple rows now hold these bounds, not necessarily the problem's
        self._own_simple = lb is self.problem.lb and ub is self.problem.ub
        x, fval, flag, info = self._run(q, P)
        return QPSolution(
            x=np.asarray(x),
            found=True,
            status=f"exitflag {flag}",
            iterations=int(info.get("iterations", -1)),
            solve_time_s=time.perf_counter() - t0,
            obj=float(fval),
        )

    def solve_rows(self, q, lg, ug, P=None) -> np.ndarray:
        """:meth:`QPSolver.solve_rows`: only the general rows' bounds are clipped in (the
        simple rows keep the problem's), and no :class:`QPSolution` is built."""
        bu, bl, gu, gl = self._parts
        if not self._own_simple:
            p = self.problem
            assert p.lb is not None and p.ub is not None  # set by QPProblem.__post_init__
            np.minimum(p.ub, _DAQP_INF, out=bu)
            np.maximum(p.lb, -_DAQP_INF, out=bl)
            self._own_simple = True
        np.minimum(ug, _DAQP_INF, out=gu)
        np.maximum(lg, -_DAQP_INF, out=gl)
        return self._run(q, P)[0]

    def _run(self, q: np.ndarray, P: np.ndarray | None) -> tuple:
        """Update the workspace (the linear term, the bounds, the Hessian when given) and solve:
        DAQP's (x, fval, exitflag, info); QPSolveError when it finds no optimum."""
        model = self._model
        if P is not None:
            model.update(H=np.ascontiguousarray(P), f=q, bupper=self._bupper, blower=self._blower)
        else:
            model.update(f=q, bupper=self._bupper, blower=self._blower)
        out = model.solve()
        if out[2] < 1:
            raise QPSolveError(f"DAQP did not find an optimum (exit flag {out[2]})")
        return out
