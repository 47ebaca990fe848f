"""The MuJoCo plant agrees with the kinematics and has the physics that SPEC section 2 asks for."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from needlebot.kinematics import Geometry
from needlebot.plant import MODEL_PATH, Plant, PlantParams, SensorParams

#: The XML's plant: no drive limits, no tissue force (these tests check the base model).
IDEAL = PlantParams(drive_limits=False)

#: Block position tolerance at an end stop, pushed at the full torque limit (m).
STOP_TOL_M = 10e-6


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant(IDEAL)


def move(p: Plant, q_target: np.ndarray, duration_s: float) -> None:
    p.set_command(np.asarray(q_target) / p.m_per_rad)
    p.step(int(round(duration_s / p.timestep_s)))


def test_tip_matches_kinematics_at_rest_in_random_poses(plant: Plant) -> None:
    g = plant.geometry
    rng = np.random.default_rng(7)
    errors = []
    for _ in range(24):
        q0, q1 = rng.uniform(-1, 1, (2, 4)) * g.q_max * 0.95
        plant.reset(q0)
        move(plant, q1, 0.4)  # move to a new pose and settle there
        q_sim = plant.blocks_m()
        assert np.max(np.abs(q_sim - q1)) < 50e-6  # it did get there (friction deadband ~19 um)
        errors.append(np.linalg.norm(plant.tip_m() - g.forward(q_sim)))
    assert max(errors) < 1e-5  # 0.01 mm


def test_lead_screw_moves_carriage_lead_over_2pi_per_radian(plant: Plant) -> None:
    plant.reset()
    move(plant, np.array([6e-3, -4e-3, 9e-3, -12e-3]), 0.3)
    ratio_error = plant.blocks_m() - plant.m_per_rad * plant.motor_angles_rad()
    assert np.max(np.abs(ratio_error)) < 1e-6
    assert np.max(np.abs(plant.blocks_m())) > 5e-3  # it moved


def test_friction_breakaway(plant: Plant) -> None:
    p = plant.params
    breakaway_rad = p.screw_friction_n * p.m_per_rad / p.servo_kp_n_m_per_rad
    plant.reset()
    plant.set_command(np.full(4, 0.5 * breakaway_rad))
    plant.step(500)
    assert np.max(np.abs(plant.blocks_m())) < 0.1e-6
    plant.reset()
    plant.set_command(np.full(4, 2.0 * breakaway_rad))
    plant.step(500)
    assert np.min(plant.blocks_m()) > 0.5 * breakaway_rad * p.m_per_rad


def test_end_stops_hold_at_full_torque(plant: Plant) -> None:
    travel = plant.geometry.q_max
    plant.reset()
    plant.set_command(np.array([1.5, -1.5, 1.5, -1.5]) * travel / plant.m_per_rad)
    plant.step(1500)
    q = plant.blocks_m()
    assert np.allclose(np.abs(q), travel, atol=STOP_TOL_M)
    torque = plant.params.servo_torque_limit_n_m
    assert np.allclose(np.abs(plant.motor_torques_n_m()), torque)  # pushing as hard as it can


def test_linkage_holds_during_a_slow_move(plant: Plant) -> None:
    g = plant.geometry
    plant.reset()
    speed = np.array([1.0, -0.8, -1.0, 0.6]) * 1e-2  # m/s
    ts = 0.01
    worst = 0.0
    for k in range(150):
        plant.set_command(speed * k * ts / plant.m_per_rad)
        plant.step(10)
        worst = max(worst, np.linalg.norm(plant.tip_m() - g.forward(plant.blocks_m())))
    assert np.max(np.abs(plant.blocks_m())) > 1e-2
    assert worst < 5e-5  # 0.05 mm


def test_parameter_overrides_take_effect() -> None:
    params = PlantParams(
        drive_limits=False, lead_m=0.004, block_a_mass_kg=0.2, screw_friction_n=1.5
    )
    geometry = Geometry(d=0.04, h=0.06, travel_a=0.015)
    p = Plant(params=params, geometry=geometry)
    m = p.model
    assert p.m_per_rad == pytest.approx(0.004 / (2 * np.pi))
    assert m.body("block_a").mass[0] == pytest.approx(0.2)
    assert m.dof_frictionloss[m.joint("slide_x_a").dofadr[0]] == pytest.approx(1.5)
    assert m.jnt_range[m.joint("slide_y_a").id][1] == pytest.approx(0.015)
    u_min, u_max = p.u_limits_rad()
    assert u_max[0] == pytest.approx(0.015 / p.m_per_rad)
    assert np.allclose(u_min, -u_max)
    p.reset(np.array([0.01, -0.005, -0.01, 0.008]))
    move(p, np.array([-0.01, 0.01, 0.005, -0.004]), 0.4)
    assert np.max(np.abs(p.blocks_m() - p.m_per_rad * p.motor_angles_rad())) < 1e-6
    assert np.linalg.norm(p.tip_m() - geometry.forward(p.blocks_m())) < 1e-5
    slow = Plant(
        params=PlantParams(
            drive_limits=False, servo_kp_n_m_per_rad=0.004, servo_kv_n_m_s_per_rad=9e-5
        )
    )
    fast = Plant(IDEAL)
    for q in (slow, fast):
        q.set_command(np.full(4, 1e-3 / q.m_per_rad))
        q.step(20)
    assert slow.blocks_m()[0] < 0.7 * fast.blocks_m()[0]  # a softer servo is slower


def test_xml_holds_the_documented_defaults(plant: Plant) -> None:
    raw = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    m = plant.model
    for name in (
        "dof_armature",
        "dof_damping",
        "dof_frictionloss",
        "jnt_range",
        "body_mass",
        "eq_data",
        "eq_solref",
        "eq_solimp",
        "actuator_gainprm",
        "actuator_biasprm",
        "actuator_dynprm",
        "actuator_forcerange",
        "site_pos",
        "body_pos",
        "jnt_solref",
        "jnt_solimp",
        "dof_solref",
        "dof_solimp",
    ):
        assert np.allclose(getattr(raw, name), getattr(m, name)), name
    assert raw.opt.timestep == m.opt.timestep
    assert raw.opt.integrator == m.opt.integrator
    assert plant.timestep_s == pytest.approx(1e-3)


def test_reset_is_at_rest_and_consistent(plant: Plant) -> None:
    q = np.array([0.012, -0.018, -0.007, 0.015])
    plant.reset(q)
    assert plant.time_s == 0.0
    assert np.allclose(plant.blocks_m(), q)
    assert np.allclose(plant.motor_angles_rad(), q / plant.m_per_rad)
    assert np.allclose(plant.data.ctrl, q / plant.m_per_rad)
    assert np.allclose(plant.data.act, q / plant.m_per_rad)
    plant.step(300)
    assert plant.time_s == pytest.approx(0.3)
    assert np.max(np.abs(plant.blocks_m() - q)) < 0.1e-6
    assert np.linalg.norm(plant.tip_m() - plant.geometry.forward(q)) < 1e-7


def test_encoders_quantised_and_seeded_noise() -> None:
    q = np.array([1.23456e-3, -2.5e-6, 7.7777e-3, 0.0])
    quiet = Plant(IDEAL, sensors=SensorParams(encoder_resolution_m=1e-6))
    quiet.reset(q)
    y = quiet.encoders_m()
    assert np.allclose(y / 1e-6, np.round(y / 1e-6))
    assert np.max(np.abs(y - q)) <= 0.5e-6 + 1e-15
    noisy = [
        Plant(IDEAL, sensors=SensorParams(encoder_resolution_m=0.0, encoder_noise_m=1e-5), seed=s)
        for s in (3, 3, 4)
    ]
    readings = []
    for p in noisy:
        p.reset(q)
        readings.append(np.array([p.encoders_m() for _ in range(200)]))
    assert np.array_equal(readings[0], readings[1])
    assert not np.array_equal(readings[0], readings[2])
    assert np.std(readings[0] - q) == pytest.approx(1e-5, rel=0.2)


def test_encoder_noise_is_one_normal_draw_per_reading_across_blocks() -> None:
    """The noise drawn in blocks is the sequence of one normal(0, std, 4) draw per reading,
    past a block's end, whether read by encoders_m or sample, at any std."""
    q = np.array([0.001, 0.002, -0.001, 0.0])
    sensors = SensorParams(encoder_resolution_m=0.0, encoder_noise_m=2e-6)
    plant = Plant(IDEAL, sensors=sensors, seed=11)
    plant.reset(q)
    got = [plant.encoders_m() if i % 2 else plant.sample()[0] for i in range(600)]
    plant.sensors = SensorParams(encoder_resolution_m=0.0, encoder_noise_m=5e-6)
    got.append(plant.encoders_m())
    rng = np.random.default_rng(11)
    want = [q + rng.normal(0.0, 2e-6, 4) for _ in range(600)] + [q + rng.normal(0.0, 5e-6, 4)]
    np.testing.assert_array_equal(np.array(got), np.array(want))


def test_set_checked_command_sets_what_set_command_sets(plant: Plant) -> None:
    beta = np.array([0.5, -0.25, 1.0, -2.0])
    plant.set_checked_command(beta)
    np.testing.assert_array_equal(plant.data.ctrl[plant._act], beta)
    plant.set_command(-beta)
    np.testing.assert_array_equal(plant.data.ctrl[plant._act], -beta)


def test_sample_encodes_in_floats_what_numpy_encodes_to_the_bit() -> None:
    """sample()'s plain-float quantisation is encoders_m()'s numpy one, byte for byte: the
    signed zeros of readings within half a resolution of 0, and a non-finite block."""
    q = np.array([0.0, 2e-7, -2e-7, 0.003])  # noise of 1e-7 about 0: readings +-0.0 and +-1e-6
    sensors = SensorParams(encoder_resolution_m=1e-6, encoder_noise_m=3e-7)
    a, b = Plant(IDEAL, sensors=sensors, seed=5), Plant(IDEAL, sensors=sensors, seed=5)
    for p in (a, b):
        p.reset(q)
    got = [a.sample()[0] for _ in range(300)]
    want = [b.encoders_m() for _ in range(300)]
    assert np.array(got).tobytes() == np.array(want).tobytes()
    assert {math.copysign(1.0, v) for v in np.array(got).ravel() if v == 0} == {-1.0, 1.0}
    for p in (a, b):
        p.data.qpos[p._slide_q[1]] = np.nan
    enc = a.sample()[0]
    assert enc.tobytes() == b.encoders_m().tobytes() and np.isnan(enc[1])


def test_sample_reads_what_the_single_readings_read() -> None:
    """One sample() per control instant: the same encoder draws, blocks and tip."""
    q = np.array([0.004, -0.003, 0.002, 0.001])
    sensors = SensorParams(encoder_resolution_m=1e-6, encoder_noise_m=5e-6)
    a, b = Plant(IDEAL, sensors=sensors, seed=7), Plant(IDEAL, sensors=sensors, seed=7)
    for p in (a, b):
        p.reset(q)
        p.set_command(q / p.m_per_rad + 0.5)
    for _ in range(5):
        enc, blocks, tip = a.sample()
        np.testing.assert_array_equal(enc, b.encoders_m())
        np.testing.assert_array_equal(blocks, b.blocks_m())
        np.testing.assert_array_equal(tip, b.tip_m())
        a.step(10)
        b.step(10)
    assert not np.array_equal(blocks, q)  # it moved: the comparison is not of a resting plant


def test_instability_is_reported_by_name() -> None:
    p = Plant(PlantParams(drive_limits=False, servo_kp_n_m_per_rad=1e9, servo_torque_limit_n_m=1e9))
    assert p.instability() is None
    p.set_command(np.full(4, 3.0))
    p.step(200)
    assert p.instability() is not None and "mjWARN_BADQACC" in p.instability()
    p.reset()
    assert p.instability() is None


def test_bad_input_raises(plant: Plant) -> None:
    with pytest.raises(ValueError, match="shape"):
        plant.set_command(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        plant.set_command(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="travel"):
        plant.reset(np.array([0.0, 0.0, 0.025, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        plant.reset(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        plant.reset(np.array([np.inf, 0, 0, 0]))
    with pytest.raises(ValueError, match="positive integer"):
        plant.step(0)
    with pytest.raises(ValueError, match="lead_m"):
        PlantParams(lead_m=-1.0)
    with pytest.raises(ValueError, match="integrator"):
        PlantParams(integrator="leapfrog")
    with pytest.raises(ValueError, match="constraint_timeconst_s"):
        PlantParams(timestep_s=0.002)
    with pytest.raises(ValueError, match="unstable"):
        PlantParams(rotor_inertia_kg_m2=1e-8)
    with pytest.raises(ValueError, match="encoder_noise_m"):
        SensorParams(encoder_noise_m=-1.0)
