"""The robot's playout buffer, driven over a link at 1 ms resolution, and the delay estimator."""

import numpy as np
import pytest

from needlebot.link import (
    ChannelParams,
    DelayEstimator,
    Link,
    LinkParams,
    Playout,
    PlayoutParams,
    preset,
)
from needlebot.link.packets import CommandPacket

TS = 0.01
DT = 0.001


def _run(link_params, playout_params, duration_s=5.0, k=30, seed=0, drop=()):
    """Controller sends, every TS, a plan whose row j is the meant time t + j TS (the command
    carries its own meaning); the robot polls every DT. Returns (t, meant time in force, est)."""
    link, play, est = Link(link_params, seed), Playout(playout_params), DelayEstimator(TS)
    n = int(round(duration_s / DT))
    meant = np.full(n, np.nan)
    in_force = np.full(n, -1)
    rows = np.arange(k)[:, None] * TS
    for step in range(n):
        t = step * DT
        if step % 10 == 0:
            seq = step // 10
            if seq not in drop:
                link.send_command(t, seq, np.repeat(t + rows, 4, axis=1), TS)
        for arrival, pkt in link.commands_due(t):
            play.receive(pkt, arrival)
        u = play.command_at(t)
        if u is not None:
            meant[step] = u[0]
            in_force[step] = play.in_force[0]
        if step % 10 == 0:
            link.send_measurement(play.measurement(step // 10, t, np.zeros(4)))
        for arrival, m in link.measurements_due(t):
            est.observe(arrival, m)
    _run.in_force = in_force  # the seq in force at each step, for the ordering tests
    return np.arange(n) * DT, meant, est


def _held(t, delay_s):
    """The meant time of the command in force at t when every command is applied delay_s after
    its meant time and held for a period."""
    return np.floor((t - delay_s) / TS + 1e-9) * TS


def test_constant_link_applies_each_command_its_delay_after_sending():
    t, meant, _ = _run(LinkParams(uplink=ChannelParams(delay_ms=250.0)), None)
    ok = t >= 0.25
    np.testing.assert_allclose(meant[ok], _held(t[ok], 0.25), atol=1e-9)
    assert np.all(np.isnan(meant[~ok]))


def test_playout_applies_the_sent_command_at_its_planned_time_despite_jitter():
    lp = preset("jittery-250")
    t, meant, _ = _run(lp, PlayoutParams(mode="playout", playout_delay_ms=310.0))
    ok = t >= 0.4
    # every row applied exactly 310 ms after the time it was meant for, except where a lost
    # packet's slot was bridged by the plan before it (the same meant time: no difference)
    np.testing.assert_allclose(meant[ok], _held(t[ok], 0.31), atol=1e-9)


def test_planned_application_time_carried_by_the_packet():
    play = Playout(PlayoutParams(mode="playout", playout_delay_ms=500.0))
    plan = np.arange(12.0).reshape(3, 4)
    play.receive(CommandPacket(0, 0.0, plan, TS, apply_s=0.2), arrival_s=0.15)
    assert play.command_at(0.199) is None
    np.testing.assert_array_equal(play.command_at(0.2), plan[0])
    np.testing.assert_array_equal(play.command_at(0.215), plan[1])
    assert play.next_change_s(0.215) == pytest.approx(0.22)
    np.testing.assert_array_equal(play.command_at(0.5), plan[2])  # the last row is held


def test_a_lost_packet_is_bridged_by_the_plan_before_it():
    lp = LinkParams(uplink=ChannelParams(delay_ms=100.0))
    t, meant, _ = _run(
        lp, PlayoutParams(mode="playout", playout_delay_ms=150.0), 2.0, drop={50, 51, 52}
    )
    ok = t >= 0.2
    np.testing.assert_allclose(meant[ok], _held(t[ok], 0.15), atol=1e-9)


def test_a_lost_packet_without_a_plan_holds_the_last_command():
    lp = LinkParams(uplink=ChannelParams(delay_ms=100.0))
    t, meant, _ = _run(
        lp, PlayoutParams(mode="playout", playout_delay_ms=150.0), 2.0, k=1, drop={50}
    )
    slot = (t >= 0.65) & (t < 0.66)  # packet 50's slot: packet 49's only row still in force
    np.testing.assert_allclose(meant[slot], 0.49, atol=1e-12)


def test_reordering_never_brings_an_older_command_back():
    play = Playout(PlayoutParams(mode="arrival"))
    old = CommandPacket(5, 0.05, np.full((3, 4), 5.0), TS)
    new = CommandPacket(6, 0.06, np.full((3, 4), 6.0), TS)
    play.receive(new, 0.30)
    assert play.command_at(0.30)[0] == 6.0
    play.receive(old, 0.31)
    for t in (0.31, 0.32, 0.4):
        assert play.command_at(t)[0] == 6.0
    assert play.in_force[0] == 6


def test_over_a_jittery_link_the_packet_in_force_never_goes_back():
    lp = LinkParams(uplink=ChannelParams(delay_ms=100.0, jitter="uniform", jitter_ms=40.0))
    for params in (PlayoutParams(mode="arrival"), PlayoutParams("playout", 110.0)):
        _, meant, _ = _run(lp, params, 3.0)
        seq = _run.in_force[~np.isnan(meant)]
        assert np.all(np.diff(seq) >= 0)
        assert len(np.unique(seq)) > 100  # many packets took over (the rest overtaken)
    # with a playout (some packets late: delays up to 140 ms > 110), the meant time of the
    # command in force never goes back either
    m = meant[~np.isnan(meant)]
    assert np.all(np.diff(m) >= -1e-12)


def test_a_late_packet_takes_over_at_the_row_its_schedule_reached():
    play = Playout(PlayoutParams(mode="playout", playout_delay_ms=50.0))
    plan = np.arange(40.0).reshape(10, 4)
    play.receive(CommandPacket(0, 0.0, plan, TS), arrival_s=0.081)  # meant to start at 0.05
    np.testing.assert_array_equal(play.command_at(0.081), plan[3])


def test_delay_estimate_converges_under_jitter_and_loss():
    t, meant, est = _run(preset("jittery-250"), PlayoutParams(mode="arrival"), duration_s=3.0)
    # uplink uniform on 200..300 ms: its 95th percentile is 295 ms
    assert est.uplink_s() == pytest.approx(0.295, abs=0.006)
    # the delay each command row was really applied with (at the instants rows changed)
    change = np.flatnonzero(np.diff(meant) != 0) + 1
    experienced = (t - meant)[change][-256:]
    assert est.command_delay_s() == pytest.approx(np.percentile(experienced, 95), abs=0.002)
    assert est.downlink_s() == pytest.approx(0.0005 + 1.645 * 0.0001, abs=0.0003)


def test_delay_estimate_with_playout_is_the_playout_delay():
    t, _, est = _run(
        preset("jittery-250"), PlayoutParams(mode="playout", playout_delay_ms=320.0), duration_s=2.0
    )
    assert est.command_delay_s() == pytest.approx(0.32, abs=1e-9)
    assert est.round_trip_s() == pytest.approx(0.295 + 0.00066, abs=0.01)


def test_estimator_follows_a_drifting_delay():
    _, _, est = _run(preset("drift-100-300"), PlayoutParams(mode="arrival"), duration_s=10.0)
    # the last 256 echoed packets were sent over 2.56 s ending ~0.3 s before the end (the
    # echo's own delay): delays 100 + 20 ms/s * t_sent, t_sent in 7.14..9.7 s; their 95th
    # percentile is 100 + 20 * (7.14 + 0.95 * 2.56) ms
    assert est.uplink_s() == pytest.approx(0.1 + 0.02 * (7.14 + 0.95 * 2.56), abs=0.003)


def test_link_is_seeded():
    a = _run(preset("jittery-250"), None, 1.0, seed=2)[1]
    b = _run(preset("jittery-250"), None, 1.0, seed=2)[1]
    c = _run(preset("jittery-250"), None, 1.0, seed=3)[1]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))


class _Arithmetic:
    """The playout's rule computed afresh at every call (no cached row, a scan of every waiting
    packet): what ``Playout``'s shortcuts must reproduce."""

    def __init__(self, params):
        self.arrival, self.delay_s = params.mode == "arrival", params.playout_delay_ms * 1e-3
        self.waiting, self.active, self.start, self.row, self.applied = [], None, 0.0, -1, None

    def receive(self, packet, arrival_s):
        if self.active is not None and packet.seq <= self.active.seq:
            return
        late = packet.apply_s if packet.apply_s is not None else packet.sent_s + self.delay_s
        self.waiting.append((packet.seq, arrival_s if self.arrival else late, packet))

    def command_at(self, t):
        started = [w for w in self.waiting if w[1] <= t + 1e-9]
        if started:
            best = max(started, key=lambda w: w[0])
            self.active, self.start, self.row = best[2], best[1], -1
            self.waiting = [w for w in self.waiting if w[0] > best[0]]
        if self.active is None:
            return None
        k = len(self.active.plan_rad)
        row = min(max(int((t - self.start) / self.active.period_s + 1e-9), 0), k - 1)
        if row != self.row:
            self.row, self.applied = row, t
        return self.active.plan_rad[row]

    def next_change_s(self, t):
        nxt = np.inf
        if self.active is not None:
            row = int((t - self.start) / self.active.period_s + 1e-9)
            if row + 1 < len(self.active.plan_rad):
                nxt = self.start + (row + 1) * self.active.period_s
        starts = [w[1] for w in self.waiting if t + 1e-9 < w[1] < nxt]
        return min(starts, default=nxt)


@pytest.mark.parametrize(
    "playout", [PlayoutParams("arrival"), PlayoutParams("playout"), PlayoutParams("playout", 60.0)]
)
def test_the_playout_finds_what_the_arithmetic_of_every_call_finds(playout):
    """Over a jittery, reordering link with plans of 1 to 6 rows (some planned to apply at a
    time of their own), every physics step's command, row in force, time of its application
    and next change are the plain arithmetic's."""
    link = Link(
        LinkParams(
            uplink=ChannelParams(
                delay_ms=40.0, jitter="uniform", jitter_ms=30.0, reorder=0.2, reorder_delay_ms=25.0
            )
        ),
        seed=3,
    )
    play, ref = Playout(playout), _Arithmetic(playout)
    rng = np.random.default_rng(8)
    changes, last = 0, play.in_force
    for step in range(3000):
        t = step * DT
        if step % 10 == 0:
            rows = int(rng.integers(1, 7))
            apply_s = t + 0.045 if rng.random() < 0.5 else None
            plan = rng.normal(size=(rows, 4))
            link.send_command(t, step // 10, plan, TS, apply_s)
        for arrival, pkt in link.commands_due(t):
            play.receive(pkt, arrival)
            ref.receive(pkt, arrival)
        for when in (t, t + 0.3 * DT):  # a second look within the step (as robot_sample's)
            u, want = play.command_at(when), ref.command_at(when)
            assert (u is None) == (want is None)
            if want is not None:
                assert u is not None and u.tobytes() == want.tobytes()
                assert play.in_force == (ref.active.seq, ref.row)
                assert play.measurement(0, when, np.zeros(4)).cmd_applied_s == ref.applied
            assert play.next_change_s(when) == ref.next_change_s(when)
        changes += play.in_force != last
        last = play.in_force
    assert changes > 200  # rows and packets took over many times
