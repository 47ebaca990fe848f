"""A typed QP problem / solution pair (in the style of ``qpsolvers.Problem`` / ``Solution``) and
the interface of a *parametric* QP solver: one whose constant matrices are set up once and whose
per-step data (linear term, bounds) change.

Problem form (two-sided general rows, as DAQP and OSQP take them natively):

    minimize    1/2 x^T P x + q^T x
    subject to  lb <= x <= ub          (simple bounds, length n)
                lg <= G x <= ug        (general constraints, G (m, n))

Infinite bounds are allowed (``+-inf``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from needlebot.core.errors import RunError, UserError


class QPError(UserError):
    """A QP that is malformed (shapes, NaN) or a backend that cannot be used."""


class QPSolveError(RunError):
    """A backend failed to return an optimal solution (infeasible, iteration limit, crash)."""


@dataclass(frozen=True)
class QPSettings:
    """Solver settings common to the back ends.

    Attributes:
        eps_abs: absolute feasibility / optimality tolerance (OSQP's ``eps_abs``, DAQP's
            ``primal_tol``); tight by default because the MPC's bounds are small (rad).
        eps_rel: relative tolerance (OSQP ``eps_rel``).
        max_iter: iteration limit.
        polish: OSQP solution polishing (recovers the active set's exact solution).
        polish_refine_iter: OSQP's iterative-refinement steps of the polished solution. At
            OSQP's default (3) polishing fails on most of the MPC's QPs when they come through
            qpsolvers (one-sided rows ``G x <= h``, ``-G x <= -l``), leaving the ADMM solution,
            ~1e-4 rad off; 10 recovers the exact one.
    """

    eps_abs: float = 1e-9
    eps_rel: float = 1e-9
    max_iter: int = 4000
    polish: bool = True
    polish_refine_iter: int = 10


@dataclass(eq=False)
class QPProblem:
    """``min 1/2 x'Px + q'x  s.t.  lb <= x <= ub,  lg <= G x <= ug`` (shapes: P (n, n), q (n,),
    G (m, n), lg/ug (m,), lb/ub (n,); G may be None)."""

    P: np.ndarray
    q: np.ndarray
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    G: np.ndarray | None = None
    lg: np.ndarray | None = None
    ug: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.P = np.asarray(self.P, dtype=float)
        self.q = np.asarray(self.q, dtype=float)
        n = self.q.shape[0]
        if self.P.shape != (n, n):
            raise QPError(f"P must be ({n}, {n}) for q of length {n}, got {self.P.shape}")
        self.lb = np.full(n, -np.inf) if self.lb is None else np.asarray(self.lb, dtype=float)
        self.ub = np.full(n, np.inf) if self.ub is None else np.asarray(self.ub, dtype=float)
        if self.lb.shape != (n,) or self.ub.shape != (n,):
            raise QPError(f"lb and ub must have shape ({n},), got {self.lb.shape}, {self.ub.shape}")
        if self.G is None:
            self.G = np.zeros((0, n))
        self.G = np.asarray(self.G, dtype=float)
        m = self.G.shape[0]
        if self.G.shape != (m, n):
            raise QPError(f"G must have {n} columns, got {self.G.shape}")
        self.lg = np.full(m, -np.inf) if self.lg is None else np.asarray(self.lg, dtype=float)
        self.ug = np.full(m, np.inf) if self.ug is None else np.asarray(self.ug, dtype=float)
        if self.lg.shape != (m,) or self.ug.shape != (m,):
            raise QPError(f"lg and ug must have shape ({m},), got {self.lg.shape}, {self.ug.shape}")
        for name in ("P", "q", "G"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise QPError(f"QP data {name} contains NaN or inf")

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @property
    def m(self) -> int:
        return self._G.shape[0]

    @property
    def _G(self) -> np.ndarray:
        assert self.G is not None  # set by __post_init__
        return self.G

    def violation(self, x: np.ndarray) -> float:
        """Largest bound or constraint violation of ``x`` (>= 0)."""
        assert self.lb is not None and self.ub is not None
        assert self.lg is not None and self.ug is not None  # set by __post_init__
        gx = self._G @ x
        parts = [self.lb - x, x - self.ub, self.lg - gx, gx - self.ug, [0.0]]
        return float(max(np.max(p) for p in parts if len(p)))

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.P @ x + self.q @ x)

    def to_qpsolvers(self, sparse: bool = False):
        """The same problem as a ``qpsolvers.Problem`` (one-sided ``G x <= h``); ``sparse``
        passes P and G as CSC matrices (what sparse solvers such as OSQP take)."""
        import qpsolvers
        import scipy.sparse as sp

        assert self.lg is not None and self.ug is not None  # set by __post_init__
        fin_u = np.isfinite(self.ug)
        fin_l = np.isfinite(self.lg)
        G = np.vstack([self._G[fin_u], -self._G[fin_l]])
        h = np.concatenate([self.ug[fin_u], -self.lg[fin_l]])
        P = sp.csc_matrix(self.P) if sparse else self.P
        G = sp.csc_matrix(G) if sparse else G
        return qpsolvers.Problem(
            P,
            self.q,
            G=G if len(h) else None,
            h=h if len(h) else None,
            lb=self.lb,
            ub=self.ub,
        )


@dataclass
class QPSolution:
    """The result of one solve.

    Attributes:
        x: (n,) primal solution, or None when not found.
        found: True when the backend reports an optimal solution.
        status: the backend's status text.
        iterations: iterations the backend used (-1 when unknown).
        solve_time_s: wall time of the backend call (s).
        obj: objective value at ``x`` (None when not found).
    """

    x: np.ndarray | None
    found: bool
    status: str = ""
    iterations: int = -1
    solve_time_s: float = 0.0
    obj: float | None = None
    extras: dict = field(default_factory=dict)


class QPSolver(ABC):
    """A parametric QP solver: ``P`` and ``G`` are fixed at construction (``P`` may be replaced
    with :meth:`solve`'s ``P`` argument when the back end supports it); per call only the linear
    term and the bounds change. Implementations warm-start from the previous solution."""

    name: str = "abstract"

    def __init__(self, problem: QPProblem, settings: QPSettings | None = None) -> None:
        self.problem = problem
        self.settings = settings or QPSettings()

    @abstractmethod
    def solve(
        self,
        q: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        lg: np.ndarray | None = None,
        ug: np.ndarray | None = None,
        P: np.ndarray | None = None,
    ) -> QPSolution:
        """Solve with new data; raise :class:`QPSolveError` when no optimum is found."""

    def solve_rows(
        self,
        q: np.ndarray,
        lg: np.ndarray,
        ug: np.ndarray,
        P: np.ndarray | None = None,
    ) -> np.ndarray:
        """The solution x (n,) for a new linear term ``q`` (n,) and general rows' bounds
        ``lg``/``ug`` (m,), the simple bounds those of :attr:`problem`; raise
        :class:`QPSolveError` when no optimum is found. The per-step call of a parametric QP:
        a back end may override it without building a :class:`QPSolution`."""
        p = self.problem
        assert p.lb is not None and p.ub is not None  # set by QPProblem.__post_init__
        x = self.solve(q, p.lb, p.ub, lg, ug, P=P).x
        if x is None:
            raise QPSolveError(f"{self.name}: no solution vector")
        return np.asarray(x, dtype=float).reshape(-1)
