"""The watchdog's hold ramp: to rest at the drive's deceleration, then still."""

from __future__ import annotations

import numpy as np

from needlebot.net.hold import HoldRamp, hold_deceleration_rad_s2
from needlebot.plant import PlantParams


def test_ramp_stops_within_the_deceleration_limit():
    decel = hold_deceleration_rad_s2(PlantParams())
    speed = np.array([200.0, -150.0, 0.0, 50.0])
    ramp = HoldRamp(1.0, np.zeros(4), speed, decel)
    dt = 1e-4
    t = 1.0 + np.arange(0, 0.01, dt)
    u = np.array([ramp.command_at(x) for x in t])
    v = np.diff(u, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    assert np.abs(a).max() <= decel * 1.01
    assert ramp.end_s == 1.0 + 200.0 / decel
    after = ramp.command_at(ramp.end_s + 1.0)
    np.testing.assert_allclose(after, ramp.command_at(ramp.end_s), atol=1e-12)
    np.testing.assert_allclose(after, speed * np.abs(speed) / (2 * decel), rtol=1e-9)


def test_emergency_holds_at_once():
    ramp = HoldRamp(0.0, np.ones(4), np.full(4, 100.0), np.inf)
    np.testing.assert_array_equal(ramp.command_at(0.5), np.ones(4))
