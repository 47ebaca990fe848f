"""The MPC's per-axis fast path: the same commands as the controller's own unconstrained step
(to rounding), through bounds (where it hands over) and for both disturbance models; not built
where it does not apply."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.surrogate import LinearPlant, context, plant_model, run, sines
from needlebot.controllers import create
from needlebot.controllers.mpc.fastpath import FastPath


@pytest.mark.parametrize(
    "settings",
    [
        {},  # offset-free, travel and speed bounds (some steps hit the speed bound)
        {"offset_free": False},
        {"travel_bounds": False, "max_motor_speed_rad_s": float("inf")},
        {"max_motor_speed_rad_s": 20.0},  # many constrained steps: the QP path takes over
    ],
)
def test_fast_path_gives_the_controllers_own_commands(settings):
    model = plant_model(poles=(0.6, 0.3))
    fast = create("mpc-delay-aware", context(model, delay_s=0.05), **settings)
    plain = create("mpc-delay-aware", context(model, delay_s=0.05), **settings)
    assert _core(fast)._fast is not None
    _core(plain)._fast = None  # the step as first written: K z, the bound test, A s + B u
    _, u_fast = run(fast, model, sines, 300, delay_steps=5, dist=np.full(4, 1e-4), noise=1e-6)
    _, u_plain = run(plain, model, sines, 300, delay_steps=5, dist=np.full(4, 1e-4), noise=1e-6)
    assert np.abs(u_fast - u_plain).max() <= 1e-9 * max(1.0, np.abs(u_plain).max())
    assert fast.stats()["qp_solves"] == plain.stats()["qp_solves"]


@pytest.mark.parametrize("settings", [{"track": "tip"}, {"naive": True}, {"fast_path": False}])
def test_no_fast_path_where_it_does_not_apply(settings):
    ctrl = _core(create("mpc-delay-aware", context(plant_model(), delay_s=0.0), **settings))
    assert ctrl._fast is None and FastPath.build(ctrl) is None


def _core(ctrl):
    """The fixed-delay MPC that does the work (a delay-aware MPC wraps one per delay)."""
    return getattr(ctrl, "core", ctrl)


def test_the_plan_sent_over_the_link_is_the_same_with_the_fast_path():
    """The delay-aware MPC sends its planned commands with each packet; they are computed from
    the core's buffer after the step, so the fast path must leave the tracked reference there as
    the controller's own step does."""
    from needlebot.controllers.base import Measurement

    model = plant_model(poles=(0.6, 0.3))
    fast = create("mpc-delay-aware", context(model, delay_s=0.05))
    plain = create("mpc-delay-aware", context(model, delay_s=0.05))
    _core(plain)._fast = None
    plans = []
    for ctrl in (fast, plain):
        p = LinearPlant(model, delay_steps=5)
        ctrl.reset(Measurement(0.0, p.output()), np.zeros(4))
        rows = []
        for k in range(200):
            ref = np.array([sines((k + i) * 0.01) for i in range(ctrl.preview_steps)])
            u = ctrl.step(Measurement(k * 0.01, p.output()), ref)
            rows.append(ctrl.plan_rad().copy())
            p.apply(u)
        plans.append(np.array(rows[1:]))  # the first call only starts the plans
    assert _core(fast).stats()["constrained_steps"] < 200  # the fast path took steps
    assert np.abs(plans[0] - plans[1]).max() <= 1e-9 * np.abs(plans[1]).max()


def test_a_one_sided_travel_bound_leaves_the_bound_test_to_the_controller():
    from dataclasses import replace

    ctx = context(plant_model(), delay_s=0.0)
    one_sided = replace(ctx, u_min_rad=np.full(4, -np.inf))
    assert _core(create("mpc-delay-aware", one_sided))._fast is None
    free = replace(ctx, u_min_rad=np.full(4, -np.inf), u_max_rad=np.full(4, np.inf))
    assert _core(create("mpc-delay-aware", free))._fast is not None
    assert _core(create("mpc-delay-aware", ctx))._fast is not None


@pytest.mark.parametrize("settings", [{}, {"offset_free": False}])
def test_near_a_travel_bound_the_fast_path_hands_over(settings):
    """A reference beyond the travel: the fast path's travel rows must send those steps to the
    constrained step, which keeps the commands within the travel."""
    model = plant_model()
    ctrl = create("mpc-delay-aware", context(model, delay_s=0.0, travel_m=0.004), **settings)
    assert _core(ctrl)._fast is not None
    _, u = run(ctrl, model, lambda t: np.full(4, 0.006) * (t > 0.05), 120)
    limit = 0.004 / model.axes[0].static_gain
    assert np.abs(u).max() <= limit * (1 + 1e-9)
    assert np.isclose(np.abs(u).max(), limit)
    assert ctrl.stats()["constrained_steps"] > 0


@pytest.mark.parametrize("settings", [{}, {"offset_free": False}])
def test_a_travel_off_centre_keeps_the_fast_path_and_its_bound_test(settings):
    """Travel bounds not centred on 0 (here -2 mm .. +4 mm): the travel rows carry the centre
    in their constant column of ``w``; the fast path is still built, takes the free steps and
    hands over exactly the steps the controller's own bound test sends to its QP."""
    from dataclasses import replace

    model = plant_model()
    ctx = context(model, delay_s=0.0, travel_m=0.004)
    ctx = replace(ctx, u_min_rad=np.full(4, -0.002) / model.axes[0].static_gain)
    fast = create("mpc-delay-aware", ctx, **settings)
    plain = create("mpc-delay-aware", ctx, **settings)
    assert _core(fast)._fast is not None
    _core(plain)._fast = None

    def ref(t: float) -> np.ndarray:  # past the upper bound, back, past the lower one, back
        return np.full(4, 0.006) * (0.1 < t < 0.4) - np.full(4, 0.003) * (0.8 < t < 1.1)

    _, u_fast = run(fast, model, ref, 200)
    _, u_plain = run(plain, model, ref, 200)
    assert np.abs(u_fast - u_plain).max() <= 1e-9 * np.abs(u_plain).max()
    assert fast.stats()["constrained_steps"] == plain.stats()["constrained_steps"] > 0
    assert fast.stats()["constrained_steps"] < 150  # the fast path took the others
    gain = model.axes[0].static_gain
    assert np.isclose(u_plain.max(), 0.004 / gain) and np.isclose(u_plain.min(), -0.002 / gain)
