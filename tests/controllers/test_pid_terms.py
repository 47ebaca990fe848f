"""PID term by term (needlebot.controllers.pid): one step's command against the module
docstring's formulas, the derivative filter, the integral band and rest rule, both anti-windup
schemes at a bound, the velocity form, the counters and the settings' limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.surrogate import RHO, TS, context
from needlebot.controllers import Measurement
from needlebot.controllers.pid import PID, PIDConfigError, PIDSettings, make_pid
from needlebot.core.errors import RunError, UserError

TRAVEL_RAD = 0.02 / RHO  # the surrogate context's travel (m) as a motor angle


def _pid(**kw) -> PID:
    return PID(context(), PIDSettings(**kw))


def _start(ctrl: PID, y0=None, u0=None) -> PID:
    y0 = np.zeros(4) if y0 is None else np.asarray(y0, float)
    ctrl.reset(Measurement(0.0, y0), np.zeros(4) if u0 is None else np.asarray(u0, float))
    return ctrl


def _u(ctrl: PID, y, r, k: int = 1) -> np.ndarray:
    return ctrl.step(Measurement(k * TS, np.asarray(y, float)), np.asarray(r, float))


R = np.array([1e-4, -2e-4, 3e-4, -0.5e-4])
Y = np.array([0.5e-4, 1e-4, -1e-4, 0.0])
E = R - Y


def test_one_step_is_feedforward_plus_kp_e_plus_ki_e_ts():
    c = _start(_pid(kp=0.7, ki=3.0, kd=0.0))
    np.testing.assert_allclose(_u(c, Y, R), (R + 0.7 * E + 3.0 * E * TS) / RHO, rtol=1e-12)
    # the integral adds up: the second step holds two samples' worth
    np.testing.assert_allclose(_u(c, Y, R, 2), (R + 0.7 * E + 3.0 * 2 * E * TS) / RHO, rtol=1e-12)
    c = _start(_pid(kp=0.7, ki=0.0, feedforward=False))
    np.testing.assert_allclose(_u(c, Y, R), 0.7 * E / RHO, rtol=1e-12)


def test_a_preview_reference_uses_its_first_row():
    c = _start(_pid(kp=0.5, ki=0.0))
    rows = np.vstack([R, R + 1e-3, R - 1e-3])
    np.testing.assert_allclose(_u(c, Y, rows), (R + 0.5 * E) / RHO, rtol=1e-12)


@pytest.mark.parametrize("on", ["measurement", "error"])
def test_the_derivative_is_filtered_backward_euler_and_has_no_first_sample_kick(on):
    tau, kd = 0.03, 0.2
    alpha = tau / (tau + TS)
    y0 = np.array([1e-4, 0.0, -1e-4, 2e-4])
    c = _start(_pid(kp=0.0, ki=0.0, kd=kd, derivative_tau_s=tau, derivative_on=on), y0=y0)
    r = np.full(4, 3e-5)  # held: on the measurement it must not count
    # first sample: nothing to differentiate against, whatever the reset reading was
    np.testing.assert_allclose(_u(c, Y, r), r / RHO, atol=1e-12)
    y2 = Y + np.array([2e-5, -1e-5, 3e-5, 0.0])
    r2 = np.full(4, 1e-5) if on == "error" else r  # the error's derivative sees the reference
    x1, x2 = (-Y, -y2) if on == "measurement" else (r - Y, r2 - y2)
    d1 = (1 - alpha) * (x2 - x1) / TS
    np.testing.assert_allclose(_u(c, y2, r2, 2), (r2 + kd * d1) / RHO, rtol=1e-9)
    # then the filter decays by alpha per step while the input holds still
    np.testing.assert_allclose(_u(c, y2, r2, 3), (r2 + kd * alpha * d1) / RHO, rtol=1e-9)


def test_a_rising_measurement_is_damped():
    c = _start(_pid(kp=0.0, ki=0.0, kd=0.1, feedforward=False))
    _u(c, np.zeros(4), np.zeros(4))
    assert np.all(_u(c, np.full(4, 1e-4), np.zeros(4), 2) < 0)


def test_the_integral_band_and_the_rest_rule():
    band = 1e-4
    c = _start(_pid(kp=0.0, ki=10.0, feedforward=False, integral_band_m=band, integral_rest_s=0.05))
    y = np.zeros(4)
    r = np.array([0.5e-4, 1e-4, 1.5e-4, -2e-4])  # inside, on the band's edge, outside, outside
    u = _u(c, y, r)
    np.testing.assert_allclose(u, 10.0 * np.where(np.abs(r) <= band, r * TS, 0.0) / RHO)
    # resting (not moving) for integral_rest_s: every error is integrated from then on
    steps = round(0.05 / TS)
    for k in range(2, steps + 1):
        u = _u(c, y, r, k)
    inside = np.abs(r) <= band
    # the rest clock passed 0.05 s at the 5th step; the axes outside the band integrate from it
    np.testing.assert_allclose(u[inside], 10.0 * steps * r[inside] * TS / RHO, rtol=1e-9)
    np.testing.assert_allclose(u[~inside], 10.0 * r[~inside] * TS / RHO, rtol=1e-9)


def test_a_moving_block_is_not_resting():
    speed = 1e-3  # m/s, the default integral_speed_m_s
    c = _start(_pid(kp=0.0, ki=10.0, feedforward=False, integral_band_m=1e-5, integral_rest_s=TS))
    r = np.full(4, 5e-4)  # outside the band: integrated only at rest
    moves = np.array([0.5, 1.0, 1.5, 3.0]) * speed * TS  # slower, at, and faster than the limit
    u = _u(c, moves, r)
    at_rest = moves <= speed * TS
    expected = np.where(at_rest, 10.0 * (r - moves) * TS, 0.0) / RHO
    np.testing.assert_allclose(u, expected, rtol=1e-9, atol=1e-12)


def test_clip_to_travel_and_count_saturated_steps():
    c = _start(_pid(kp=1.0, ki=0.0))
    far = np.array([0.05, -0.05, 0.0, 0.0])
    u = _u(c, np.zeros(4), far)
    np.testing.assert_allclose(u, [TRAVEL_RAD, -TRAVEL_RAD, 0.0, 0.0])
    _u(c, np.zeros(4), np.zeros(4), 2)
    assert c.stats() == {"steps": 2.0, "saturated_steps": 1.0}
    free = _start(_pid(kp=1.0, ki=0.0, travel_limits=False))
    np.testing.assert_allclose(_u(free, np.zeros(4), far), 2 * far / RHO)
    np.testing.assert_allclose(_u(free, np.zeros(4), -far), -2 * far / RHO)
    # a new run counts again from zero
    _start(c)
    assert c.stats() == {"steps": 0.0, "saturated_steps": 0.0}


def _saturate(mode: str, steps: int, **kw) -> tuple[PID, np.ndarray]:
    c = _start(
        _pid(kp=0.0, ki=50.0, feedforward=False, integral_band_m=math.inf, anti_windup=mode, **kw)
    )
    r = np.array([0.05, -0.05, 1e-4, 0.0])  # axes 0 and 1 out of reach, axis 2 within
    for k in range(1, steps + 1):
        u = _u(c, np.zeros(4), r, k)
    return c, u


def test_clamp_freezes_only_the_saturated_axes_that_push_outwards():
    c, u = _saturate("clamp", 40)
    # axes 0 and 1 saturate at the first step and their error pushes outwards: frozen at zero
    np.testing.assert_array_equal(c._integral[:2], [0.0, 0.0])
    np.testing.assert_allclose(c._integral[2], 40 * 1e-4 * TS, rtol=1e-9)
    np.testing.assert_allclose(u[:2], [TRAVEL_RAD, -TRAVEL_RAD])
    none, _ = _saturate("none", 40)
    np.testing.assert_allclose(none._integral[:2], [0.05 * 40 * TS, -0.05 * 40 * TS], rtol=1e-9)
    # saturated by the feed-forward, with the error pulling back inwards: it integrates
    c = _start(_pid(kp=0.0, ki=50.0, integral_band_m=math.inf, anti_windup="clamp"))
    y = np.array([0.06, 0.04, -0.06, -0.04])
    _u(c, y, np.array([0.05, 0.05, -0.05, -0.05]))
    np.testing.assert_allclose(c._integral, [-0.01 * TS, 0.0, 0.01 * TS, 0.0], rtol=1e-9)


def test_back_calculation_bleeds_the_excess_and_never_past_zero():
    gain = 5.0
    c, u = _saturate("back-calculation", 1, tracking_gain_per_s=gain)
    ki = 50.0
    r = np.array([0.05, -0.05, 1e-4, 0.0])
    i1 = r * TS
    u_unsat = ki * i1 / RHO
    excess = u_unsat - np.clip(u_unsat, -TRAVEL_RAD, TRAVEL_RAD)
    np.testing.assert_allclose(c._integral, i1 - gain * TS * excess * RHO / ki, rtol=1e-9)
    assert excess[0] > 0 and excess[2] == 0
    # a bleed larger than the integral stops at zero
    c, _ = _saturate("back-calculation", 30, tracking_gain_per_s=1e6)
    np.testing.assert_array_equal(c._integral[:2], [0.0, 0.0])
    assert c._integral[2] > 0


@pytest.mark.parametrize("ki", [0.0, 0.5])
def test_back_calculation_with_a_small_or_no_integral_gain(ki):
    c = _start(
        _pid(kp=0.0, ki=ki, kd=0.0, integral_band_m=math.inf, anti_windup="back-calculation")
    )
    r = np.array([0.05, -0.05, 1e-4, 0.0])  # the feed-forward alone is out of reach
    for k in range(1, 4):
        u = _u(c, np.zeros(4), r, k)
    assert np.all(np.isfinite(c._integral)) and np.all(np.isfinite(u))
    np.testing.assert_allclose(u[:2], [TRAVEL_RAD, -TRAVEL_RAD])
    if ki > 0:  # bled towards zero on the saturated axes, stopped there
        np.testing.assert_array_equal(c._integral[:2], [0.0, 0.0])
        np.testing.assert_allclose(c._integral[2], 3 * 1e-4 * TS, rtol=1e-9)


def test_velocity_form_integrates_the_commanded_speed():
    c = _start(_pid(kp=2.0, ki=0.0, form="velocity"), u0=np.full(4, 0.1))
    u1 = _u(c, Y, R)
    np.testing.assert_allclose(u1, (0.1 * RHO + TS * 2.0 * E) / RHO, rtol=1e-12)
    u2 = _u(c, Y, R, 2)
    np.testing.assert_allclose(u2, (u1 * RHO + TS * 2.0 * E) / RHO, rtol=1e-12)


def test_step_before_reset_and_a_bad_gain_per_metre_are_refused():
    with pytest.raises(RunError, match=r"pid: step\(\) called before reset\(\)"):
        _pid().step(Measurement(0.0, np.zeros(4)), np.zeros(4))
    ctx = context()
    bad = type(ctx)(**{**ctx.__dict__, "m_per_rad": 0.0})
    with pytest.raises(PIDConfigError, match="m_per_rad must be > 0, got 0.0"):
        PID(bad)


def test_make_pid_names_the_controller_and_the_setting():
    assert make_pid(context()).name == "pid"
    assert PID(context()).name == "pid"
    mine = make_pid(context(), name="mine", kp=0.5)
    assert mine.settings.kp == 0.5 and mine.name == "mine"
    ctx = context()
    fresh = PID(ctx)
    assert fresh.context is ctx
    assert fresh.stats() == {"steps": 0.0, "saturated_steps": 0.0}  # before any run
    with pytest.raises(Exception, match="controller 'mine'"):
        make_pid(context(), name="mine", kq=0.5)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"kp": -1.0}, "pid.kp = -1.0 is outside 0..1e+06"),
        ({"ki": math.nan}, "pid.ki = nan is not finite; need 0..1e+06"),
        ({"kd": math.inf}, "pid.kd = inf is not finite; need 0..1e+06"),
        ({"derivative_tau_s": 0.0}, "pid.derivative_tau_s = 0.0 must be > 0 and <= 10 s"),
        ({"tracking_gain_per_s": -0.1}, "pid.tracking_gain_per_s = -0.1 is outside 0..1e+06 1/s"),
        ({"integral_band_m": 0.0}, "pid.integral_band_m = 0.0 must be > 0 m"),
        ({"integral_rest_s": -1.0}, "pid.integral_rest_s = -1.0 is outside 0..3600 s"),
        ({"integral_speed_m_s": -1.0}, "pid.integral_speed_m_s = -1.0 is outside 0..10 m/s"),
    ],
)
def test_settings_limits_are_named(kw, message):
    # the one checker (core/checks.py) names the setting and its declared range
    with pytest.raises(UserError) as info:
        PIDSettings(**kw)
    assert str(info.value) == message


def test_settings_at_their_limits_are_accepted():
    PIDSettings(kp=0.0, ki=0.0, kd=0.0, tracking_gain_per_s=0.0, integral_rest_s=0.0)
    PIDSettings(integral_speed_m_s=0.0, derivative_tau_s=1e-6, integral_band_m=1e-9)
