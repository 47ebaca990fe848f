"""The needle-tissue force: its profile, and the servo resisting it."""

import mujoco
import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry
from needlebot.plant import Plant, PlantParams
from needlebot.plant.drive import DriveParams
from needlebot.plant.tissue import TissueParams


def test_axial_profile_rises_to_puncture_then_drops_to_the_plateau():
    t = TissueParams(start_s=1.0, rise_s=0.5, axial_peak_n=2.0, axial_plateau_n=0.8)
    assert t.axial_n(0.99) == 0.0
    assert t.axial_n(1.25) == pytest.approx(1.0)
    assert t.axial_n(1.4999) == pytest.approx(2.0, rel=1e-3)
    assert t.axial_n(1.5) == pytest.approx(0.8)
    assert t.axial_n(5.0) == pytest.approx(0.8)


def _frictionless(tissue: TissueParams) -> PlantParams:
    return PlantParams(
        screw_friction_n=0.0,
        drive_limits=True,
        drive=DriveParams(backlash_m=0.0, screw_efficiency=1.0),
        tissue=tissue,
    )


def test_the_servo_resists_the_axial_force_through_the_linkage():
    q = np.array([-0.008, 0.004, 0.006, -0.003])  # a tilted needle
    tissue = TissueParams(
        start_s=0.0,
        rise_s=1e-3,
        axial_peak_n=5.0,
        axial_plateau_n=5.0,
        lateral_stiffness_n_per_m=0.0,
    )
    plant = Plant(_frictionless(tissue))
    plant.reset(q)
    plant.step(600)
    geometry = Geometry()
    needle_up = -geometry.direction(plant.blocks_m())  # from the tip towards the hub
    load_n = geometry.jacobian(plant.blocks_m()).T @ (5.0 * needle_up)  # force on each slide
    # at rest the servo torque balances the load through the screw (gravity is tiny here:
    # compare with the same pose without the tissue force)
    rest = Plant(_frictionless(TissueParams(axial_peak_n=0.0, axial_plateau_n=0.0)))
    rest.reset(q)
    rest.step(600)
    torque = plant.motor_torques_n_m() - rest.motor_torques_n_m()
    np.testing.assert_allclose(torque, -load_n * plant.m_per_rad, rtol=0.03, atol=1e-7)
    # and the tip gave way a little, along the force, by the servo's compliance
    moved = plant.tip_m() - rest.tip_m()
    assert 0 < moved @ needle_up < 50e-6


def test_lateral_force_is_a_capped_spring_about_the_entry_point():
    tissue = TissueParams(
        start_s=0.0,
        axial_peak_n=0.0,
        axial_plateau_n=0.0,
        lateral_stiffness_n_per_m=300.0,
        lateral_max_n=0.3,
    )
    plant = Plant(_frictionless(tissue))
    plant.step(1)
    force = plant._tissue.force_n(plant.data)
    assert np.linalg.norm(force) < 1e-9  # at the anchor
    plant.set_command(np.array([0.0, 0.0, 0.0005, 0.0]) / plant.m_per_rad)  # tip moves +x
    plant.step(300)
    force = plant._tissue.force_n(plant.data)
    assert np.linalg.norm(force) == pytest.approx(0.3, rel=1e-9)  # capped
    assert force[0] < -0.29  # resisting the tip's move
    assert plant.blocks_m()[2] < 0.0005  # and the servo gives way a little


def test_no_tissue_force_without_the_switch():
    plant = Plant(PlantParams(drive_limits=False))
    assert plant._tissue is None


@pytest.mark.parametrize("field", ["axial_peak_n", "rise_s", "lateral_max_n"])
def test_bad_tissue_parameters_name_the_field(field):
    with pytest.raises(UserError, match=field):
        TissueParams(**{field: -1.0})


def test_the_tissue_force_is_on_by_default_during_the_insertion():
    p = PlantParams()
    assert p.drive_limits and p.tissue.axial_plateau_n > 0
    plant = Plant(p)
    needle = plant.model.body("needle").id
    plant.step(int(round(0.5 * p.tissue.start_s / plant.timestep_s)))
    assert np.linalg.norm(plant.data.xfrc_applied[needle, :3]) == 0.0  # before the contact
    plant.step(int(round((0.5 * p.tissue.start_s + p.tissue.rise_s) / plant.timestep_s)))
    # just before the puncture: the axial force is at (about) its peak
    force = np.linalg.norm(plant.data.xfrc_applied[needle, :3])
    assert 0.8 * p.tissue.axial_peak_n < force < p.tissue.axial_peak_n + p.tissue.lateral_max_n


def _old_step(plant: Plant, n: int) -> None:
    """Plant.step as it was: the force recomputed (from start_s on) at every hold_steps from the
    call's first step, mj_step2 first (its stage 1 done by the call before), mj_step1 last."""
    m, d, tissue = plant.model, plant.data, plant._tissue
    left = n
    while left > 0:
        tissue.apply(d)
        chunk = min(left, tissue.hold_steps)
        rest = chunk
        if left == n:
            mujoco.mj_step2(m, d)
            rest -= 1
        if rest:
            mujoco.mj_step(m, d, nstep=rest)
        left -= chunk
    mujoco.mj_step1(m, d)


def test_the_chunked_step_is_the_old_one_to_the_bit_across_the_start():
    """The held force skipped before start_s and recomputed every hold from each call's first
    step: the same state bits as the step that asked the force at every hold, for a call of
    each length crossing the force's start at each of its steps."""
    tissue = TissueParams(start_s=0.0237, rise_s=0.01, lateral_stiffness_n_per_m=2000.0)
    params = PlantParams(drive_limits=True, tissue=tissue)
    a, b = Plant(params), Plant(params)
    q0 = np.array([0.001, -0.002, 0.0005, 0.001])
    u = a.u_limits_rad()[1] * 0.3
    for before in range(12, 25):  # the crossing call starts at step `before` (the force: 23.7)
        for n in range(1, 13):
            for p in (a, b):
                p.reset(q0)
                p.set_command(u)
            for steps in (before, n, 6):
                a.step(steps)
                _old_step(b, steps)
            assert a.data.qpos.tobytes() == b.data.qpos.tobytes(), (before, n)
    assert np.abs(a.data.xfrc_applied).max() > 0  # the force did act


def test_the_written_wrench_is_the_force_and_its_moment_about_the_centre_of_mass():
    tissue = TissueParams(start_s=0.0, rise_s=1e-3, lateral_stiffness_n_per_m=2000.0)
    plant = Plant(PlantParams(drive_limits=True, tissue=tissue))
    plant.set_command(plant.motor_angles_rad() + 2.0)
    plant.step(40)
    d, t = plant.data, plant._tissue
    t.apply(d)
    force = t.force_n(d)
    needle = plant.model.body("needle").id
    r = d.site_xpos[plant.model.site("tip").id] - d.xipos[needle]
    wrench = d.xfrc_applied[needle]
    np.testing.assert_array_equal(wrench[:3], force)
    np.testing.assert_allclose(wrench[3:], np.cross(r, force), rtol=1e-12, atol=1e-15)
    assert np.linalg.norm(force) > 0.1
