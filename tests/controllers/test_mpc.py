"""MPC on the linear surrogate: the optimum, the bounds, offset-free, delay, tip mode, the naive
path, fallbacks and settings."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from controllers.surrogate import (
    RHO,
    STEP,
    TS,
    LinearPlant,
    axis,
    context,
    plant_model,
    run,
    sines,
    step_ref,
)
from needlebot.controllers import Measurement, create
from needlebot.controllers.base import ControlContext
from needlebot.controllers.mpc import MPC, MPCConfigError, MPCSettings, effective_arx
from needlebot.controllers.mpc import qpgroup as mpc_qpgroup
from needlebot.controllers.qp import QPSolution, QPSolveError, QPSolver
from needlebot.core.config import ConfigError
from needlebot.core.errors import RunError
from needlebot.kinematics import Geometry


@pytest.mark.parametrize("tail", ["hold", "reference"])
def test_unconstrained_mpc_equals_closed_form(tail):
    """Free response and step responses simulated on the plant itself give the least-squares
    optimum; the MPC's move (fast path and QP path) must be that optimum's first move. Beyond Nc
    the input is held, or follows the reference: Δu(k+m) = (r(k+1+m) - r(k+m)) / G."""
    npred, nc, w_du = 20, 8, 0.3
    settings = dict(
        np_steps=npred,
        nc_steps=nc,
        input_tail=tail,
        du_weight=w_du,
        travel_bounds=False,
        max_motor_speed_rad_s=math.inf,
        offset_free=False,
    )
    model = plant_model(poles=(0.5, 0.2))
    rng = np.random.default_rng(1)
    for fast in (True, False):
        ctrl = create(
            "mpc-delay-aware", context(model), fast_path=fast, delay_compensation="off", **settings
        )
        p = LinearPlant(model)
        ctrl.reset(Measurement(0.0, p.output()), np.zeros(4))
        for k in range(15):  # random excitation, so that the state is not trivial
            u = ctrl.step(
                Measurement(k * TS, p.output()), rng.normal(0, 3e-3, (ctrl.preview_steps, 4))
            )
            p.apply(u)
        ref = rng.normal(0, 3e-3, (ctrl.preview_steps, 4))
        u_prev = ctrl._u_prev.copy()

        def outputs(moves: np.ndarray, p=p, u_prev=u_prev, ref=ref) -> np.ndarray:
            """Plant outputs y(k+1 .. k+npred) (npred, 4) for the moves (nc, 4) from now."""
            q = LinearPlant(model)
            q.yh, q.uh, q.queue = p.yh.copy(), p.uh.copy(), []
            u, out = u_prev.copy(), []
            for j in range(npred):
                if j < nc:
                    u = u + moves[j]
                elif tail == "reference":
                    u = u + (ref[j + 1] - ref[j]) / RHO  # the surrogate's static gain is RHO
                q.apply(u)
                out.append(q.output())
            return np.array(out)

        free = outputs(np.zeros((nc, 4)))
        expected = np.empty(4)
        for ax in range(4):
            theta = np.empty((npred, nc))
            for i in range(nc):
                m = np.zeros((nc, 4))
                m[i, ax] = 1.0
                theta[:, i] = outputs(m)[:, ax] - free[:, ax]
            r = ref[1 : npred + 1, ax]
            H = theta.T @ theta + w_du * RHO**2 * np.eye(nc)
            expected[ax] = np.linalg.solve(H, theta.T @ (r - free[:, ax]))[0]
        du = ctrl.step(Measurement(15 * TS, p.output()), ref) - u_prev
        np.testing.assert_allclose(du, expected, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("backend,eps", [("daqp", 1e-9), ("osqp", 1e-9), ("osqp", 1e-3)])
def test_bounds_never_violated(backend, eps):
    speed = 30.0  # rad/s -> 0.3 rad per period, active on the sines and the steps
    travel = 0.012  # m: the sines (18.5 mm) saturate
    ctx = context(travel_m=travel)
    ctrl = create("mpc-delay-aware", ctx, backend=backend, eps_abs=eps, max_motor_speed_rad_s=speed)

    def ref(t):
        return sines(t) + (0.004 if t > 1.0 else 0.0)

    _, U = run(ctrl, plant_model(), ref, 300, noise=2e-6)
    du = np.diff(np.vstack([np.zeros(4), U]), axis=0)
    assert np.abs(du).max() <= speed * TS + 1e-12
    assert U.max() <= travel / RHO + 1e-12 and U.min() >= -travel / RHO - 1e-12
    st = ctrl.stats()
    assert st["constrained_steps"] > 50 and st["fallbacks"] == 0
    assert np.isclose(np.abs(du).max(), speed * TS)  # the bound is reached, not just avoided


def test_offset_free_with_gain_error_and_disturbance():
    truth = plant_model(gain=1.2 * RHO, poles=(0.4, 0.1))
    dist = np.array([3e-4, -2e-4, 1e-4, 5e-4])
    ctrl = create("mpc-delay-aware", context(plant_model()))
    Y, _ = run(ctrl, truth, step_ref, 300, dist=dist)
    np.testing.assert_allclose(Y[-1], STEP, atol=1e-9)
    # The paper's MPC (no disturbance model) keeps an error: the test can tell them apart.
    paper = create("mpc-paper", context(plant_model()))
    Yp, _ = run(paper, truth, step_ref, 300, dist=dist)
    assert np.abs(Yp[-1] - STEP).max() > 1e-5


def test_delay_aware_mpc_beats_paper_mpc():
    D = 15
    t = np.arange(400) * TS
    R = np.array([sines(x) for x in t])
    errs = {}
    for name in ("mpc-delay-aware", "mpc-paper"):
        ctrl = create(name, context(delay_s=D * TS))
        Y, _ = run(ctrl, plant_model(), sines, 400, delay_steps=D, noise=1e-6)
        errs[name] = np.std(Y[100:, 1] - R[100:, 1], ddof=1)
    assert create("mpc-delay-aware", context(delay_s=D * TS)).preview_steps == 1 + D + 60
    assert errs["mpc-delay-aware"] < 0.02 * errs["mpc-paper"]
    assert errs["mpc-delay-aware"] < 2e-5  # m


def test_fractional_delay_model():
    arx = axis()
    a, b, nk = effective_arx(arx, 0.0525, TS)  # 5.25 periods
    assert nk == 1 + 5
    np.testing.assert_allclose(b, arx.b[0] * np.array([0.75, 0.25]))
    _, b2, nk2 = effective_arx(arx, 0.05, TS)
    assert nk2 == 6 and len(b2) == 1


def test_tip_tracking_reaches_tip_target():
    g = Geometry()
    q_target = g.inverse(np.array([0.004, -0.003, -0.048]))
    ctrl = create("mpc-delay-aware", context(), track="tip")
    Y, _ = run(ctrl, plant_model(), lambda t: q_target, 200)
    assert np.linalg.norm(g.forward(Y[-1]) - g.forward(q_target)) < 1e-7


def test_naive_mpc_matches_fast_mpc():
    fast = create("mpc-delay-aware", context(delay_s=0.03))
    naive = create("mpc-delay-aware", context(delay_s=0.03), naive=True, naive_solver="daqp")
    _, U1 = run(fast, plant_model(), sines, 40)
    _, U2 = run(naive, plant_model(), sines, 40)
    np.testing.assert_allclose(U1, U2, atol=1e-7)


def test_the_qp_plans_within_the_speed_bound():
    """With the Δu bound active over several steps of the control horizon, the QP's first move
    is the one of the same problem solved whole (the naive path), and every planned move keeps
    to the bound: a QP whose Δu bounds are wider than the drive's plans moves it cannot make,
    and its first move (clipped afterwards) is not the optimum's."""
    speed = 300.0  # rad/s -> 3 rad (0.95 mm) per period: the steps take 2 to 6 periods
    fast = create("mpc-delay-aware", context(delay_s=0.03), max_motor_speed_rad_s=speed)
    naive = create(
        "mpc-delay-aware",
        context(delay_s=0.03),
        naive=True,
        naive_solver="daqp",
        max_motor_speed_rad_s=speed,
    )
    _, U1 = run(fast, plant_model(), step_ref, 35)
    _, U2 = run(naive, plant_model(), step_ref, 35)
    assert fast.stats()["constrained_steps"] >= 5
    np.testing.assert_allclose(U1, U2, atol=1e-6)
    core = getattr(fast, "core", fast)
    for group in core._groups:
        np.testing.assert_array_equal(group._ub, speed * TS)
        np.testing.assert_array_equal(group._lb, -speed * TS)


def test_solver_failure_falls_back(monkeypatch, caplog):
    class Broken(QPSolver):
        def solve(self, *args, **kwargs):
            raise QPSolveError("simulated back-end failure")

    monkeypatch.setattr(mpc_qpgroup, "make_solver", lambda name, p, st: Broken(p, st))
    ctrl = create("mpc-delay-aware", context(), max_motor_speed_rad_s=5.0)
    with caplog.at_level(logging.WARNING, logger="needlebot.controllers.mpc"):
        Y, U = run(ctrl, plant_model(), step_ref, 20)
    st = ctrl.stats()
    assert st["fallbacks"] > 0
    assert any("fallback" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(U[-1], U[0])  # held the previous command
    assert np.all(np.isfinite(U))


@pytest.mark.parametrize("bad", [np.zeros(3), np.full(30, np.nan), None])
def test_wrong_or_non_finite_qp_result_falls_back(monkeypatch, bad):
    """A back end that returns a vector of the wrong length, NaN or nothing is a failure."""

    class Wrong(QPSolver):
        def solve(self, *args, **kwargs):
            return QPSolution(x=bad, found=True, status="found")

    monkeypatch.setattr(mpc_qpgroup, "make_solver", lambda name, p, st: Wrong(p, st))
    ctrl = create("mpc-delay-aware", context(), max_motor_speed_rad_s=5.0)
    _, U = run(ctrl, plant_model(), step_ref, 20)
    assert ctrl.stats()["fallbacks"] > 0
    assert np.all(np.isfinite(U))
    np.testing.assert_array_equal(U[-1], U[0])


def test_mpc_settings_validation():
    with pytest.raises(ConfigError, match="unknown key 'horizon_np'"):
        create("mpc-delay-aware", context(), horizon_np=10)
    with pytest.raises(ConfigError, match="'np_steps' must be an integer.*10.5"):
        create("mpc-delay-aware", context(), np_steps=10.5)
    with pytest.raises(ConfigError, match="'track' must be one of 'blocks', 'tip'.*'tipp'"):
        create("mpc-delay-aware", context(), track="tipp")
    with pytest.raises(MPCConfigError, match="nc_steps=20, np_steps=10"):
        MPCSettings(np_steps=10, nc_steps=20)
    with pytest.raises(MPCConfigError, match="model"):
        MPC(ControlContext(ts_s=TS, geometry=Geometry(), m_per_rad=RHO))
    ctrl = create("mpc-delay-aware", context())
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    with pytest.raises(RunError, match="reference_m"):
        ctrl.step(Measurement(0.0, np.zeros(4)), np.zeros((3, 4)))
