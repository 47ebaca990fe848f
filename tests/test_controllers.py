"""Controllers (MPC, PID, registry, QP back ends) on a linear surrogate of the plant.

The surrogate axis: 2nd-order ARX, poles 0.3 and 0.1 at Ts = 0.01 s (a ~20 Hz position servo),
input delay nk = 1, static gain m_per_rad = 0.002 / (2 pi) m/rad.
"""

from __future__ import annotations

import logging
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from needlebot.arx import ARXModel, PlantModel
from needlebot.controllers import (
    ControllerSettingsError,
    Measurement,
    UnknownControllerError,
    available,
    create,
    register,
    unregister,
)
from needlebot.controllers import mpc as mpc_mod
from needlebot.controllers.base import ControlContext
from needlebot.controllers.mpc import MPC, MPCSettings, effective_arx
from needlebot.controllers.pid import PIDSettings, tune_pid
from needlebot.controllers.qp import QPProblem, QPSolveError, make_solver
from needlebot.kinematics import Geometry

RHO = 0.002 / (2 * np.pi)
TS = 0.01
ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------- surrogate
def axis(gain: float = RHO, poles=(0.3, 0.1), nk: int = 1) -> ARXModel:
    a = np.array([-(poles[0] + poles[1]), poles[0] * poles[1]])
    return ARXModel(a=a, b=np.array([gain * (1 + a.sum())]), nk=nk, ts_s=TS)


def plant_model(**kw) -> PlantModel:
    return PlantModel(axes=tuple(axis(**kw) for _ in range(4)), ts_s=TS)


def context(model=None, delay_s=0.0, travel_m=None) -> ControlContext:
    g = Geometry()
    umax = (g.q_max if travel_m is None else np.full(4, travel_m)) / RHO
    return ControlContext(
        ts_s=TS,
        geometry=g,
        m_per_rad=RHO,
        model=model or plant_model(),
        delay_s=delay_s,
        u_min_rad=-umax,
        u_max_rad=umax,
    )


class LinearPlant:
    """ARX axes driven by the command delayed by ``delay_steps``; starts at rest on ``u0``."""

    def __init__(self, model: PlantModel, delay_steps: int = 0, u0=None, hist: int = 64):
        u0 = np.zeros(4) if u0 is None else np.asarray(u0, float)
        self.axes = model.axes
        self.yh = np.array([np.full(hist, a.static_gain * u0[i]) for i, a in enumerate(self.axes)])
        self.uh = np.tile(np.asarray(u0, float)[:, None], (1, hist))
        self.queue = [np.array(u0, float)] * delay_steps

    def output(self) -> np.ndarray:
        return np.array(
            [
                -a.a @ self.yh[i, : a.na] + a.b @ self.uh[i, a.nk - 1 : a.nk - 1 + a.nb]
                for i, a in enumerate(self.axes)
            ]
        )

    def apply(self, u_sent: np.ndarray) -> None:
        y = self.output()
        self.queue.append(np.array(u_sent, float))
        ua = self.queue.pop(0)
        self.yh = np.roll(self.yh, 1, axis=1)
        self.yh[:, 0] = y
        self.uh = np.roll(self.uh, 1, axis=1)
        self.uh[:, 0] = ua


def run(ctrl, model, ref_fn, n, delay_steps=0, dist=None, noise=0.0, seed=0):
    """Closed loop for n periods; returns outputs Y (n, 4) (m) and commands U (n, 4) (rad)."""
    rng = np.random.default_rng(seed)
    dist = np.zeros(4) if dist is None else dist
    p = LinearPlant(model, delay_steps)
    Y, U = np.zeros((n, 4)), np.zeros((n, 4))
    ctrl.reset(Measurement(0.0, p.output() + dist), np.zeros(4))
    for k in range(n):
        y = p.output() + dist
        ref = np.array([ref_fn((k + i) * TS) for i in range(ctrl.preview_steps)])
        U[k] = ctrl.step(Measurement(k * TS, y + noise * rng.standard_normal(4)), ref)
        p.apply(U[k])
        Y[k] = y
    return Y, U


def sines(t: float) -> np.ndarray:
    """SPEC §6 references (m)."""
    return np.clip(
        0.0185 * np.array([np.sin(t), np.sin(2 * t), np.sin(t + np.pi), np.sin(2 * t + np.pi)]),
        -0.02,
        0.02,
    )


STEP = np.array([0.006, -0.004, 0.003, 0.005])


def step_ref(t: float) -> np.ndarray:
    return STEP * (t >= 0.05)


# ---------------------------------------------------------------------------------- MPC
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
        ctrl = create("mpc", context(model), fast_path=fast, **settings)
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
    ctrl = create("mpc", ctx, backend=backend, eps_abs=eps, max_motor_speed_rad_s=speed)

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
    ctrl = create("mpc", context(plant_model()))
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
    for name in ("mpc", "mpc-paper"):
        ctrl = create(name, context(delay_s=D * TS))
        Y, _ = run(ctrl, plant_model(), sines, 400, delay_steps=D, noise=1e-6)
        errs[name] = np.std(Y[100:, 1] - R[100:, 1], ddof=1)
    assert create("mpc", context(delay_s=D * TS)).preview_steps == 1 + D + 60
    assert errs["mpc"] < 0.02 * errs["mpc-paper"]
    assert errs["mpc"] < 2e-5  # m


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
    ctrl = create("mpc", context(), track="tip")
    Y, _ = run(ctrl, plant_model(), lambda t: q_target, 200)
    assert np.linalg.norm(g.forward(Y[-1]) - g.forward(q_target)) < 1e-7


def test_naive_mpc_matches_fast_mpc():
    fast = create("mpc", context(delay_s=0.03))
    naive = create("mpc", context(delay_s=0.03), naive=True, naive_solver="daqp")
    _, U1 = run(fast, plant_model(), sines, 40)
    _, U2 = run(naive, plant_model(), sines, 40)
    np.testing.assert_allclose(U1, U2, atol=1e-7)


def test_solver_failure_falls_back(monkeypatch, caplog):
    class Broken:
        def solve(self, *args, **kwargs):
            raise QPSolveError("simulated back-end failure")

    monkeypatch.setattr(mpc_mod, "make_solver", lambda *a, **k: Broken())
    ctrl = create("mpc", context(), max_motor_speed_rad_s=5.0)
    with caplog.at_level(logging.WARNING, logger="needlebot.controllers.mpc"):
        Y, U = run(ctrl, plant_model(), step_ref, 20)
    st = ctrl.stats()
    assert st["fallbacks"] > 0
    assert any("fallback" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(U[-1], U[0])  # held the previous command
    assert np.all(np.isfinite(U))


def test_mpc_settings_validation():
    with pytest.raises(ControllerSettingsError, match="horizon_np"):
        create("mpc", context(), horizon_np=10)
    with pytest.raises(ValueError, match="nc_steps"):
        MPCSettings(np_steps=10, nc_steps=20)
    with pytest.raises(ValueError, match="model"):
        MPC(ControlContext(ts_s=TS, geometry=Geometry(), m_per_rad=RHO))
    ctrl = create("mpc", context())
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    with pytest.raises(ValueError, match="reference_m"):
        ctrl.step(Measurement(0.0, np.zeros(4)), np.zeros((3, 4)))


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


# ---------------------------------------------------------------------------------- PID
def test_pid_reaches_setpoint():
    for name in ("pid", "pid-paper"):
        # pid-paper: the paper's gains in the velocity form (its output is a block speed)
        ctrl = create(name, context())
        Y, _ = run(ctrl, plant_model(gain=0.8 * RHO), step_ref, 300)
        # the paper's Ki/Kp leaves a slow pole (s^2 + 13 s + 2: -0.16 1/s), a ~1 % tail at 3 s
        tol = 1e-6 if name == "pid" else 0.02 * np.abs(STEP).max()
        np.testing.assert_allclose(Y[-1], STEP, atol=tol)


def test_pid_anti_windup_limits_overshoot():
    travel = 0.01
    target = np.full(4, 0.005)

    def ref(t):  # out of reach for 1.5 s (the command saturates), then back inside
        return np.full(4, 0.012) if t < 1.5 else target

    overshoot = {}
    for mode in ("clamp", "back-calculation", "none"):
        ctrl = create(
            "pid",
            context(travel_m=travel),
            anti_windup=mode,
            ki=20.0,
            feedforward=False,
            integral_band_m=float("inf"),
        )
        Y, _ = run(ctrl, plant_model(gain=0.8 * RHO), ref, 300)
        assert np.abs(Y[140, 0] - 0.8 * travel) < 1e-9  # saturated at the end-stop command
        assert Y[150:, 0].min() > target[0] - 0.5e-3  # no undershoot either
        overshoot[mode] = (Y[180:, 0] - target[0]).max()  # 0.3 s after the switch and later
        if mode != "none":
            np.testing.assert_allclose(Y[-1], target, atol=1e-6)
    for mode in ("clamp", "back-calculation"):
        assert overshoot[mode] < 0.3e-3
    assert overshoot["none"] > 2e-3  # the wound-up integrator holds the block at the stop


def test_pid_tuning_improves_cost():
    t = np.arange(150) * TS
    R = np.array([step_ref(x) for x in t])
    truth = plant_model(gain=0.8 * RHO)

    def cost(s: PIDSettings) -> float:
        Y, _ = run(
            create("pid", context(), **{k: getattr(s, k) for k in ("kp", "ki", "kd")}),
            truth,
            step_ref,
            150,
        )
        return float(np.sqrt(np.mean((Y - R) ** 2)))

    start = PIDSettings(kp=0.05, ki=1.0, kd=0.0)
    res = tune_pid(cost, start, max_evaluations=30)
    assert res.cost < 0.7 * cost(start)
    assert len(res.history) <= 30


# ---------------------------------------------------------------------------------- registry
def test_registry_builtins_and_errors():
    names = available()
    for n in ("mpc", "mpc-paper", "mpc-delay-aware", "pid", "pid-paper"):
        assert n in names
    with pytest.raises(UnknownControllerError, match="unknown controller 'nope'.*mpc"):
        create("nope", context())
    with pytest.raises(ValueError, match="kq"):
        create("pid", context(), kq=1.0)
    assert create("pid-paper", context()).settings.kp == 13.0


def test_entry_point_plugin(tmp_path, monkeypatch):
    pkg = tmp_path / "nb_test_plugin"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "import numpy as np\n"
        "class Hold:\n"
        "    preview_steps = 1\n"
        "    def __init__(self, context, gain=1.0):\n"
        "        self.name, self.ctx, self.gain = 'ep-hold', context, gain\n"
        "    def reset(self, measurement, u0_rad):\n"
        "        pass\n"
        "    def step(self, measurement, reference_m):\n"
        "        return self.gain * reference_m[0] / self.ctx.m_per_rad\n"
        "    def stats(self):\n"
        "        return {}\n"
        "def make(context, **settings):\n"
        "    return Hold(context, **settings)\n"
    )
    dist = tmp_path / "nb_test_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: nb-test-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[needlebot.controllers]\nep-hold = nb_test_plugin:make\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "ep-hold" in available()
    ctrl = create("ep-hold", context(), gain=1.0)
    Y, _ = run(ctrl, plant_model(), step_ref, 100)  # open loop on an exact-gain plant
    np.testing.assert_allclose(Y[-1], STEP, atol=1e-12)
    monkeypatch.delitem(sys.modules, "nb_test_plugin", raising=False)


@pytest.mark.parametrize("doc", ["docs/controllers.md", "README.md"])
def test_docs_example_plugin_runs(doc):
    text = (ROOT / doc).read_text()
    code = re.findall(r"```python\n(.*?)```", text, re.S)[0]
    try:
        exec(compile(code, doc, "exec"), {})
        ctrl = create("my-p", context(), kp=0.8)
        Y, _ = run(ctrl, plant_model(gain=0.9 * RHO), step_ref, 100)
        # A P controller with feed-forward: y = 0.9 (r + 0.8 (r - y)) -> y = 1.62 r / 1.72.
        np.testing.assert_allclose(Y[-1], STEP * 1.62 / 1.72, rtol=1e-9)
        assert ctrl.stats()["steps"] == 100
    finally:
        unregister("my-p")


def test_register_rejects_duplicates():
    def factory(context, **settings):
        return create("pid", context, **settings)

    register("dup-test", factory)
    try:
        with pytest.raises(ValueError, match="already registered"):
            register("dup-test", lambda c: None)
    finally:
        unregister("dup-test")
