"""The link's small parts, exactly: the presets' parameters, the link's two seeded directions,
the estimator's quantile, window and limits, and the playout's echoes, schedule and changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.link import Link, LinkParams, preset
from needlebot.link.channel import Channel, ChannelParams
from needlebot.link.estimator import DelayEstimator
from needlebot.link.packets import CommandPacket, LinkEcho, MeasurementPacket
from needlebot.link.playout import Playout, PlayoutParams
from needlebot.link.presets import LAN, PRESETS, constant, drift_100_300

# ------------------------------------------------------------------------------------ presets


def test_the_presets_are_what_their_docstrings_say():
    assert constant(40.0) == LinkParams(ChannelParams(delay_ms=40.0), ChannelParams())
    assert preset("constant") == LinkParams(ChannelParams(), ChannelParams())
    assert LAN == ChannelParams(delay_ms=0.5, jitter="normal", jitter_ms=0.1)
    assert preset("lan") == LinkParams(LAN, LAN)
    way = ChannelParams(delay_ms=72.5, jitter="gamma", jitter_ms=3.5, gamma_shape=2.0, loss=0.001)
    assert preset("transatlantic") == LinkParams(way, way)
    up = ChannelParams(delay_ms=250.0, jitter="uniform", jitter_ms=50.0, loss=0.01)
    assert preset("jittery-250") == LinkParams(up, LAN)
    up = ChannelParams(delay_ms=150.0, burst_loss=0.05, burst_length=4.0)
    assert preset("bursty-150") == LinkParams(up, LAN)
    up = ChannelParams(delay_ms=100.0, drift_to_ms=300.0, drift_duration_s=10.0)
    assert preset("drift-100-300") == LinkParams(up, LAN)
    assert drift_100_300(4.0).uplink.drift_duration_s == 4.0
    assert list(PRESETS) == [
        "constant",
        "lan",
        "transatlantic",
        "jittery-250",
        "bursty-150",
        "drift-100-300",
    ]
    with pytest.raises(UserError) as info:
        preset("wifi")
    assert str(info.value) == (
        "link preset 'wifi' is unknown; choose one of constant, lan, transatlantic, "
        "jittery-250, bursty-150, drift-100-300"
    )


# --------------------------------------------------------------------------------------- link


def test_the_two_directions_draw_from_their_own_seeded_generators():
    jitter = ChannelParams(delay_ms=10.0, jitter="uniform", jitter_ms=5.0)
    link = Link(LinkParams(jitter, jitter), seed=7)
    assert Link().params == LinkParams()
    up, down = np.random.SeedSequence(7).spawn(2)
    ref_up, ref_down = Channel(jitter, up), Channel(jitter, down)
    for k in range(20):
        t = 0.01 * k
        a = link.send_command(t, k, np.zeros((1, 4)), 0.01, apply_s=t + 0.02)
        b = link.send_measurement(MeasurementPacket(k, t, np.zeros(4)))
        assert a == ref_up.send(t, None) and b == ref_down.send(t, None)
    assert a != b
    assert link.next_command_arrival_s() == pytest.approx(min(ref_up.due(1.0))[0])
    (arrival, packet), *_ = link.commands_due(1.0)
    assert packet.apply_s == pytest.approx(0.02) and packet.period_s == 0.01 and packet.seq == 0
    assert link.measurements_due(1.0)[0][1].seq == 0
    assert link.next_command_arrival_s() is None


# ---------------------------------------------------------------------------------- estimator


def _echo(k: int, up_ms: float, down_ms: float = 2.0) -> LinkEcho:
    t = 0.01 * k
    return LinkEcho(k, t, t + down_ms * 1e-3, rx_seq=k, rx_sent_s=t - up_ms * 1e-3, rx_received_s=t)


def test_the_quantile_is_an_order_statistic_of_the_window():
    est = DelayEstimator(0.01, window=20, quantile=0.9, min_samples=1)
    values = np.arange(1.0, 31.0)  # 1..30 ms; the window keeps the last 20 (11..30)
    for k, v in enumerate(values):
        est.observe(0.01 * k + 0.002, _echo(k, v))
    # ceil(0.9 * 19) = 18: the 19th smallest of 11..30
    assert est.uplink_s() == pytest.approx(29e-3)
    assert est.uplink_spread_s() == pytest.approx(19e-3)
    assert est.downlink_s() == pytest.approx(2e-3)
    assert est.round_trip_s() == pytest.approx(31e-3)
    top = DelayEstimator(0.01, window=5, quantile=1.0, min_samples=1)
    low = DelayEstimator(0.01, window=5, quantile=0.0, min_samples=1)
    for k, v in enumerate([5.0, 1.0, 9.0, 3.0]):
        top.observe(0.0, _echo(k, v))
        low.observe(0.0, _echo(k, v))
    assert top.uplink_s() == pytest.approx(9e-3) and low.uplink_s() == pytest.approx(1e-3)


def test_the_quantile_is_refreshed_every_eight_samples():
    est = DelayEstimator(0.01, window=256, quantile=1.0, min_samples=1)
    est.observe(0.0, _echo(0, 10.0))
    assert est.uplink_due()
    assert est.uplink_s() == pytest.approx(10e-3)
    assert not est.uplink_due()
    for k in range(1, 8):  # seven more: still the cached value
        est.observe(0.0, _echo(k, 50.0))
        assert est.uplink_s() == pytest.approx(10e-3), k
    est.observe(0.0, _echo(8, 50.0))  # the eighth since: recomputed
    assert est.uplink_due()
    assert est.uplink_s() == pytest.approx(50e-3)


def test_defaults_and_min_samples():
    est = DelayEstimator(0.01)
    assert est.min_samples == 10
    for k in range(9):
        est.observe(0.0, _echo(k, 20.0))
    assert est.uplink_s() is None and est.round_trip_s() is None and not est.uplink_due()
    est.observe(0.0, _echo(9, 20.0))
    assert est.uplink_s() == pytest.approx(20e-3)
    assert est.uplink_steady(1e-3) and not est.uplink_steady(1e-3, min_samples=11)
    assert not est.settled()  # a quarter of 256
    for k in range(10, 64):
        est.observe(0.0, _echo(k, 20.0))
    assert est.settled() and not est.settled(0.5)
    assert est.uplink_spread_s() == pytest.approx(0.0, abs=1e-15)
    assert DelayEstimator(0.01).uplink_spread_s() == math.inf


def test_steady_means_strictly_within_the_tolerance():
    est = DelayEstimator(0.01, min_samples=1)
    for k, v in enumerate([20.0, 21.0, 20.5, 20.0, 21.0]):
        est.observe(0.0, _echo(k, v))
    assert est.uplink_steady(1.1e-3) and not est.uplink_steady(1.0e-3)


def test_an_echo_without_a_command_packet_adds_only_a_downlink_sample():
    est = DelayEstimator(0.01, min_samples=1)
    assert est.observe(0.003, LinkEcho(0, 0.0, 0.003))
    assert est.uplink_s() is None and est.downlink_s() == pytest.approx(3e-3)
    assert est.command_delay_s() is None
    assert not est.observe(0.004, LinkEcho(0, 0.0, 0.004))  # not newer
    assert est.newest_seq == 0


def test_only_a_newer_row_in_force_adds_a_command_sample():
    est = DelayEstimator(0.02, min_samples=1)
    base = dict(cmd_seq=3, cmd_sent_s=1.0)
    est.observe(0.0, LinkEcho(0, 0.0, 0.0, cmd_row=2, cmd_applied_s=1.0 + 2 * 0.02 + 0.005, **base))
    assert est.command_delay_s() == pytest.approx(0.005)
    est.observe(0.0, LinkEcho(1, 0.0, 0.0, cmd_row=2, cmd_applied_s=9.0, **base))  # same row
    est.observe(0.0, LinkEcho(2, 0.0, 0.0, cmd_row=1, cmd_applied_s=9.0, **base))  # older row
    assert est.command_delay_s() == pytest.approx(0.005)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"period_s": 0.0}, "estimator period_s must be > 0 s, got 0.0"),
        ({"period_s": math.nan}, "estimator period_s must be > 0 s, got nan"),
        ({"window": 0}, "estimator window must be a positive integer, got 0"),
        ({"window": 2.5}, "estimator window must be a positive integer, got 2.5"),
        ({"quantile": -0.1}, "estimator quantile = -0.1 is outside 0..1"),
        ({"quantile": 1.1}, "estimator quantile = 1.1 is outside 0..1"),
        ({"min_samples": 0}, "estimator min_samples = 0 is outside 1..256"),
        ({"min_samples": 257}, "estimator min_samples = 257 is outside 1..256"),
    ],
)
def test_estimator_limits_are_named(kwargs, message):
    args = {"period_s": 0.01, **kwargs}
    with pytest.raises(UserError) as info:
        DelayEstimator(**args)
    assert str(info.value) == message


def test_estimator_limits_are_inclusive():
    DelayEstimator(0.01, window=1, quantile=0.0, min_samples=1)
    DelayEstimator(0.01, window=256, quantile=1.0, min_samples=256)


# ------------------------------------------------------------------------------------ playout


def _plan(seq: int, sent_s: float, rows: int = 3, apply_s=None) -> CommandPacket:
    plan = np.arange(rows * 4, dtype=float).reshape(rows, 4) + 100.0 * seq
    return CommandPacket(seq, sent_s, plan, 0.01, apply_s)


def test_before_the_first_packet_the_echo_says_none():
    p = Playout()
    assert p.command_at(0.0) is None and p.in_force == (-1, -1)
    assert p.next_change_s(0.0) == math.inf
    m = p.measurement(4, 0.5, np.ones(4))
    assert (m.seq, m.sent_s, m.cmd_seq, m.cmd_row, m.rx_seq) == (4, 0.5, -1, -1, -1)
    assert math.isnan(m.cmd_sent_s) and math.isnan(m.cmd_applied_s) and math.isnan(m.rx_sent_s)
    np.testing.assert_array_equal(m.blocks_m, np.ones(4))


def test_rows_follow_the_schedule_and_the_echo_says_which():
    p = Playout()
    p.receive(_plan(0, 0.0), 0.05)
    assert p.next_change_s(0.0) == pytest.approx(0.05)  # the waiting packet's start
    assert p.command_at(0.049) is None
    np.testing.assert_array_equal(p.command_at(0.05), _plan(0, 0.0).plan_rad[0])
    assert p.next_change_s(0.05) == pytest.approx(0.06)
    np.testing.assert_array_equal(p.command_at(0.0650), _plan(0, 0.0).plan_rad[1])
    m = p.measurement(0, 0.066, np.zeros(4))
    assert (m.cmd_seq, m.cmd_row, m.cmd_sent_s) == (0, 1, 0.0)
    assert m.cmd_applied_s == pytest.approx(0.065) and p.in_force == (0, 1)
    assert (m.rx_seq, m.rx_sent_s, m.rx_received_s) == (0, 0.0, 0.05)
    assert p.next_change_s(0.066) == pytest.approx(0.07)
    np.testing.assert_array_equal(p.command_at(0.5), _plan(0, 0.0).plan_rad[2])  # the last row held
    assert p.next_change_s(0.5) == math.inf


def test_an_echo_carries_every_field_of_its_packet_and_its_arrival():
    packet = MeasurementPacket(7, 1.5, np.ones(4), 3, 2, 1.25, 1.31, 4, 1.4, 1.45)
    echo = LinkEcho.of(packet, 1.52)
    assert echo.received_s == 1.52
    for name in LinkEcho._fields:
        if name != "received_s":
            assert getattr(echo, name) == getattr(packet, name), name


def test_a_row_starts_exactly_at_its_time():
    p = Playout()
    p.receive(_plan(0, 0.0), 0.0)
    np.testing.assert_array_equal(p.command_at(0.0), _plan(0, 0.0).plan_rad[0])
    assert p.next_change_s(0.0) == pytest.approx(0.01)
    np.testing.assert_array_equal(p.command_at(0.01), _plan(0, 0.0).plan_rad[1])
    np.testing.assert_array_equal(p.command_at(0.02), _plan(0, 0.0).plan_rad[2])


def test_the_newest_started_packet_wins_and_older_ones_are_dropped():
    p = Playout(PlayoutParams(mode="playout", playout_delay_ms=30.0))
    p.receive(_plan(0, 0.0), 0.001)
    p.receive(_plan(2, 0.005), 0.002)  # starts 0.035
    p.receive(_plan(1, 0.002), 0.003)  # starts 0.032
    assert p.next_change_s(0.0) == pytest.approx(0.03)
    np.testing.assert_array_equal(p.command_at(0.031), _plan(0, 0.0).plan_rad[0])
    np.testing.assert_array_equal(p.command_at(0.033), _plan(1, 0.002).plan_rad[0])
    np.testing.assert_array_equal(p.command_at(0.036), _plan(2, 0.005).plan_rad[0])
    assert p.in_force == (2, 0)
    p.receive(_plan(2, 0.005), 0.04)  # a duplicate of the packet in force: ignored
    p.receive(_plan(1, 0.002), 0.04)  # older: ignored
    np.testing.assert_array_equal(p.command_at(0.05), _plan(2, 0.005).plan_rad[1])
    assert p.measurement(0, 0.05, np.zeros(4)).rx_seq == 1  # yet echoed as received
    # both started by the same instant: the newer one, and the older is not kept waiting
    q = Playout()
    q.receive(_plan(5, 0.0), 0.01)
    q.receive(_plan(6, 0.0), 0.01)
    np.testing.assert_array_equal(q.command_at(0.01), _plan(6, 0.0).plan_rad[0])
    assert q._waiting == []


def test_a_planned_start_carried_by_the_packet():
    p = Playout(PlayoutParams(mode="playout", playout_delay_ms=500.0))
    p.receive(_plan(0, 0.0, apply_s=0.02), 0.005)
    assert p.command_at(0.019) is None
    np.testing.assert_array_equal(p.command_at(0.02), _plan(0, 0.0).plan_rad[0])


def test_playout_settings_are_checked():
    with pytest.raises(UserError) as info:
        PlayoutParams(mode="late")  # type: ignore[arg-type]
    assert str(info.value) == "playout mode = 'late' is unknown; choose 'arrival' or 'playout'"
    with pytest.raises(UserError, match="playout_delay_ms"):
        PlayoutParams(playout_delay_ms=1001.0)
    PlayoutParams(mode="playout", playout_delay_ms=1000.0)
