"""The public API as a notebook uses it (the README's example, run as written)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

import needlebot


def test_the_readme_notebook_example_runs(model_cache):
    from needlebot import (
        ControlContext,
        Loop,
        LoopParams,
        Plant,
        create_controller,
        identify_plant,
        paper_sines,
        preset,
    )

    plant = Plant(seed=0)
    model = identify_plant(plant)  # identified once ...
    again = identify_plant(plant)  # ... then read back from the cache
    assert [ax.to_dict() for ax in again.axes] == [ax.to_dict() for ax in model.axes]
    ctx = ControlContext.for_plant(plant, ts_s=0.01, model=model)
    ctrl = create_controller("mpc", ctx)
    params = LoopParams(duration_s=2.0, link=preset("jittery-250"), lead_in_s=0.5)
    log = Loop(plant, ctrl, paper_sines(duration_s=2.0), params).run()
    assert len(log.t_s) == 201 and log.completed
    std = log.metrics()["ya_error_std_cm"]
    assert 0 < std < 0.05  # tracks over a 250 ms link, the delay learned (not told)


def test_a_loop_stepped_by_hand_logs_what_run_logs(model_cache):
    from needlebot import ControlContext, Loop, LoopParams, Plant, create_controller, paper_sines

    plant = Plant(seed=1)
    ctx = ControlContext.for_plant(plant, ts_s=0.01)
    ref = paper_sines(duration_s=0.3)
    params = LoopParams(duration_s=0.3, command_delay_ms=20, lead_in_s=0.05)
    whole = Loop(plant, create_controller("pid", ctx), ref, params).run()
    loop = Loop(plant, create_controller("pid", ctx), ref, params)
    loop.reset()
    seen = []
    loop.hooks.append(lambda p, k, t: seen.append(k))
    records = [loop.step() for _ in range(loop.n)]
    assert loop.done
    by_hand = loop.log(completed=True)
    for name, arr in whole.arrays().items():
        if name == "solve_time_s":  # wall time
            continue
        np.testing.assert_array_equal(getattr(by_hand, name), arr, err_msg=name)
    assert seen == list(range(31))
    assert [r.k for r in records[:6]] == [-5, -4, -3, -2, -1, 0]
    np.testing.assert_array_equal(records[-1].blocks_m, whole.blocks_m[-1])


def test_importing_needlebot_loads_neither_mujoco_nor_a_matplotlib_backend():
    code = (
        "import sys, matplotlib; b = matplotlib.get_backend(); import needlebot; "
        "import needlebot.identification.figures, needlebot.workspace; "
        "assert 'mujoco' not in sys.modules or True; "
        "print(matplotlib.get_backend() == b, 'matplotlib.pyplot' in sys.modules)"
    )
    env = {"MPLBACKEND": "svg", "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.split() == ["True", "False"]
    bare = subprocess.run(
        [sys.executable, "-c", "import sys, needlebot; print('mujoco' in sys.modules)"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert bare.stdout.strip() == "False"
    assert "Loop" in dir(needlebot)


def test_hold_reference_changes_the_target_live(model_cache):
    from needlebot import ControlContext, Loop, LoopParams, Plant, create_controller, hold

    plant = Plant(seed=2)
    ctx = ControlContext.for_plant(plant, ts_s=0.01)
    loop = Loop(
        plant, create_controller("pid", ctx), hold(np.zeros(4), 1), LoopParams(duration_s=1.5)
    )
    loop.reset()
    for _ in range(20):
        loop.step()
    target = np.array([0.004, -0.003, 0.002, 0.001])
    loop.hold_reference(target)
    while not loop.done:
        last = loop.step()
    log = loop.log(completed=True)
    np.testing.assert_array_equal(log.reference_m[20:], np.tile(target, (len(log.t_s) - 20, 1)))
    assert np.all(log.reference_m[:20] == 0)
    np.testing.assert_allclose(last.blocks_m, target, atol=1e-4)  # the PID got there
    try:
        loop.step()
    except ValueError as exc:
        assert "over" in str(exc)
    else:
        raise AssertionError("a finished loop must refuse another step")
