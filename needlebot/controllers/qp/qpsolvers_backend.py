"""Generic back end: any solver that ``qpsolvers`` knows, chosen by name. Each call builds a
``qpsolvers.Problem`` and solves it from scratch (qpsolvers has no persistent workspace), with the
previous solution as ``initvals`` for the solvers that accept one. Slow but universal: for
cross-checks and users' preference."""

from __future__ import annotations

import contextlib
import time
import warnings

import numpy as np

from needlebot.controllers.qp.problem import (
    QPError,
    QPProblem,
    QPSettings,
    QPSolution,
    QPSolveError,
    QPSolver,
)
from needlebot.controllers.qp.quiet import solver_output_silenced


def qpsolvers_available() -> list[str]:
    """Names of the solvers qpsolvers finds installed."""
    try:
        import qpsolvers
    except ImportError:  # pragma: no cover - qpsolvers is a dependency
        return []
    return sorted(qpsolvers.available_solvers)


class QpsolversSolver(QPSolver):
    """``qpsolvers.solve_problem(..., solver=<name>)`` every call."""

    def __init__(
        self, problem: QPProblem, settings: QPSettings | None = None, solver: str = "osqp"
    ) -> None:
        super().__init__(problem, settings)
        available = qpsolvers_available()
        if solver not in available:
            raise QPError(
                f"qpsolvers has no installed solver {solver!r}; installed: {', '.join(available)}"
            )
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        self._x_prev: np.ndarray | None = None
        self._kwargs = solver_tolerances(solver, self.settings)
        import qpsolvers

        self._sparse = solver in qpsolvers.sparse_solvers

    def solve(self, q, lb, ub, lg=None, ug=None, P=None) -> QPSolution:
        import qpsolvers

        t0 = time.perf_counter()
        base = self.problem
        prob = QPProblem(
            base.P if P is None else P,
            q,
            lb=lb,
            ub=ub,
            G=base.G,
            lg=base.lg if lg is None else lg,
            ug=base.ug if ug is None else ug,
        )
        with quiet_qpsolvers():
            sol = qpsolvers.solve_problem(
                prob.to_qpsolvers(sparse=self._sparse),
                solver=self.solver,
                initvals=self._x_prev,
                **self._kwargs,
            )
        dt = time.perf_counter() - t0
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            raise QPSolveError(f"qpsolvers/{self.solver} did not find an optimum")
        self._x_prev = np.asarray(sol.x)
        return QPSolution(
            x=self._x_prev.copy(),
            found=True,
            status="found",
            solve_time_s=dt,
            obj=prob.objective(self._x_prev),
        )


def solver_tolerances(solver: str, s: QPSettings) -> dict:
    """Map the common tolerances to the solver's own keyword names (where known)."""
    if solver == "osqp":
        return {
            "eps_abs": s.eps_abs,
            "eps_rel": s.eps_rel,
            "max_iter": s.max_iter,
            "polishing": s.polish,
            "polish_refine_iter": s.polish_refine_iter,
            "verbose": False,
        }
    if solver == "daqp":
        return {"primal_tol": s.eps_abs, "iter_limit": s.max_iter}
    return {}


@contextlib.contextmanager
def quiet_qpsolvers():
    """Silence the two notices qpsolvers' calls print every solve: the dense-to-sparse
    conversion (the naive benchmark path converts on purpose, as the authors' code did) and
    OSQP's pending change of ``raise_error``; other warnings pass through. OSQP's unguarded
    print is silenced too (:mod:`.quiet`)."""
    with warnings.catch_warnings(), solver_output_silenced():
        warnings.filterwarnings("ignore", message="Converted matrix")
        warnings.filterwarnings("ignore", message="The default value of raise_error")
        yield
