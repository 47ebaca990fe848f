"""The MPC over a link (needlebot.controllers.mpc.delay): the delay learned from the echoes
through the loop, the known delay refused when not given, the plans it sends."""

import numpy as np
import pytest

from controllers.surrogate import LinearPlant, sines
from controllers.surrogate import context as surrogate_context
from controllers.surrogate import plant_model as surrogate_plant_model
from needlebot.controllers import create
from needlebot.controllers.base import ControlContext, Measurement, PlanningController
from needlebot.controllers.mpc import LinkMPC, MPCConfigError
from needlebot.kinematics import Geometry
from needlebot.link import preset
from needlebot.link.presets import constant
from needlebot.loop import LoopParams, run_loop
from needlebot.loop.reference import hold
from needlebot.plant import Plant


@pytest.fixture(scope="module")
def plant():
    return Plant()


def _context(plant, delay_s=None):
    lo, hi = plant.u_limits_rad()
    return ControlContext(
        ts_s=0.01,
        geometry=Geometry(),
        m_per_rad=plant.m_per_rad,
        model=surrogate_plant_model(),
        delay_s=delay_s,
        u_min_rad=lo,
        u_max_rad=hi,
        max_motor_speed_rad_s=plant.params.max_motor_speed_rad_s,
    )


def _step_reference(n: int) -> np.ndarray:
    ref = hold(np.zeros(4), n)
    ref[n // 3 :] = [2e-3, -1e-3, 1e-3, 2e-3]
    return ref


@pytest.mark.parametrize(
    "link,prior_ms,expect_ms",
    [
        # 250 +- 50 ms, 1 % loss: planned at its 99th percentile, learned up from a prior that is
        # not the answer
        (preset("jittery-250"), 0.0, 300.0),
        (preset("bursty-150"), 300.0, 150.0),  # 5 % loss in bursts, learned down
        (constant(120.0), 300.0, 120.0),
    ],
)
def test_the_delay_is_learned_through_the_loop(plant, link, prior_ms, expect_ms):
    ctrl = create("mpc", _context(plant), initial_delay_ms=prior_ms)  # the delay not told
    assert isinstance(ctrl, PlanningController)
    assert ctrl.delay_estimate_s() == pytest.approx(prior_ms * 1e-3)
    log = run_loop(plant, ctrl, _step_reference(301), LoopParams(duration_s=3.0, link=link))
    assert log.stats["delay_model_ms"] == pytest.approx(expect_ms)
    assert log.stats["delay_switches"] >= 1
    assert abs(log.stats["delay_uplink_estimate_ms"] - expect_ms) < 6.0
    assert ctrl.apply_delay_s == pytest.approx(expect_ms * 1e-3)
    # and it tracks the step it was given
    assert np.abs(log.blocks_m[-1] - log.reference_m[-1]).max() < 20e-6


def test_from_a_zero_prior_the_jittery_delay_is_learned_up_to_its_tail(plant):
    # From 0 ms the first echoes over 250 +- 50 ms are the fast ones; the delay planned at must
    # still end at the link's 99th percentile, above its base delay, and the step be tracked.
    ctrl = create("mpc", _context(plant), initial_delay_ms=0.0)
    log = run_loop(
        plant, ctrl, _step_reference(301), LoopParams(duration_s=3.0, link=preset("jittery-250"))
    )
    assert log.stats["delay_switches"] >= 1
    assert log.stats["delay_model_ms"] >= 250.0
    assert log.stats["delay_model_ms"] == pytest.approx(300.0)
    assert np.abs(log.blocks_m[-1] - log.reference_m[-1]).max() < 20e-6


def test_chance_early_samples_of_a_jittery_link_do_not_switch_the_delay(plant):
    # Over 250 +- 50 ms a prior of 300 ms is already the delay planned at; before a fix, the
    # first three echoes of seeds 9 and 14 fell within half a period of each other, read as a
    # steady 220 ms, and the switches down and back up cost a 2.5 mm transient at the start.
    ctrl = create("mpc", _context(plant), initial_delay_ms=300.0)
    for seed in range(20):
        log = run_loop(
            plant,
            ctrl,
            hold(np.zeros(4), 101),
            LoopParams(duration_s=1.0, link=preset("jittery-250"), seed=seed),
        )
        assert log.stats["delay_switches"] == 0, seed
        assert log.stats["delay_model_ms"] == pytest.approx(300.0)
        # held because the samples say so, not because nothing was learned
        assert 200.0 <= log.stats["delay_uplink_estimate_ms"] <= 300.0, seed


def test_the_delay_is_learned_on_the_fast_path_from_its_echoes(plant):
    ctrl = create("mpc", _context(plant), initial_delay_ms=0.0)
    log = run_loop(
        plant, ctrl, _step_reference(151), LoopParams(duration_s=1.5, command_delay_ms=80)
    )
    assert log.stats["delay_model_ms"] == pytest.approx(80.0)
    assert "link_commands_sent" not in log.stats  # no packets on the fast path


def test_until_the_first_echo_the_prior_holds(plant):
    ctrl = create("mpc", _context(plant), initial_delay_ms=200.0)
    assert ctrl.delay_estimate_s() == pytest.approx(0.2)
    assert ctrl.preview_steps >= 1 + 50 + 60  # room for the largest delay (500 ms)


def test_known_delay_without_a_delay_is_refused(plant):
    with pytest.raises(MPCConfigError, match="delay_compensation = 'known'"):
        create("mpc", _context(plant), delay_compensation="known")
    with pytest.raises(MPCConfigError, match="delay_compensation = 'known'"):
        create("mpc-delay-aware", _context(plant))
    known = create("mpc-delay-aware", _context(plant, delay_s=0.05))
    assert isinstance(known, LinkMPC) and known.delay_estimate_s() == pytest.approx(0.05)


def test_the_plan_starts_with_the_command_and_follows_the_planned_moves(plant):
    ctrl = create("mpc-delay-aware", _context(plant, delay_s=0.0))
    log = run_loop(plant, ctrl, _step_reference(31), LoopParams(duration_s=0.12, link=constant()))
    plan = ctrl._last_plan  # the plan sent with the last command
    assert plan.shape == (ctrl.settings.nc_steps, 4)
    np.testing.assert_array_equal(plan[0], log.command_sent_rad[-1])
    assert np.abs(np.diff(plan, axis=0)).max() > 0  # it plans moves, not a held command


def test_the_drive_speed_limit_bounds_the_moves(plant):
    ctrl = create("mpc-delay-aware", _context(plant, delay_s=0.0))
    ref = hold(np.zeros(4), 51)
    ref[1:] = [15e-3, -15e-3, 15e-3, -15e-3]
    log = run_loop(plant, ctrl, ref, LoopParams(duration_s=0.5))
    du = np.abs(np.diff(log.command_sent_rad, axis=0)).max()
    assert du == pytest.approx(plant.params.max_motor_speed_rad_s * 0.01, rel=1e-9)


def test_a_second_run_learns_again_from_the_prior(plant):
    ctrl = create("mpc", _context(plant))
    first = run_loop(
        plant, ctrl, _step_reference(101), LoopParams(duration_s=1.0, link=constant(120.0))
    )
    again = run_loop(
        plant, ctrl, _step_reference(101), LoopParams(duration_s=1.0, link=constant(60.0))
    )
    assert first.stats["delay_model_ms"] == pytest.approx(120.0)
    assert again.stats["delay_model_ms"] == pytest.approx(60.0)


def test_the_counters_are_of_the_run_whichever_core_ran_it(plant):
    # the learned delay hands the run to another core; a second run must not count the
    # first run's QP solves again
    ctrl = create("mpc", _context(plant), max_motor_speed_rad_s=50.0)
    ref = hold(np.zeros(4), 61)
    ref[1:] = [5e-3, -5e-3, 5e-3, -5e-3]  # a step the speed limit makes constrained
    params = LoopParams(duration_s=0.6, command_delay_ms=20)
    first = run_loop(plant, ctrl, ref, params).stats
    again = run_loop(plant, ctrl, ref, params).stats
    assert first["delay_switches"] >= 1 and first["qp_solves"] > 0
    assert again["qp_solves"] == first["qp_solves"]
    assert again["constrained_steps"] == first["constrained_steps"]


def test_the_plan_rows_are_the_commands_that_follow():
    """Row j of the plan sent with a command is the command the controller sends j periods
    later when nothing surprises it (a perfect model, no noise, a reference it previewed):
    closer to it by far than holding the command would be. A plan with its moves reversed (or
    not added up) sends the robot the wrong way whenever a packet is lost."""
    model = surrogate_plant_model(poles=(0.6, 0.3))
    ctrl = create("mpc-delay-aware", surrogate_context(model, delay_s=0.05))
    p = LinearPlant(model, delay_steps=5)
    ctrl.reset(Measurement(0.0, p.output()), np.zeros(4))
    sent, plans = [], []
    for k in range(150):
        ref = np.array([sines((k + i) * 0.01) for i in range(ctrl.preview_steps)])
        u = ctrl.step(Measurement(k * 0.01, p.output()), ref)
        plans.append(ctrl.plan_rad().copy())
        sent.append(u.copy())
        p.apply(u)
    sent_a = np.array(sent)
    for j in (1, 2, 4):
        err = [np.abs(plans[k][j] - sent_a[k + j]).max() for k in range(50, 140)]
        held = [np.abs(sent_a[k] - sent_a[k + j]).max() for k in range(50, 140)]
        assert np.mean(err) < 0.1 * np.mean(held), j


def test_a_long_prior_does_not_move_the_robot_ahead_of_its_reference(plant):
    """Without a link (commands applied on arrival), a prior longer than the delay (the default
    500 ms over 250 ms) must not start the move before the reference does: until the first
    estimate the controller tracks the present row, not the preview at its prior."""
    ctrl = create("mpc", _context(plant))  # the default prior: 500 ms
    assert ctrl.delay_estimate_s() == pytest.approx(0.5)
    ref = hold(np.zeros(4), 101)
    ref[:, 1] = np.where(np.arange(101) >= 20, 5e-3, 0.0)  # a step of y_a at t = 0.2 s
    params = LoopParams(duration_s=1.0, lead_in_s=0.0, command_delay_ms=250.0)
    log = run_loop(plant, ctrl, ref, params)
    early = log.t_s < 0.2 + 0.25  # before the step's first command can act
    assert np.abs(log.blocks_m[early, 1]).max() < 0.1e-3
    assert log.stats["delay_model_ms"] == pytest.approx(250.0)  # learned
    assert abs(log.blocks_m[-1, 1] - 5e-3) < 0.2e-3  # and the step is made


def test_the_plan_is_the_planned_moves_added_up_and_clipped_to_the_travel():
    """Towards a reference beyond the travel, the plan's rows past the first are the command
    plus the core's planned moves added up (those of the state the step started from), clipped
    to the travel: the same bits as numpy's cumsum and clip of them, and some rows on a bound."""
    model = surrogate_plant_model()
    travel_m = 2e-3
    ctrl = create("mpc-delay-aware", surrogate_context(model, delay_s=0.03, travel_m=travel_m))
    p = LinearPlant(model, delay_steps=3)
    ctrl.reset(Measurement(0.0, p.output()), np.zeros(4))
    ctrl.plan_rad()  # the first call: plans from the next step on
    lo, hi = ctrl.core._u_min, ctrl.core._u_max
    on_bound = 0
    for k in range(40):
        ramp = np.minimum(1.0, (k + np.arange(ctrl.preview_steps)) / 20)  # previewed
        ref = ramp[:, None] * np.array([1.5, -1.5, 1.2, -1.2]) * travel_m
        core = ctrl.core
        u = ctrl.step(Measurement(k * 0.01, p.output()), ref)
        head = ctrl._pre_xi  # the state the step started from, then the step's d and r_g
        z = np.concatenate([head, core._z[len(head) :]])
        moves = (core._K @ z).reshape(4, -1)
        expect = np.clip((u[:, None] + np.cumsum(moves[:, 1:], axis=1)).T, lo, hi)
        plan = ctrl.plan_rad()
        assert plan[1:].tobytes() == expect.tobytes(), k
        np.testing.assert_array_equal(plan[0], u)
        on_bound += int(np.sum((plan[1:] == lo) | (plan[1:] == hi)))
        p.apply(u)
    assert on_bound > 0
