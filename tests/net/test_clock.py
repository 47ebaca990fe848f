"""The clock estimator: offset and drift from NTP-style exchanges under jitter (minimum-RTT
filtering), and the one thing no exchange can see: a constant asymmetry of the two ways."""

from __future__ import annotations

import numpy as np

from needlebot.net.clock import ClockEstimator


def _exchanges(offset_s, rate, up, down, n=2000, period_s=0.01, hold_s=1e-4):
    """(t1, t2, t3, t4) of ``n`` exchanges; the robot's clock r(t) = t + offset + rate t."""
    robot = lambda t: t + offset_s + rate * t  # noqa: E731
    for i in range(n):
        t1 = i * period_s
        arrive = t1 + up[i]
        t3_true = arrive + hold_s
        yield t1, robot(arrive), robot(t3_true), t3_true + down[i]


def test_offset_and_drift_under_symmetric_jitter():
    rng = np.random.default_rng(1)
    n = 6000  # 60 s of exchanges at 100 Hz
    up = 0.02 + rng.uniform(0, 0.01, n)  # 20..30 ms each way
    down = 0.02 + rng.uniform(0, 0.01, n)
    est = ClockEstimator()
    for ex in _exchanges(-0.05, 100e-6, up, down, n):
        est.add(*ex)
    t_end = (n - 1) * 0.01
    true_offset = -0.05 + 100e-6 * t_end
    assert abs(est.offset_s(t_end) - true_offset) < 0.5e-3
    assert abs(est.drift_ppm - 100.0) < 20.0
    # the fastest exchange's offset alone is within half its round trip
    assert est.min_rtt_s < 0.0405


def test_min_rtt_filter_beats_the_mean():
    rng = np.random.default_rng(2)
    n = 600
    up = 0.01 + rng.gamma(2.0, 0.01, n)  # a queueing tail one way only
    down = np.full(n, 0.01)
    est = ClockEstimator()
    offsets = []
    for t1, t2, t3, t4 in _exchanges(0.2, 0.0, up, down, n):
        est.add(t1, t2, t3, t4)
        offsets.append(0.5 * ((t2 - t1) + (t3 - t4)))
    assert abs(est.offset_s(5.0) - 0.2) < 1e-3
    assert abs(np.mean(offsets) - 0.2) > 5e-3  # what the filter is for


def test_a_constant_asymmetry_stays_in_the_offset():
    n = 300
    up, down = np.full(n, 0.2), np.full(n, 0.0005)
    est = ClockEstimator()
    for ex in _exchanges(0.0, 0.0, up, down, n):
        est.add(*ex)
    assert abs(est.offset_s(1.0) - (0.2 - 0.0005) / 2) < 1e-6


def test_conversions_invert_each_other():
    est = ClockEstimator()
    n = 1000
    for ex in _exchanges(0.05, 100e-6, np.full(n, 0.001), np.full(n, 0.001), n):
        est.add(*ex)
    t = 7.3
    assert abs(est.to_controller(est.to_robot(t)) - t) < 1e-9
