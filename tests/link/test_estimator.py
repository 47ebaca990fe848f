"""The delay estimator on hand-made measurement packets (the link-driven cases are in
test_playout.py)."""

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.link import DelayEstimator, MeasurementPacket


def _packet(seq, sent_s, rx_seq, rx_delay_s, cmd_row=-1, applied_delay_s=0.0):
    return MeasurementPacket(
        seq=seq,
        sent_s=sent_s,
        blocks_m=np.zeros(4),
        cmd_seq=rx_seq if cmd_row >= 0 else -1,
        cmd_row=cmd_row,
        cmd_sent_s=rx_seq * 0.01,
        cmd_applied_s=rx_seq * 0.01 + cmd_row * 0.01 + applied_delay_s,
        rx_seq=rx_seq,
        rx_sent_s=rx_seq * 0.01,
        rx_received_s=rx_seq * 0.01 + rx_delay_s,
    )


def test_nothing_before_enough_samples_then_the_quantile():
    est = DelayEstimator(0.01, window=100, quantile=0.9, min_samples=5)
    rng = np.random.default_rng(0)
    delays = rng.uniform(0.1, 0.2, 100)
    for i, d in enumerate(delays):
        if i < 4:
            assert est.uplink_s() is None
        est.observe(i * 0.01 + 0.002, _packet(i, i * 0.01, i, d))
    assert est.uplink_s() == pytest.approx(np.quantile(delays, 0.9), abs=0.003)
    assert est.downlink_s() == pytest.approx(0.002)


def test_each_command_packet_counted_once_and_stale_measurements_flagged():
    est = DelayEstimator(0.01, min_samples=1, quantile=0.5)
    assert est.observe(0.10, _packet(1, 0.09, 3, 0.05))
    assert not est.observe(0.11, _packet(0, 0.08, 3, 0.05))  # older measurement, same echo
    est.observe(0.12, _packet(2, 0.11, 4, 0.02))
    est.observe(0.13, _packet(3, 0.12, 5, 0.03))
    # samples 0.05, 0.02, 0.03: median 0.03 (counting packet 3 twice would give 0.05)
    assert est.uplink_s() == pytest.approx(0.03)


def test_command_delay_is_application_minus_meant_time():
    est = DelayEstimator(0.01, min_samples=1)
    for i in range(20):
        est.observe(i * 0.01, _packet(i, i * 0.01, i, 0.1, cmd_row=2, applied_delay_s=0.3))
    assert est.command_delay_s() == pytest.approx(0.3)


def test_a_few_close_samples_are_not_a_steady_delay():
    est = DelayEstimator(0.01, min_samples=1)
    # a jittery link's first three samples can fall within 3 ms of each other by chance
    for i, d in enumerate([0.215, 0.217, 0.218]):
        est.observe(i * 0.01, _packet(i, i * 0.01, i, d))
    assert est.uplink_spread_s() < 0.005
    assert not est.uplink_steady(0.005)
    for i in range(3, 8):
        est.observe(i * 0.01, _packet(i, i * 0.01, i, 0.216))
    assert est.uplink_steady(0.005)
    est.observe(0.08, _packet(8, 0.08, 8, 0.29))
    assert not est.uplink_steady(0.005)


@pytest.mark.parametrize(
    "kwargs, word",
    [({"period_s": 0.0}, "period_s"), ({"quantile": 1.5}, "quantile"), ({"window": 0}, "window")],
)
def test_bad_settings_name_the_field(kwargs, word):
    with pytest.raises(UserError, match=word):
        DelayEstimator(**{"period_s": 0.01, **kwargs})


@pytest.mark.parametrize("size", [1, 5, 64])
def test_a_windows_quantile_is_that_of_its_last_samples_through_wraparound(size):
    from needlebot.link.estimator import _Window

    window = _Window(size, 0.9)
    rng = np.random.default_rng(size)
    samples = rng.normal(0.1, 0.02, 3 * size + 7)
    for i, value in enumerate(samples):
        window.add(float(value))
        window._cache = None  # recompute now, whatever the refresh count
        last = samples[max(0, i + 1 - size) : i + 1]
        kth = min(int(np.ceil(0.9 * (len(last) - 1))), len(last) - 1)
        assert window.quantile() == np.partition(last, kth)[kth], i
