"""The QP back ends agree on one problem."""

from __future__ import annotations

import numpy as np

from needlebot.controllers.qp import QPProblem, make_solver


def test_qp_backends_agree():
    rng = np.random.default_rng(3)
    n = 12
    M = rng.normal(size=(n, n))
    prob = QPProblem(
        M @ M.T + np.eye(n),
        rng.normal(size=n) * 5,
        lb=-0.3 * np.ones(n),
        ub=0.3 * np.ones(n),
        G=np.tril(np.ones((n, n))),
        lg=-np.ones(n),
        ug=np.ones(n),
    )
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
