"""Drive limits of the plant (PlantParams.drive_limits): speed cap, backlash, self-locking."""

import math

import mujoco
import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.plant import Plant, PlantParams
from needlebot.plant.drive import DriveParams


def _step_speeds(params: PlantParams, step_m: float = 0.015, n: int = 500) -> np.ndarray:
    """x_a block speed (m/s) at each ms of a step of the command from home."""
    plant = Plant(params)
    plant.set_command(np.array([step_m, 0, 0, 0]) / plant.m_per_rad)
    x = np.empty(n + 1)
    x[0] = plant.blocks_m()[0]
    for i in range(n):
        plant.step(1)
        x[i + 1] = plant.blocks_m()[0]
    return np.diff(x) / plant.timestep_s


def test_speed_limit_caps_the_carriage_near_the_no_load_speed():
    p = PlantParams()  # the limits are on by default
    assert p.drive_limits
    cap = p.drive.no_load_speed_rad_s * p.m_per_rad  # 3000 rpm * 2 mm = 100 mm/s
    v = _step_speeds(p)
    cruise = v[40:110]  # the 15 mm step cruises for ~150 ms
    assert np.all(cruise < cap)
    assert np.all(cruise > 0.95 * cap)  # friction and damping take a little of the torque
    # without the limit: a linear servo
    assert _step_speeds(PlantParams(drive_limits=False)).max() > 5 * cap


def test_unsaturated_servo_is_unchanged_by_the_back_emf_term():
    # a step small enough to stay below the torque limit: same response with and without the
    # torque-speed curve (the servo compensates the back-EMF below saturation)
    base = PlantParams(screw_friction_n=0.0, drive_limits=False)
    limited = PlantParams(
        screw_friction_n=0.0,
        drive_limits=True,
        drive=DriveParams(backlash_m=0.0, screw_efficiency=1.0),
    )
    a, b = _step_speeds(base, 1e-4, 100), _step_speeds(limited, 1e-4, 100)
    np.testing.assert_allclose(b, a, atol=1e-3 * np.abs(a).max())


def _lost_motion_m(backlash_m: float) -> float:
    """Rotor travel (in block metres) minus block travel between a slow forward and a slow
    backward sweep: the dead band seen on reversal."""
    p = PlantParams(drive_limits=True, drive=DriveParams(backlash_m=backlash_m))
    plant = Plant(p)
    k = plant.m_per_rad
    offsets = []
    for target in (2e-3, 0.0):  # forward to 2 mm, then back to 0, at 10 mm/s
        start = plant.blocks_m()[0] if offsets else 0.0
        for x in np.linspace(start, target, 200)[1:]:
            plant.set_command(np.array([x, 0, 0, 0]) / k)
            plant.step(1)
        plant.step(300)
        offsets.append(plant.motor_angles_rad()[0] * k - plant.blocks_m()[0])
    return offsets[0] - offsets[1]


@pytest.mark.parametrize("backlash_m", [DriveParams().backlash_m, 10e-6, 100e-6])
def test_backlash_gives_a_dead_band_of_the_set_width_on_reversal(backlash_m):
    assert _lost_motion_m(backlash_m) == pytest.approx(backlash_m, rel=0.05)


def test_no_backlash_no_dead_band():
    assert abs(_lost_motion_m(0.0)) < 0.5e-6


def _drift_under_load_m(efficiency: float, load_n: float) -> float:
    """Motor driver off, ``load_n`` on block a along y for 0.5 s: how far the block moves (m)."""
    p = PlantParams(drive_limits=True, drive=DriveParams(screw_efficiency=efficiency))
    plant = Plant(p)
    m, d = plant.model, plant.data
    m.actuator_gainprm[:, 0] = 0.0  # driver disabled: no servo, no back-EMF torque
    m.actuator_biasprm[:, :3] = 0.0
    d.xfrc_applied[m.body("block_a").id, 1] = load_n
    y0 = plant.blocks_m()[1]
    plant.step(500)
    return abs(plant.blocks_m()[1] - y0)


def test_self_locking_screw_holds_a_load_that_backdrives_an_efficient_one():
    p = PlantParams()
    drive = DriveParams(screw_efficiency=0.35)
    load = drive.screw_design_load_n  # the design load: held iff efficiency < 0.5
    assert drive.self_locking and not DriveParams(screw_efficiency=0.9).self_locking
    assert load > p.screw_friction_n
    # the self-locking nut holds; the carriage crosses only its half of the backlash gap
    assert _drift_under_load_m(0.35, load) < DriveParams().backlash_m / 2 + 0.5e-6
    assert _drift_under_load_m(0.9, load) > 1e-3


def test_self_locking_costs_the_motor_the_efficiency_friction():
    # the static torque left at the end of a move is at most the friction torque at the nut
    d = DriveParams(screw_efficiency=0.35)  # the trapezoidal option
    p = PlantParams(drive_limits=True, drive=d)
    plant = Plant(p)
    plant.set_command(np.array([1e-3, 0, 0, 0]) / plant.m_per_rad)
    plant.step(400)
    friction_torque = (p.screw_friction_n + d.screw_design_load_n * (1 / 0.35 - 1)) * p.m_per_rad
    torque = abs(plant.motor_torques_n_m()[0])
    assert 0.3 * friction_torque < torque <= friction_torque * 1.01


def test_model_structure_with_drive_limits():
    plant = Plant(PlantParams())  # the limits are on by default
    m = plant.model
    assert m.nu == 8 and m.ntendon == 4
    assert m.jnt_actfrclimited[m.joint("rotor_x_a").id]
    np.testing.assert_allclose(m.tendon_range[m.tendon("gap_y_b").id], [-2.5e-6, 2.5e-6])
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "nut_x_b") >= 0


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"backlash_m": -1e-6}, "backlash_m"),
        ({"backlash_m": 0.01}, "backlash_m"),
        ({"screw_efficiency": 0.0}, "screw_efficiency"),
        ({"screw_efficiency": 1.2}, "screw_efficiency"),
        ({"motor_no_load_speed_rpm": math.inf}, "motor_no_load_speed_rpm"),
    ],
)
def test_bad_drive_parameters_name_the_field(kwargs, field):
    with pytest.raises(UserError, match=field):
        DriveParams(**kwargs)


def test_a_speed_limit_the_integrator_cannot_carry_is_refused():
    with pytest.raises(UserError, match="motor_no_load_speed_rpm"):
        PlantParams(drive_limits=True, drive=DriveParams(motor_no_load_speed_rpm=500.0))


def test_default_screw_is_a_backdrivable_ball_screw_with_the_trapezoidal_option():
    d = DriveParams()
    assert not d.self_locking and d.screw_friction_n < 1.0  # eta 0.9: 0.56 N at 5 N
    assert DriveParams(screw_efficiency=0.35).self_locking


def test_controllers_are_told_the_drive_speed_limit():
    p = PlantParams()
    assert p.max_motor_speed_rad_s == pytest.approx(
        p.drive.usable_speed_fraction * p.drive.no_load_speed_rad_s
    )
    assert PlantParams(drive_limits=False).max_motor_speed_rad_s is None
