"""The condensed prediction against a simulation of the realisation: Θ column i is the output
response to a unit move Δu(k+i), Ψ the free response from ξ(k)."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.controllers.mpc.prediction import condensed_prediction


def _simulate(A, B, C, xi0, moves, steps):
    """Outputs y(k) … y(k+steps-1) from ξ(k) = [s; u(k-1)] under the moves Δu(k), …"""
    s, u = xi0[:-1].copy(), xi0[-1]
    out = []
    for t in range(steps):
        out.append((C @ s).item())
        u = u + (moves[t] if t < len(moves) else 0.0)
        s = A @ s + B[:, 0] * u
    return np.array(out)


@pytest.mark.parametrize("j0, np_steps, nc_steps", [(1, 12, 5), (3, 10, 10), (6, 8, 3), (2, 4, 1)])
def test_theta_and_psi_are_the_realisations_responses(j0, np_steps, nc_steps):
    rng = np.random.default_rng(j0 + np_steps)
    n = 4
    A = rng.normal(size=(n, n)) * 0.3
    B, C = rng.normal(size=(n, 1)), rng.normal(size=(1, n))
    psi, theta = condensed_prediction(A, B, C, j0, np_steps, nc_steps)
    assert psi.shape == (np_steps, n + 1) and theta.shape == (np_steps, nc_steps)
    lags = slice(j0, j0 + np_steps)
    for i in range(nc_steps):
        y = _simulate(A, B, C, np.zeros(n + 1), np.eye(nc_steps)[i], j0 + np_steps)
        np.testing.assert_allclose(theta[:, i], y[lags], rtol=1e-12, atol=1e-12)
    xi0 = rng.normal(size=n + 1)
    y = _simulate(A, B, C, xi0, [], j0 + np_steps)
    np.testing.assert_allclose(psi @ xi0, y[lags], rtol=1e-12, atol=1e-12)
