"""The QP problem type (needlebot.controllers.qp.problem): defaults for missing bounds, shape
and finiteness checks named, the violation and objective of a point, the one-sided form
qpsolvers takes (dense and sparse), and the settings' defaults."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from needlebot.controllers.qp import QPProblem
from needlebot.controllers.qp.problem import QPError, QPSettings, QPSolution

P = np.array([[2.0, 0.5], [0.5, 1.0]])
Q = np.array([1.0, -1.0])
G = np.array([[1.0, 1.0], [1.0, -1.0], [0.0, 1.0]])


def test_missing_bounds_are_infinite_and_g_empty():
    p = QPProblem(P, Q)
    np.testing.assert_array_equal(p.lb, [-np.inf, -np.inf])
    np.testing.assert_array_equal(p.ub, [np.inf, np.inf])
    assert p.G.shape == (0, 2) and p.lg.shape == (0,) and p.ug.shape == (0,)
    assert (p.n, p.m) == (2, 0)
    assert p.violation(np.array([1e6, -1e6])) == 0.0
    p = QPProblem(P.tolist(), Q.tolist(), G=G)
    np.testing.assert_array_equal(p.lg, np.full(3, -np.inf))
    np.testing.assert_array_equal(p.ug, np.full(3, np.inf))
    assert p.m == 3 and p.P.dtype == float and p.q.dtype == float


def test_violation_is_the_largest_breach_of_any_bound_or_row():
    p = QPProblem(
        P, Q, lb=[-1.0, -2.0], ub=[1.0, 2.0], G=G, lg=[-1.0, -3.0, -0.5], ug=[1.0, 3.0, 0.5]
    )
    assert p.violation(np.array([0.0, 0.0])) == 0.0
    assert p.violation(np.array([1.25, 0.0])) == pytest.approx(0.25)  # ub and G row 0
    assert p.violation(np.array([-1.5, 0.0])) == pytest.approx(0.5)  # lb and G row 0
    assert p.violation(np.array([0.0, 0.75])) == pytest.approx(0.25)  # ug of row 2
    assert p.violation(np.array([0.0, -0.8])) == pytest.approx(0.3)  # lg of row 2
    assert p.violation(np.array([0.5, 0.4])) == pytest.approx(0.0)
    # the general rows alone
    q = QPProblem(P, Q, G=G[:1], lg=[0.5], ug=[0.75])
    assert q.violation(np.array([0.0, 0.0])) == pytest.approx(0.5)
    assert q.violation(np.array([1.0, 0.0])) == pytest.approx(0.25)


def test_objective():
    p = QPProblem(P, Q)
    x = np.array([0.5, -2.0])
    assert p.objective(x) == pytest.approx(0.5 * x @ P @ x + Q @ x)
    assert isinstance(p.objective(x), float)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"P": np.eye(3)}, "P must be (2, 2) for q of length 2, got (3, 3)"),
        ({"lb": np.zeros(3)}, "lb and ub must have shape (2,), got (3,), (2,)"),
        ({"ub": np.zeros(1)}, "lb and ub must have shape (2,), got (2,), (1,)"),
        ({"G": np.ones((2, 3))}, "G must have 2 columns, got (2, 3)"),
        ({"G": G, "lg": np.zeros(2)}, "lg and ug must have shape (3,), got (2,), (3,)"),
        ({"G": G, "ug": np.zeros(4)}, "lg and ug must have shape (3,), got (3,), (4,)"),
        ({"P": np.array([[np.nan, 0], [0, 1]])}, "QP data P contains NaN or inf"),
        ({"q": np.array([np.inf, 0])}, "QP data q contains NaN or inf"),
        ({"G": np.array([[np.nan, 1.0]])}, "QP data G contains NaN or inf"),
    ],
)
def test_malformed_problems_are_named(kw, message):
    args = {"P": P, "q": Q, **kw}
    with pytest.raises(QPError) as info:
        QPProblem(**args)
    assert str(info.value) == message


def test_infinite_bounds_are_allowed():
    QPProblem(
        P, Q, lb=[-np.inf, 0.0], ub=[np.inf, 1.0], G=G, lg=[-np.inf] * 3, ug=[1.0, np.inf, 2.0]
    )


@pytest.mark.parametrize("sparse", [False, True])
def test_the_one_sided_form_keeps_only_the_finite_rows(sparse):
    p = QPProblem(
        P, Q, lb=[-1.0, -2.0], ub=[1.0, 2.0], G=G, lg=[-1.0, -np.inf, -0.5], ug=[1.0, 3.0, np.inf]
    )
    qp = p.to_qpsolvers(sparse=sparse)
    dense = (lambda m: m.toarray()) if sparse else (lambda m: m)
    assert sp.issparse(qp.P) == sparse and sp.issparse(qp.G) == sparse
    np.testing.assert_array_equal(dense(qp.P), P)
    np.testing.assert_array_equal(qp.q, Q)
    # G x <= h: the finite upper rows (0, 1), then the finite lower rows negated (0, 2)
    np.testing.assert_array_equal(dense(qp.G), np.vstack([G[[0, 1]], -G[[0, 2]]]))
    np.testing.assert_array_equal(qp.h, [1.0, 3.0, 1.0, 0.5])
    np.testing.assert_array_equal(qp.lb, [-1.0, -2.0])
    np.testing.assert_array_equal(qp.ub, [1.0, 2.0])
    none = QPProblem(P, Q).to_qpsolvers()
    assert none.G is None and none.h is None
    free_rows = QPProblem(P, Q, G=G).to_qpsolvers()
    assert free_rows.G is None and free_rows.h is None


def test_settings_and_solution_defaults():
    s = QPSettings()
    assert (s.eps_abs, s.eps_rel, s.max_iter, s.polish, s.polish_refine_iter) == (
        1e-9,
        1e-9,
        4000,
        True,
        10,
    )
    sol = QPSolution(x=None, found=False)
    assert (sol.status, sol.iterations, sol.solve_time_s, sol.obj, sol.extras) == (
        "",
        -1,
        0.0,
        None,
        {},
    )
