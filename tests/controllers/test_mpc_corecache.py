"""The per-process MPC cores (needlebot.controllers.mpc.corecache): a copy of a template runs
exactly as a newly built core, two live controllers share nothing they write, and the key
tells contexts apart by value."""

from dataclasses import replace

import numpy as np
import pytest

from controllers.surrogate import plant_model as surrogate_plant_model
from needlebot.controllers import create
from needlebot.controllers.base import ControlContext
from needlebot.controllers.mpc import MPCSettings, corecache
from needlebot.kinematics import Geometry
from needlebot.link import preset
from needlebot.loop import Loop, LoopParams, run_loop
from needlebot.loop.reference import hold
from needlebot.plant import Plant

_ARRAYS = (
    "command_sent_rad",
    "command_applied_rad",
    "measured_m",
    "blocks_m",
    "tip_m",
    "applied_change_step",
    "applied_change_value_rad",
)
#: (registry name, settings, link preset): learned delay over a drift (a core per delay, many
#: switches), the paper's MPC (a QP most steps), and tip tracking (a Hessian set every step)
_CASES = [
    ("mpc", {}, "drift-100-300"),
    ("mpc-paper", {}, "bursty-150"),
    ("mpc", {"track": "tip"}, "jittery-250"),
]


@pytest.fixture(scope="module")
def plant():
    return Plant()


@pytest.fixture(autouse=True)
def _fresh_templates():
    corecache.clear()
    yield
    corecache.clear()


def _context(plant, delay_s=None, model=None):
    lo, hi = plant.u_limits_rad()
    return ControlContext(
        ts_s=0.01,
        geometry=Geometry(),
        m_per_rad=plant.m_per_rad,
        model=model or surrogate_plant_model(),
        delay_s=delay_s,
        u_min_rad=lo,
        u_max_rad=hi,
        max_motor_speed_rad_s=plant.params.max_motor_speed_rad_s,
    )


def _reference(n: int, amplitude_m: float) -> np.ndarray:
    t = np.arange(n) * 0.01
    ref = hold(np.zeros(4), n)
    ref[:, 0] = amplitude_m * np.sin(2 * np.pi * 1.5 * t)
    ref[:, 1] = -amplitude_m * np.sin(2 * np.pi * 0.8 * t)
    ref[n // 2 :, 2] = 0.6 * amplitude_m
    return ref


def _run(plant, name, settings, link, seed, amplitude_m=8e-3, duration_s=2.0):
    ctrl = create(name, _context(plant), **settings)
    params = LoopParams(duration_s=duration_s, link=preset(link), seed=seed)
    return run_loop(plant, ctrl, _reference(int(duration_s * 100) + 1, amplitude_m), params)


def _same(a, b):
    for name in _ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.stats.keys() == b.stats.keys()
    for key, value in a.stats.items():
        if "time" not in key:
            assert value == b.stats[key], key


@pytest.mark.parametrize("name,settings,link", _CASES)
def test_a_case_after_another_runs_as_it_does_alone(plant, name, settings, link):
    alone = _run(plant, name, settings, link, seed=2)
    corecache.clear()
    first = _run(plant, name, settings, "drift-100-300", seed=7, amplitude_m=15e-3)
    after = _run(plant, name, settings, link, seed=2)
    _same(alone, after)
    assert not np.array_equal(first.blocks_m, after.blocks_m)  # case A was another run
    if name == "mpc-paper":
        assert after.stats["qp_solves"] > 0  # the copies' back ends were set up and used


def test_two_live_controllers_from_one_template_share_nothing_they_write(plant):
    name, settings = "mpc-paper", {}
    alone = [_run(plant, name, settings, "bursty-150", seed=s, duration_s=1.0) for s in (3, 4)]
    corecache.clear()
    loops = []
    for s in (3, 4):
        ctrl = create(name, _context(plant), **settings)
        params = LoopParams(duration_s=1.0, link=preset("bursty-150"), seed=s)
        loops.append(Loop(Plant(), ctrl, _reference(101, 8e-3), params))
        loops[-1].reset()
    assert loops[0].controller._K is loops[1].controller._K  # one template's gain
    for _ in range(101):  # interleaved: each step of one between two of the other
        for loop in loops:
            loop.step()
    for loop, ref in zip(loops, alone, strict=True):
        _same(loop.log(completed=True), ref)


def test_a_template_is_never_handed_out_and_its_arrays_are_read_only(plant):
    ctx = _context(plant, delay_s=0.05)
    a = corecache.mpc_core(ctx, MPCSettings(delay_compensation="known"), "a")
    b = corecache.mpc_core(ctx, MPCSettings(delay_compensation="known"), "b")
    assert a is not b and a._w is not b._w and a._fast._w is not b._fast._w
    assert a._groups[0] is not b._groups[0] and a._groups[0].H is b._groups[0].H
    assert (a.name, b.name) == ("a", "b")
    with pytest.raises(ValueError, match="read-only"):
        a._K[0, 0] = 1.0
    a._w[:] = 1.0  # its own buffer is writable, and not b's
    assert not b._w[:-1].any()


def test_the_key_tells_contexts_apart_by_value(plant):
    s = MPCSettings(delay_compensation="known")
    ctx = _context(plant, delay_s=0.05)
    same = _context(plant, delay_s=0.05)  # built again: other arrays, other model object
    assert corecache.core_key(ctx, s) == corecache.core_key(same, s)
    others = [
        replace(ctx, delay_s=0.06),
        replace(ctx, u_max_rad=ctx.u_max_rad * 0.5),
        replace(ctx, model=surrogate_plant_model(gain=0.9 * ctx.m_per_rad)),
        replace(ctx, geometry=Geometry(h=0.06)),
    ]
    keys = {corecache.core_key(c, s) for c in [ctx, *others]}
    assert len(keys) == 5
    assert corecache.core_key(ctx, replace(s, du_weight=0.5)) != corecache.core_key(ctx, s)
    # a part that cannot be compared by value: no key, the core is built and not cached
    odd = replace(ctx, geometry=[1.0])  # type: ignore[arg-type]
    assert corecache.core_key(odd, s) is None


def test_the_templates_kept_are_bounded_and_the_newest_stay(plant, monkeypatch):
    monkeypatch.setattr(corecache, "_MAX_TEMPLATES", 4)
    s = MPCSettings(delay_compensation="known", np_steps=20, nc_steps=5)
    contexts = [_context(plant, delay_s=0.01 * i) for i in range(7)]
    for ctx in contexts:
        corecache.mpc_core(ctx, s)
    assert len(corecache._TEMPLATES) <= 4
    assert corecache.core_key(contexts[-1], s) in corecache._TEMPLATES
    assert corecache.core_key(contexts[0], s) not in corecache._TEMPLATES
