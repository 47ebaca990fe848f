"""The closed loop: delay to the physics step, measurement delay, logging, errors, determinism."""

import numpy as np
import pytest

from needlebot.controllers.base import ControlContext, Measurement
from needlebot.controllers.open_loop import make_open_loop
from needlebot.core.errors import RunError
from needlebot.kinematics import Geometry
from needlebot.loop import MAX_BAD_MEASUREMENTS, LoopError, LoopParams, run_loop
from needlebot.loop.reference import hold, paper_sines, sample_times
from needlebot.plant import Plant, PlantParams, SensorParams


class Ramp:
    """Sends a distinct command every step (a slow ramp on every axis) so the delay is visible."""

    name = "ramp"
    preview_steps = 1

    def __init__(self, m_per_rad, nan_at=None):
        self.k = 0
        self.m_per_rad = m_per_rad
        self.nan_at = nan_at
        self.resets = 0

    def reset(self, measurement, u0_rad):
        self.resets += 1
        self.k = 0

    def step(self, measurement, reference_m):
        self.k += 1
        if self.nan_at is not None and self.k > self.nan_at:
            return np.array([np.nan, 0, 0, 0])
        return np.full(4, 1e-5 * self.k / self.m_per_rad)

    def stats(self):
        return {"steps": self.k}


@pytest.fixture(scope="module")
def plant():
    return Plant()


def test_applied_command_is_sent_command_shifted_by_exactly_the_delay(plant):
    for delay_ms in (0, 37, 50):
        ctrl = Ramp(plant.m_per_rad)
        log = run_loop(
            plant,
            ctrl,
            hold(np.zeros(4), 10),
            LoopParams(duration_s=0.2, command_delay_ms=delay_ms),
        )
        n = len(log.t_s)
        # every sent command comes into force exactly delay_ms after it was sent
        changes = log.applied_change_step[1:]  # the first entry is the initial hold command
        sent_steps = np.arange(len(changes)) * 10
        np.testing.assert_array_equal(changes, sent_steps + delay_ms)
        np.testing.assert_array_equal(
            log.applied_change_value_rad[1:], log.command_sent_rad[: len(changes)]
        )
        if delay_ms % 10 == 0:
            d = delay_ms // 10
            np.testing.assert_array_equal(
                log.command_applied_rad[d:], log.command_sent_rad[: n - d]
            )
            np.testing.assert_array_equal(log.command_applied_rad[:d], np.zeros((d, 4)))
        assert ctrl.resets == 1
        assert log.stats == {"steps": n}


def test_bad_commands_stop_the_run_and_keep_the_samples(plant):
    ctrl = Ramp(plant.m_per_rad, nan_at=7)
    with pytest.raises(LoopError, match="non-finite command at t = 0.070") as info:
        run_loop(plant, ctrl, hold(np.zeros(4), 10), LoopParams(duration_s=0.5))
    log = info.value.log
    assert len(log.t_s) == 8 and not log.completed
    assert np.all(np.isfinite(log.command_sent_rad[:7]))


class Raises(Ramp):
    """A controller that fails at its 6th step."""

    def step(self, measurement, reference_m):
        if self.k == 5:
            raise ZeroDivisionError("simulated controller bug")
        return super().step(measurement, reference_m)


def test_a_failing_controller_ends_the_case_with_its_log(plant):
    with pytest.raises(LoopError, match="failed at t = 0.050 s: ZeroDivisionError") as info:
        run_loop(plant, Raises(plant.m_per_rad), hold(np.zeros(4), 10), LoopParams(duration_s=0.5))
    assert isinstance(info.value, RunError)
    log = info.value.log
    assert len(log.t_s) == 6 and not log.completed
    np.testing.assert_allclose(log.command_sent_rad[4], 5e-5 / plant.m_per_rad)
    assert np.isnan(log.command_sent_rad[5]).all()


class Absurd(Ramp):
    def step(self, measurement, reference_m):
        super().step(measurement, reference_m)
        return np.array([0.0, 1e12 if self.k == 3 else 0.0, 0.0, 0.0])


def test_an_absurd_command_is_refused_naming_value_and_limit(plant):
    limit = 10 * np.max(np.abs(plant.u_limits_rad()))
    with pytest.raises(LoopError, match=rf"1e\+12 rad on axis 1 .*{limit:.6g} rad") as info:
        run_loop(plant, Absurd(plant.m_per_rad), hold(np.zeros(4), 10), LoopParams(duration_s=0.5))
    assert len(info.value.log.t_s) == 3


class Flaky:
    """Wraps a plant; its encoders read NaN on axis 1 at the control instants listed."""

    def __init__(self, plant, bad_instants):
        self._plant, self._bad, self._calls = plant, set(bad_instants), 0

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def sample(self):
        y, blocks, tip = self._plant.sample()
        self._calls += 1
        if self._calls - 1 in self._bad:
            y = y.copy()
            y[1] = np.nan
        return y, blocks, tip


def test_nan_measurements_hold_the_last_good_reading_and_are_counted(plant):
    ref = hold(np.array([0.0, 0.002, 0.0, 0.0]), 10)
    log = run_loop(Flaky(plant, {3, 4, 20}), Ramp(plant.m_per_rad), ref, LoopParams(duration_s=0.3))
    assert log.completed and log.stats["bad_measurements"] == 3
    np.testing.assert_array_equal(log.measured_m[3, 1], log.measured_m[2, 1])
    np.testing.assert_array_equal(log.measured_m[4, 1], log.measured_m[2, 1])
    assert np.isfinite(log.measured_m).all()


def test_a_sensor_that_stays_broken_ends_the_case(plant):
    bad = range(5, 100)
    with pytest.raises(LoopError, match=f"{MAX_BAD_MEASUREMENTS + 1} non-finite readings"):
        run_loop(
            Flaky(plant, bad), Ramp(plant.m_per_rad), hold(np.zeros(4), 10), LoopParams(0.01, 0.5)
        )


def test_an_unstable_plant_ends_the_case_without_a_log_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    unstable = Plant(
        PlantParams(drive_limits=False, servo_kp_n_m_per_rad=1e9, servo_torque_limit_n_m=1e9)
    )
    with pytest.raises(LoopError, match="unstable.*mjWARN_BAD") as info:
        run_loop(
            unstable, Ramp(unstable.m_per_rad), hold(np.zeros(4), 10), LoopParams(duration_s=1.0)
        )
    assert not info.value.log.completed
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"command_delay_ms": -1}, r"command_delay_ms = -1 is outside 0\.\.1000 ms"),
        ({"command_delay_ms": 1001}, r"command_delay_ms = 1001 is outside 0\.\.1000 ms"),
        ({"command_delay_ms": float("nan")}, "command_delay_ms = nan is not finite"),
    ],
)
def test_bad_loop_params(kwargs, words):
    with pytest.raises(ValueError, match=words):
        LoopParams(**kwargs)


def test_sub_millisecond_delay_is_refused(plant):
    with pytest.raises(ValueError, match="whole number of physics steps"):
        run_loop(
            plant,
            Ramp(plant.m_per_rad),
            hold(np.zeros(4), 3),
            LoopParams(duration_s=0.05, command_delay_ms=2.5),
        )


def test_measurement_delay_shifts_what_the_controller_sees(plant):
    ctx = ControlContext(
        ts_s=0.01,
        geometry=Geometry(),
        m_per_rad=plant.m_per_rad,
        u_min_rad=plant.u_limits_rad()[0],
        u_max_rad=plant.u_limits_rad()[1],
    )
    t = sample_times(1.0, 0.01)
    ref = paper_sines(t)
    log0 = run_loop(plant, make_open_loop(ctx), ref, LoopParams(duration_s=1.0))
    log30 = run_loop(
        plant, make_open_loop(ctx), ref, LoopParams(duration_s=1.0, measurement_delay_ms=30)
    )
    # the open loop ignores measurements, so the physics is the same and only the view shifts
    np.testing.assert_allclose(log30.blocks_m, log0.blocks_m, atol=1e-12)
    np.testing.assert_allclose(log30.measured_m[3:], log0.measured_m[:-3], atol=1e-12)


def test_runs_are_deterministic_for_a_seed():
    def once(seed):
        plant = Plant(sensors=SensorParams(encoder_noise_m=5e-6), seed=seed)
        ctx = ControlContext(ts_s=0.01, geometry=Geometry(), m_per_rad=plant.m_per_rad)
        t = sample_times(0.5, 0.01)
        return run_loop(
            plant,
            make_open_loop(ctx),
            paper_sines(t),
            LoopParams(duration_s=0.5, measurement_jitter_ms=4, seed=seed),
        )

    a, b, c = once(3), once(3), once(4)
    np.testing.assert_array_equal(a.measured_m, b.measured_m)
    assert not np.array_equal(a.measured_m, c.measured_m)


def test_log_shapes_observer_and_npz(plant, tmp_path):
    calls = []
    log = run_loop(
        plant,
        Ramp(plant.m_per_rad),
        hold(np.zeros(4), 5),
        LoopParams(duration_s=0.1),
        observer=lambda p, k, t: calls.append(k),
    )
    assert len(log.t_s) == 11 and log.tip_m.shape == (11, 3)
    assert calls == list(range(11))
    path = log.save_npz(tmp_path / "run.npz")
    with np.load(path) as z:
        np.testing.assert_array_equal(z["command_sent_rad"], log.command_sent_rad)


def test_open_loop_clips_to_travel():
    ctx = ControlContext(
        ts_s=0.01,
        geometry=Geometry(),
        m_per_rad=1e-3,
        u_min_rad=np.full(4, -5.0),
        u_max_rad=np.full(4, 5.0),
    )
    ctrl = make_open_loop(ctx)
    u = ctrl.step(Measurement(0.0, np.zeros(4)), np.array([[0.01, -0.01, 0.002, 0.0]]))
    np.testing.assert_allclose(u, [5.0, -5.0, 2.0, 0.0])
    with pytest.raises(ValueError, match="unknown key .gain."):
        make_open_loop(ctx, gain=2)


class Recorder:
    """Holds the reference and records what it is given."""

    name = "recorder"
    preview_steps = 1

    def __init__(self, m_per_rad):
        self.m_per_rad = m_per_rad
        self.seen = []

    def reset(self, measurement, u0_rad):
        self.seen = []

    def step(self, measurement, reference_m):
        self.seen.append(measurement)
        return reference_m[0] / self.m_per_rad

    def stats(self):
        return {}


def test_ct_images_arrive_at_their_rate_with_their_delay(plant):
    from needlebot.loop import ImagingParams

    ctrl = Recorder(plant.m_per_rad)
    imaging = ImagingParams(enabled=True, period_s=0.1, noise_m=0.0, delay_s=0.03)
    log = run_loop(plant, ctrl, hold(np.zeros(4), 5), LoopParams(duration_s=0.5, imaging=imaging))
    times = [m.time_s for m in ctrl.seen if m.tip_m is not None]
    np.testing.assert_allclose(times, [0.03, 0.13, 0.23, 0.33, 0.43])
    first = next(m for m in ctrl.seen if m.tip_m is not None)
    np.testing.assert_allclose(first.tip_m, log.tip_m[0], atol=1e-12)  # captured at t = 0


def test_lead_in_runs_before_t0_and_is_not_logged(plant):
    ctrl = Ramp(plant.m_per_rad)
    log = run_loop(plant, ctrl, hold(np.zeros(4), 5), LoopParams(duration_s=0.1, lead_in_s=0.05))
    assert len(log.t_s) == 11 and log.t_s[0] == 0.0
    assert ctrl.k == 16  # 5 lead-in steps + 11 logged
    # with no delay, the command in force at t = 0 is the 6th one, sent at t = 0
    np.testing.assert_allclose(log.command_applied_rad[0], np.full(4, 1e-5 * 6 / plant.m_per_rad))
    assert log.applied_change_step[0] == 0
