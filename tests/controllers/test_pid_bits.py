"""The PID's per-axis float arithmetic gives the bits of the same formulas on 4-vectors with
numpy's elementwise operations (the reference below), for every form, derivative input,
anti-windup scheme and limit setting, through saturation and back; and its one-float clip and
sign are numpy's, zeros, infinities and NaN included."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from controllers.surrogate import RHO, TS, context
from needlebot.controllers import Measurement
from needlebot.controllers.pid import PID, PIDSettings, _clip, _sign


class NumpyPID:
    """The PID's formulas on 4-vectors with numpy (the module docstring's, in its order)."""

    def __init__(self, s: PIDSettings, u_min, u_max, u0, y0):
        self.s, self.alpha = s, s.derivative_tau_s / (s.derivative_tau_s + TS)
        self.u_min = np.asarray(u_min, float) if s.travel_limits else np.full(4, -np.inf)
        self.u_max = np.asarray(u_max, float) if s.travel_limits else np.full(4, np.inf)
        self.i, self.d, self.rest = np.zeros(4), np.zeros(4), np.zeros(4)
        self.x_prev, self.y_prev, self.first = y0.copy(), y0.copy(), True
        self.p = u0 * RHO

    def step(self, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        s, ts = self.s, TS
        e = r - y
        x = -y if s.derivative_on == "measurement" else e
        if self.first:
            self.x_prev, self.first = x, False
        self.d = self.alpha * self.d + (1.0 - self.alpha) * (x - self.x_prev) / ts
        self.x_prev = x
        slow = np.abs(y - self.y_prev) <= s.integral_speed_m_s * ts
        self.y_prev = y
        self.rest = np.where(slow, self.rest + ts, 0.0)
        active = (np.abs(e) <= s.integral_band_m) | (self.rest >= s.integral_rest_s)
        i_new = self.i + np.where(active, e * ts, 0.0)
        v = s.kp * e + s.kd * self.d + s.ki * i_new
        p = ((r if s.feedforward else 0.0) + v) if s.form == "position" else self.p + ts * v
        u_unsat = p / RHO
        u = np.clip(u_unsat, self.u_min, self.u_max)
        excess = u_unsat - u
        saturated = excess != 0.0
        if s.anti_windup == "clamp":
            self.i = np.where(saturated & (np.sign(excess) == np.sign(e)), self.i, i_new)
        elif s.anti_windup == "back-calculation" and s.ki > 0:
            bled = i_new - s.tracking_gain_per_s * ts * excess * RHO / s.ki
            crossed = np.sign(bled) != np.sign(i_new)
            self.i = np.where(crossed & saturated, 0.0, bled)
        else:
            self.i = i_new
        if s.form == "velocity":
            self.p = u * RHO
        return u


SETTINGS = [
    dict(form=form, derivative_on=on, anti_windup=aw, feedforward=ff, travel_limits=lim)
    for form, on, aw, ff, lim in itertools.product(
        ("position", "velocity"),
        ("measurement", "error"),
        ("clamp", "back-calculation", "none"),
        (True, False),
        (True, False),
    )
]


@pytest.mark.parametrize("kw", SETTINGS, ids=lambda kw: "-".join(str(v) for v in kw.values()))
def test_the_float_arithmetic_gives_numpys_bits(kw):
    gains = dict(kp=0.8, ki=30.0, kd=0.004) if kw["form"] == "position" else dict(kp=13.0, ki=2.0)
    s = PIDSettings(**gains, integral_band_m=2e-3, **kw)
    ctx = context(travel_m=0.01)
    rng = np.random.default_rng(7)
    u0 = rng.normal(0.0, 1.0, 4)
    y = np.clip(u0 * RHO, -0.01, 0.01)
    pid = PID(ctx, s)
    pid.reset(Measurement(0.0, y), u0)
    ref = NumpyPID(s, ctx.u_min_rad, ctx.u_max_rad, u0, y)
    saturated = 0
    for k in range(400):
        # a reference that leaves the travel and comes back, blocks that lag, stop and rest
        r = 0.013 * np.sin(0.02 * k + np.arange(4)) + rng.normal(0.0, 1e-4, 4)
        y = y + 0.2 * (np.clip(r, -0.01, 0.01) - y) * (k % 50 < 35)
        y = np.round(y, 6)  # an encoder's quantised reading: exact repeats, exact rests
        got = pid.step(Measurement(k * TS, y), r[None, :])
        want = ref.step(y, r)
        assert got.tobytes() == want.tobytes(), k
        saturated += bool(np.any(got != np.clip(got, -0.01 / RHO, 0.01 / RHO)))
    assert np.asarray(pid._integral).tobytes() == ref.i.tobytes()
    if kw["travel_limits"]:
        assert pid.stats()["saturated_steps"] > 0  # the bounds were exercised


SPECIAL = [0.0, -0.0, 1.5, -1.5, 2.0, -2.0, math.inf, -math.inf, math.nan, 5e-324, -5e-324]


def test_clip_and_sign_of_one_float_are_numpys():
    for x, low, high in itertools.product(SPECIAL, [-2.0, 0.0, -0.0, -math.inf], [2.0, math.inf]):
        want = np.clip(np.array([x]), np.array([low]), np.array([high]))[0]
        assert np.array(_clip(x, low, high)).tobytes() == np.array(want).tobytes(), (x, low, high)
    for x in SPECIAL:
        a, b = _sign(x), float(np.sign(x))
        assert (a == b) or (math.isnan(a) and math.isnan(b)), x
