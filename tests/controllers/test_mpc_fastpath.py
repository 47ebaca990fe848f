"""The MPC's per-axis fast path: the same commands as the controller's own unconstrained step
(to rounding), through bounds (where it hands over) and for both disturbance models; not built
where it does not apply."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.surrogate import context, plant_model, run, sines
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
