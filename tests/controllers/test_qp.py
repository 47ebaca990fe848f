"""The QP back ends agree on one problem; the per-step call gives the full call's bits."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.controllers.qp import QPProblem, QPSolveError, make_solver


def _problem(seed: int = 3, n: int = 12) -> QPProblem:
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    return QPProblem(
        M @ M.T + np.eye(n),
        rng.normal(size=n) * 5,
        lb=-0.3 * np.ones(n),
        ub=0.3 * np.ones(n),
        G=np.tril(np.ones((n, n))),
        lg=-np.ones(n),
        ug=np.ones(n),
    )


def test_qp_backends_agree():
    prob = _problem()
    xs = [
        make_solver(b, prob).solve(prob.q, prob.lb, prob.ub, prob.lg, prob.ug).x
        for b in ("daqp", "osqp", "qpsolvers:daqp")
    ]
    for x in xs:
        assert prob.violation(x) < 1e-8
        np.testing.assert_allclose(x, xs[0], atol=1e-6)


def test_osqp_prints_nothing(capfd):
    """OSQP 1.x prints "Polishing not needed" when no constraint is active; silenced."""
    n = 4
    prob = QPProblem(
        2 * np.eye(n),
        np.full(n, 0.01),
        lb=-np.ones(n),
        ub=np.ones(n),
        G=np.eye(n),
        lg=-np.ones(n),
        ug=np.ones(n),
    )
    for backend in ("osqp", "qpsolvers:osqp"):
        x = make_solver(backend, prob).solve(prob.q, prob.lb, prob.ub, prob.lg, prob.ug).x
        np.testing.assert_allclose(x, -0.005, atol=1e-9)
    out, _ = capfd.readouterr()
    assert out == ""


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_solve_rows_gives_the_bits_of_solve_with_the_problems_simple_bounds(backend):
    """Step after step (warm-started, new linear terms and general rows' bounds, one step with
    other simple bounds in between), ``solve_rows`` gives the bits of a twin's ``solve``."""
    prob = _problem()
    rng = np.random.default_rng(5)
    rows, full = make_solver(backend, prob), make_solver(backend, prob)
    n = prob.n
    for k in range(12):
        q = rng.normal(size=n) * 5
        lg, ug = -rng.uniform(0.2, 1.5, n), rng.uniform(0.2, 1.5, n)
        if k == 5:  # other simple bounds through solve(): solve_rows goes back to the problem's
            lb, ub = np.full(n, -0.1), np.full(n, 0.1)
            x_a = rows.solve(q, lb, ub, lg, ug).x
            x_b = full.solve(q, lb, ub, lg, ug).x
        else:
            x_a = rows.solve_rows(q, lg, ug)
            x_b = full.solve(q, prob.lb, prob.ub, lg, ug).x
        assert x_a.tobytes() == x_b.tobytes(), k
    assert np.any(np.abs(x_a) >= 0.3 - 1e-9)  # a simple bound active at the last step


def test_solve_rows_raises_when_no_optimum():
    prob = _problem()
    solver = make_solver("daqp", prob)
    with pytest.raises(QPSolveError):
        solver.solve_rows(prob.q, np.full(prob.m, 5.0), np.full(prob.m, 6.0))  # infeasible
