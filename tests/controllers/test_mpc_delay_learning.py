"""The delay-aware MPC's learning rule (needlebot.controllers.mpc.delay) driven by echoes made
by hand, on the linear surrogate (no physics): up at once, down at once only on a steady delay,
under jitter only once the window has settled; the prior, the bridge of a switch, the stats."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.surrogate import TS, context, plant_model
from needlebot.controllers import Measurement, create
from needlebot.controllers.mpc import MPC, LinkMPC, MPCConfigError, MPCSettings
from needlebot.controllers.mpc.delay import make_mpc
from needlebot.link.packets import LinkEcho


def _learner(**kw) -> LinkMPC:
    ctrl = create("mpc", context(plant_model()), **kw)
    assert isinstance(ctrl, LinkMPC)
    return ctrl


def _drive(ctrl: LinkMPC, uplink_ms, start: int = 0, reset: bool = True) -> list[float]:
    """Step with one new echo per period whose command packet took ``uplink_ms[k]``; returns the
    delay (ms) the prediction runs through after each step."""
    if reset:
        ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    ref = np.zeros((ctrl.preview_steps, 4))
    out = []
    for i, d in enumerate(uplink_ms):
        k = start + i
        t = k * TS
        echo = LinkEcho(
            seq=k, sent_s=t, received_s=t, rx_seq=k, rx_sent_s=t - d * 1e-3, rx_received_s=t
        )
        ctrl.step(Measurement(t, np.zeros(4), link=echo), ref)
        out.append(ctrl.delay_estimate_s() * 1e3)
    return out


def test_up_at_once_from_the_prior():
    ctrl = _learner(initial_delay_ms=0.0)
    seen = _drive(ctrl, [83.0] * 6)
    # three samples make an estimate (the estimator's min_samples); the switch is at once
    assert seen[:2] == [0.0, 0.0]
    assert seen[2:] == pytest.approx([90.0] * 4)  # 83 ms rounded up to whole periods
    assert ctrl.apply_delay_s == pytest.approx(0.09)
    st = ctrl.stats()
    assert st["delay_switches"] == 1 and st["delay_model_ms"] == pytest.approx(90.0)
    assert st["delay_uplink_estimate_ms"] == pytest.approx(83.0)


def test_down_on_a_steady_delay_after_five_samples():
    ctrl = _learner(initial_delay_ms=300.0)
    seen = _drive(ctrl, [40.0 + 0.1 * (k % 2) for k in range(8)])
    # samples 3 and 4 give an estimate, but a steady delay needs 5 within half a period
    assert seen[:4] == pytest.approx([300.0] * 4)
    assert seen[4:] == pytest.approx([50.0] * 4)  # 40.1 ms -> 5 periods
    assert ctrl.stats()["delay_switches"] == 1


def test_down_under_jitter_only_once_the_window_has_settled():
    ctrl = _learner(initial_delay_ms=300.0)
    jitter = [40.0, 58.0, 47.0, 52.0]  # spread 18 ms: never steady
    seen = _drive(ctrl, [jitter[k % 4] for k in range(70)])
    # the uplink window (256) is settled at a quarter full: the 64th sample
    assert seen[62] == pytest.approx(300.0)
    assert seen[63] == pytest.approx(60.0)
    assert ctrl.stats()["delay_switches"] == 1


def test_no_switch_down_by_less_than_one_and_a_half_periods():
    ctrl = _learner(initial_delay_ms=70.0)
    jitter = [50.0, 56.0, 59.0, 53.0]  # settles at 59 ms: 6 periods, 5.9 > 7 - 1.5
    seen = _drive(ctrl, [jitter[k % 4] for k in range(80)])
    assert seen[-1] == pytest.approx(70.0) and ctrl.stats()["delay_switches"] == 0
    ctrl = _learner(initial_delay_ms=80.0)  # 5.9 <= 8 - 1.5: down
    seen = _drive(ctrl, [jitter[k % 4] for k in range(80)])
    assert seen[-1] == pytest.approx(60.0)


def test_never_beyond_the_largest_delay():
    ctrl = _learner(initial_delay_ms=0.0, max_delay_ms=200.0)
    # room in the preview for the largest delay, whichever core runs
    prior_core = ctrl.core
    assert ctrl.preview_steps == prior_core.preview_steps + 20
    assert _drive(ctrl, [450.0] * 5)[-1] == pytest.approx(200.0)
    assert ctrl.core.preview_steps == prior_core.preview_steps + 20


def test_a_repeated_echo_is_not_a_new_sample():
    ctrl = _learner(initial_delay_ms=0.0)
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    ref = np.zeros((ctrl.preview_steps, 4))
    echo = LinkEcho(seq=0, sent_s=0.0, received_s=0.0, rx_seq=0, rx_sent_s=-0.08, rx_received_s=0.0)
    for k in range(6):  # the loop repeats the newest echo while nothing newer arrives
        ctrl.step(Measurement(k * TS, np.zeros(4), link=echo._replace(sent_s=k * TS)), ref)
    assert ctrl.delay_estimate_s() == 0.0
    assert "delay_uplink_estimate_ms" not in ctrl.stats()


def test_a_second_run_starts_again_from_the_prior():
    ctrl = _learner(initial_delay_ms=100.0)
    _drive(ctrl, [20.0] * 10)
    assert ctrl.delay_estimate_s() == pytest.approx(0.02)
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    assert ctrl.delay_estimate_s() == pytest.approx(0.1)
    assert ctrl.apply_delay_s == pytest.approx(0.1)
    assert ctrl.stats()["delay_switches"] == 0 and ctrl.stats()["steps"] == 0


def test_a_switch_hands_over_the_commands_in_flight():
    """After a switch up by P periods, the new core reads the last plan's rows 1..P as the
    commands that bridge the gap; after a switch down, the history read P periods older."""
    ctrl = _learner(initial_delay_ms=0.0)
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    hist = [np.full(4, float(i)) for i in range(10)]
    ctrl._history.extend(hist)
    plan = np.arange(20.0).reshape(5, 4)
    ctrl._last_plan = plan
    up = ctrl._as_applied(3)
    np.testing.assert_array_equal(np.array(up[-3:]), plan[1:4])
    np.testing.assert_array_equal(np.array(up[-4]), hist[-1])
    past_end = ctrl._as_applied(7)  # beyond the plan: its last row repeats
    np.testing.assert_array_equal(np.array(past_end[-3:]), np.tile(plan[-1], (3, 1)))
    down = ctrl._as_applied(-2)
    np.testing.assert_array_equal(np.array(down[-1]), hist[-3])
    assert len(ctrl._as_applied(0)) == len(ctrl._history)
    ctrl._last_plan = None
    assert len(ctrl._as_applied(3)) == len(ctrl._history)


def test_the_core_reads_the_history_it_was_handed_after_every_switch():
    """Switches up and down while the commands move (plans sent, as over a link): at every step
    the core's past inputs are the controller's history, bridging rows of earlier switches in
    (a second switch once handed over a history without the first one's rows: a transient)."""
    ctrl = _learner(initial_delay_ms=0.0)
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    delays_ms = [45.0] * 8 + [140.0] * 12 + [260.0] * 20
    n_prev, switches = ctrl.preview_steps, 0
    for k, d in enumerate(delays_ms):
        t = k * TS
        ref = 1e-3 * np.sin(0.5 * (k + np.arange(n_prev)))[:, None] * np.ones(4)
        echo = LinkEcho(
            seq=k, sent_s=t, received_s=t, rx_seq=k, rx_sent_s=t - d * 1e-3, rx_received_s=t
        )
        ctrl.step(Measurement(t, np.zeros(4), link=echo), ref)
        ctrl.plan_rad()
        core, history = ctrl.core, list(ctrl._history)
        for i in range(4):
            slots = core._s[core._u_slots[i]]
            expect = [h[i] for h in history[::-1][: len(slots)]]
            np.testing.assert_allclose(slots[: len(expect)], expect, rtol=1e-12, atol=1e-12)
        switches = int(ctrl.stats()["delay_switches"])
    assert switches >= 2  # the case of the bug: more than one switch in motion


def test_stats_are_of_the_steps_taken():
    ctrl = _learner(initial_delay_ms=0.0)
    _drive(ctrl, [30.0] * 12)
    st, t = ctrl.stats(), ctrl.step_times_s
    assert st["steps"] == 12 == len(t)
    assert st["solve_time_median_s"] == pytest.approx(np.median(t))
    assert st["solve_time_p99_s"] == pytest.approx(np.percentile(t, 99))
    assert st["solve_time_max_s"] == t.max() and st["last_solve_time_s"] == t[-1]
    assert st["delay_model_ms"] == pytest.approx(30.0)
    assert {"fallbacks", "qp_solves", "constrained_steps", "delay_downlink_estimate_ms"} <= set(st)
    assert st["delay_downlink_estimate_ms"] == pytest.approx(0.0)
    assert "delay_command_estimate_ms" not in st  # no command row echoed


def test_the_known_delay_and_the_factory():
    ctx = context(plant_model(), delay_s=0.07)
    known = make_mpc(ctx, delay_compensation="known")
    assert isinstance(known, LinkMPC) and known.apply_delay_s == pytest.approx(0.07)
    assert known.preview_steps == known.core.preview_steps
    _drive(known, [20.0] * 10)  # told the delay: it does not learn
    assert known.delay_estimate_s() == pytest.approx(0.07) and known.name == "mpc"
    plain = make_mpc(ctx, name="p", delay_compensation="off")
    assert type(plain) is MPC and plain.name == "p"
    with pytest.raises(
        MPCConfigError, match="LinkMPC needs delay_compensation 'known' or 'learned'"
    ):
        LinkMPC(ctx, MPCSettings(delay_compensation="off"))
    with pytest.raises(Exception, match="controller 'q'"):
        make_mpc(ctx, name="q", no_such_setting=1)
