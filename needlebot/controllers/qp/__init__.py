"""QP back ends for the MPC: a typed problem/solution pair and parametric solvers.

``make_solver(name, problem)`` builds one by name:

- ``"daqp"``: DAQP native, persistent ``daqp.Model``, warm-started (the fast default);
- ``"osqp"``: OSQP native, ``update()`` + warm start, tight tolerances;
- ``"qpsolvers:<solver>"`` or any other name qpsolvers knows (e.g. ``"proxqp"``): the generic
  qpsolvers path, rebuilt every call.
"""

from __future__ import annotations

from needlebot.controllers.qp.daqp_backend import DaqpSolver
from needlebot.controllers.qp.osqp_backend import OsqpSolver
from needlebot.controllers.qp.problem import (
    QPError,
    QPProblem,
    QPSettings,
    QPSolution,
    QPSolveError,
    QPSolver,
)
from needlebot.controllers.qp.qpsolvers_backend import QpsolversSolver, qpsolvers_available

NATIVE_BACKENDS: tuple[str, ...] = ("daqp", "osqp")

__all__ = [
    "NATIVE_BACKENDS",
    "DaqpSolver",
    "OsqpSolver",
    "QPError",
    "QPProblem",
    "QPSettings",
    "QPSolution",
    "QPSolveError",
    "QPSolver",
    "QpsolversSolver",
    "available_backends",
    "make_solver",
    "qpsolvers_available",
]


def available_backends() -> list[str]:
    """Back-end names that :func:`make_solver` accepts on this machine."""
    names = []
    for native in NATIVE_BACKENDS:
        try:
            __import__(native)
            names.append(native)
        except ImportError:  # pragma: no cover
            pass
    return names + [f"qpsolvers:{s}" for s in qpsolvers_available()]


def make_solver(name: str, problem: QPProblem, settings: QPSettings | None = None) -> QPSolver:
    """A parametric solver for ``problem`` by back-end name (see the module docstring)."""
    if name == "daqp":
        return DaqpSolver(problem, settings)
    if name == "osqp":
        return OsqpSolver(problem, settings)
    solver = name.split(":", 1)[1] if name.startswith("qpsolvers:") else name
    if solver in qpsolvers_available():
        return QpsolversSolver(problem, settings, solver=solver)
    raise QPError(f"unknown QP back end {name!r}; available: {', '.join(available_backends())}")
