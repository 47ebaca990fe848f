"""The loop over a link (needlebot.link.session): the applied command is the sent one at its planned
time, a lost packet is bridged by the plan before it, the constant preset is the old fast path
to the physics step, the live reference has no future rows."""

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.link import ChannelParams, LinkParams, PlayoutParams, preset
from needlebot.link.presets import constant
from needlebot.loop import LoopParams, run_loop
from needlebot.loop.reference import hold, paper_sines, sample_times
from needlebot.plant import Plant

UNIT = 1e-5  # m of block travel per control period of the test commands
ROW = 1e-7  # m per plan row: a bridged row is told apart from a delivered one


class Planner:
    """Sends u_k = k UNIT (m, as motor angles) with a plan whose row j is u_k + j ROW, planned
    to take effect ``apply_delay_s`` after sending."""

    name = "planner"
    preview_steps = 1

    def __init__(self, m_per_rad: float, apply_delay_s: float | None, rows: int = 8) -> None:
        self.m_per_rad, self.apply_delay_s, self.rows = m_per_rad, apply_delay_s, rows
        self.k = 0

    def reset(self, measurement, u0_rad):
        self.k = 0

    def step(self, measurement, reference_m):
        self.k += 1
        return np.full(4, self.k * UNIT / self.m_per_rad)

    def plan_rad(self):
        j = np.arange(self.rows)[:, None]
        return np.tile((self.k * UNIT + j * ROW) / self.m_per_rad, (1, 4))

    def stats(self):
        return {}


class Ramp:
    """A controller without a plan: a distinct command every period."""

    name = "ramp"
    preview_steps = 1

    def __init__(self, m_per_rad):
        self.m_per_rad, self.k = m_per_rad, 0

    def reset(self, measurement, u0_rad):
        self.k = 0

    def step(self, measurement, reference_m):
        self.k += 1
        return np.full(4, UNIT * self.k / self.m_per_rad)

    def stats(self):
        return {}


@pytest.fixture(scope="module")
def plant():
    return Plant()


def _decode(log, m_per_rad):
    """(seq, row) of the plan row in force at each control instant (seq -1: none yet)."""
    x = log.command_applied_rad[:, 0] * m_per_rad
    seq = np.floor(x / UNIT + 1e-6).astype(int)
    row = np.round((x - seq * UNIT) / ROW).astype(int)
    return seq - 1, row  # the planner's k counts from 1; packet seq from 0


def test_each_row_applies_at_its_planned_time_and_a_lost_packet_is_bridged(plant):
    link = LinkParams(
        uplink=ChannelParams(delay_ms=250.0, jitter="uniform", jitter_ms=50.0, loss=0.1),
        downlink=preset("lan").downlink,
    )
    ctrl = Planner(plant.m_per_rad, apply_delay_s=0.3)  # >= the longest delay: all in time
    log = run_loop(plant, ctrl, hold(np.zeros(4), 10), LoopParams(duration_s=2.0, link=link))
    seq, row = _decode(log, plant.m_per_rad)
    k = np.arange(len(seq))
    live = k >= 31  # from the second packet's planned time on
    # the command in force at t_k is the one planned for t_k: packet seq's row (k - 30 - seq)
    np.testing.assert_array_equal(seq[live] + row[live], k[live] - 30)
    delivered = set(seq[live][row[live] == 0])
    bridged = row[live] > 0
    lost = int(log.stats["link_commands_lost"])
    assert lost > 5 and bridged.sum() > 5
    for s, r in zip(seq[live][bridged], row[live][bridged], strict=True):
        assert s + r not in delivered  # a row > 0 only where the packet for that slot was lost
    assert bridged.sum() <= lost
    # and it takes effect at the physics step of its planned time (t_k + 300 ms)
    steps = log.applied_change_step[1:]
    assert np.all((steps - 300) % 10 == 0)


def test_a_late_packet_takes_over_at_the_row_its_schedule_has_reached(plant):
    # planned 100 ms ahead over a 150 ms link: every packet is late by 50 ms (5 rows)
    ctrl = Planner(plant.m_per_rad, apply_delay_s=0.1)
    log = run_loop(
        plant, ctrl, hold(np.zeros(4), 10), LoopParams(duration_s=1.0, link=constant(150.0))
    )
    seq, row = _decode(log, plant.m_per_rad)
    live = np.arange(len(seq)) >= 16
    np.testing.assert_array_equal(row[live], 5)
    np.testing.assert_array_equal(seq[live] + row[live], np.arange(len(seq))[live] - 10)


@pytest.mark.parametrize("delay_ms", [0.0, 37.0, 250.0])
@pytest.mark.parametrize("mode", ["arrival", "playout"])
def test_constant_preset_reproduces_the_fast_path_to_the_physics_step(plant, delay_ms, mode):
    ref = hold(np.zeros(4), 10)
    fast = run_loop(
        plant, Ramp(plant.m_per_rad), ref, LoopParams(duration_s=0.6, command_delay_ms=delay_ms)
    )
    params = LoopParams(duration_s=0.6, link=constant(delay_ms), playout=PlayoutParams(mode=mode))
    linked = run_loop(plant, Ramp(plant.m_per_rad), ref, params)
    np.testing.assert_array_equal(linked.applied_change_step, fast.applied_change_step)
    np.testing.assert_array_equal(linked.applied_change_value_rad, fast.applied_change_value_rad)
    np.testing.assert_array_equal(linked.command_applied_rad, fast.command_applied_rad)
    np.testing.assert_array_equal(linked.blocks_m, fast.blocks_m)
    # the old timing: the command sent at step 10 k comes into force at step 10 k + delay
    changes = fast.applied_change_step[1:]
    np.testing.assert_array_equal(changes, np.arange(len(changes)) * 10 + int(delay_ms))


def test_a_link_and_a_command_delay_are_refused_together():
    with pytest.raises(UserError, match="command_delay_ms"):
        LoopParams(command_delay_ms=50, link=constant(50.0))
    with pytest.raises(UserError, match="measurement_delay_ms"):
        LoopParams(measurement_delay_ms=10, link=constant(50.0))
    with pytest.raises(UserError, match="playout_delay_ms"):
        LoopParams(playout=PlayoutParams(mode="playout", playout_delay_ms=100.0))


class Recorder(Ramp):
    preview_steps = 5

    def __init__(self, m_per_rad):
        super().__init__(m_per_rad)
        self.rows = []

    def step(self, measurement, reference_m):
        self.rows.append(np.array(reference_m))
        return super().step(measurement, reference_m)


@pytest.mark.parametrize("live", [False, True])
def test_live_reference_gives_no_future_rows(plant, live):
    ref = paper_sines(sample_times(0.5, 0.01))
    ctrl = Recorder(plant.m_per_rad)
    run_loop(plant, ctrl, ref, LoopParams(duration_s=0.5, live_reference=live))
    for k, rows in enumerate(ctrl.rows):
        assert rows.shape == (5, 4)
        np.testing.assert_array_equal(rows[0], ref[min(k, len(ref) - 1)])
        if live:
            np.testing.assert_array_equal(rows, np.tile(rows[0], (5, 1)))
    if not live:
        assert np.abs(ctrl.rows[10][4] - ctrl.rows[10][0]).max() > 1e-4


def _symmetric(delay_ms: float, jitter_ms: float) -> LinkParams:
    way = ChannelParams(delay_ms=delay_ms, jitter="uniform", jitter_ms=jitter_ms)
    return LinkParams(uplink=way, downlink=way)


def test_a_robot_clock_of_its_own_is_estimated_and_the_rows_still_apply_on_time(plant):
    params = LoopParams(
        duration_s=3.0, link=_symmetric(60.0, 10.0), clock_offset_ms=50.0, clock_drift_ppm=100.0
    )
    ctrl = Planner(plant.m_per_rad, apply_delay_s=0.3)
    log = run_loop(plant, ctrl, hold(np.zeros(4), 10), params)
    assert abs(log.stats["clock_error_ms"]) < 0.5
    assert abs(log.stats["clock_offset_estimate_ms"] - (50.0 + 100e-6 * 3000.0)) < 0.5
    # each row still takes effect at the physics step of its planned time (t_k + 300 ms)
    steps = log.applied_change_step[1:][-100:]
    late = (steps - 300) % 10
    assert np.all((late == 0) | (late == 1) | (late == 9)), late


def test_an_asymmetric_link_biases_the_estimate_by_half_unless_stated(plant):
    link = LinkParams(
        uplink=ChannelParams(delay_ms=200.0, jitter="uniform", jitter_ms=20.0),
        downlink=ChannelParams(delay_ms=2.0),
    )
    ctrl = Planner(plant.m_per_rad, apply_delay_s=0.3)
    ref = hold(np.zeros(4), 10)
    params = LoopParams(duration_s=2.0, link=link, clock_offset_ms=-20.0)
    biased = run_loop(plant, ctrl, ref, params)
    assert abs(biased.stats["clock_error_ms"] + (180.0 - 2.0) / 2) < 1.5
    stated = LoopParams(duration_s=2.0, link=link, clock_offset_ms=-20.0, clock_asymmetry_ms=178.0)
    assert abs(run_loop(plant, ctrl, ref, stated).stats["clock_error_ms"]) < 1.5
    with pytest.raises(UserError, match="clock_drift_ppm"):
        LoopParams(clock_drift_ppm=2e4)
