"""The robot's MuJoCo spec: the MJCF file (``models/needlebot.xml``) with every parameter of
:class:`~needlebot.plant.params.PlantParams` and the geometry written in before compiling."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from needlebot.core.resources import model_file
from needlebot.kinematics import Geometry
from needlebot.plant.drive import apply_drive_limits
from needlebot.plant.params import INTEGRATORS as _INTEGRATORS
from needlebot.plant.params import PlantParams

#: The robot's MJCF file (the checkout's models/, or the wheel's needlebot/_data/models/).
MODEL_PATH = model_file()
#: Axis names in the order used everywhere.
AXES: tuple[str, ...] = ("x_a", "y_a", "x_b", "y_b")
#: Needle shaft above block a's pivot, and the hub's length (visual only) (m).
_NEEDLE_ABOVE_A_M = 0.04
_HUB_LENGTH_M = 0.012
#: Length of the conical tip mesh (m); see needlebot.plant.meshes.MeshParams.tip_length.
_TIP_MESH_LENGTH_M = 0.005


def build_spec(
    params: PlantParams | None = None,
    geometry: Geometry | None = None,
    model_path: Path | str = MODEL_PATH,
) -> mujoco.MjSpec:
    """Load ``model_path`` as an :class:`mujoco.MjSpec` and write every parameter into it.

    ``None`` means the defaults, ``PlantParams()`` and ``Geometry()``.
    """
    spec = mujoco.MjSpec.from_file(str(model_path))
    p = params if params is not None else PlantParams()
    g = geometry if geometry is not None else Geometry()
    k = p.m_per_rad
    solref = [p.constraint_timeconst_s, 1.0]

    spec.option.timestep = p.timestep_s
    spec.option.integrator = _INTEGRATORS[p.integrator]
    spec.option.iterations = int(p.solver_iterations)
    spec.option.gravity = [0.0, 0.0, -p.gravity_m_s2]

    travel = {"x_a": g.travel_a, "y_a": g.travel_a, "x_b": g.travel_b, "y_b": g.travel_b}
    for axis in AXES:
        slide = spec.joint(f"slide_{axis}")
        slide.range = [-travel[axis], travel[axis]]
        slide.damping = [p.slide_damping_n_s_per_m, 0.0, 0.0]
        slide.frictionloss = p.screw_friction_n
        slide.solref_limit = solref
        slide.solimp_limit = _solimp(p.stop_solimp)
        slide.solref_friction = solref
        slide.solimp_friction = _solimp(p.friction_solimp)

        rotor = spec.joint(f"rotor_{axis}")
        rotor.armature = p.rotor_inertia_kg_m2
        rotor.damping = [p.rotor_damping_n_m_s_per_rad, 0.0, 0.0]
        spec.body(f"rotor_{axis}").mass = p.rotor_mass_kg

        screw = spec.equality(f"screw_{axis}")
        data = np.array(screw.data, dtype=float)
        data[:5] = [0.0, 1.0 / k, 0.0, 0.0, 0.0]  # polycoef: rotor = (2 pi / lead) * slide
        screw.data = data
        screw.solref = solref
        screw.solimp = _solimp(p.screw_solimp)

        motor = spec.actuator(f"motor_{axis}")
        kp, kv = p.servo_kp_n_m_per_rad, p.servo_kv_n_m_s_per_rad
        gain = np.array(motor.gainprm, dtype=float)
        gain[0] = kp
        bias = np.array(motor.biasprm, dtype=float)
        bias[:3] = [0.0, -kp, -kv]
        dyn = np.array(motor.dynprm, dtype=float)
        dyn[0] = p.servo_timeconst_s
        motor.gainprm, motor.biasprm, motor.dynprm = gain, bias, dyn
        motor.forcelimited = True
        motor.forcerange = [-p.servo_torque_limit_n_m, p.servo_torque_limit_n_m]

    socket = spec.equality("sleeve_socket")
    socket.solref = solref
    socket.solimp = _solimp(p.screw_solimp)

    for name in ("carriage_a", "carriage_b"):
        spec.body(name).mass = p.carriage_mass_kg
    spec.body("block_a").mass = p.block_a_mass_kg
    spec.body("block_b").mass = p.block_b_mass_kg
    spec.body("needle").mass = p.needle_mass_kg
    spec.body("gimbal_b").mass = p.gimbal_mass_kg
    spec.body("sleeve").mass = p.sleeve_mass_kg
    for name in ("gimbal_x", "gimbal_y", "sleeve_slide"):
        spec.joint(name).damping = [p.needle_joint_damping, 0.0, 0.0]

    # Geometry: block a's stack at z = d, the sleeve at d along the needle, the tip h below b.
    spec.body("base_a").pos = [0.0, 0.0, g.d]
    spec.body("sleeve").pos = [0.0, 0.0, g.d]
    spec.site("tip").pos = [0.0, 0.0, -g.h]
    top = g.d + _NEEDLE_ABOVE_A_M
    spec.geom("needle_shaft").fromto = [0, 0, -g.h + _TIP_MESH_LENGTH_M, 0, 0, top]
    spec.geom("needle_tip").pos = [0.0, 0.0, -g.h + _TIP_MESH_LENGTH_M / 2]
    spec.geom("needle_hub").fromto = [0, 0, top, 0, 0, top + _HUB_LENGTH_M]
    if p.drive_limits:
        apply_drive_limits(
            spec,
            p.drive,
            torque_limit_n_m=p.servo_torque_limit_n_m,
            solref=solref,
            friction_solimp=_solimp(p.friction_solimp),
            stop_solimp=_solimp(p.stop_solimp),
        )
    return spec


def _solimp(imp: tuple[float, float, float]) -> list[float]:
    """MuJoCo's 5-number solimp from (dmin, dmax, width), with the default midpoint and power."""
    return [float(imp[0]), float(imp[1]), float(imp[2]), 0.5, 2.0]


def reflect_slide_invweights(model: mujoco.MjModel, params: PlantParams) -> None:
    """Give each carriage slide the inverse weight it has through its lead screw.

    MuJoCo scales a constraint's regulariser (its softness) with the inverse weights
    ``dof_invweight0`` that the compiler computes from the mass matrix alone, ignoring the screw
    equality; a slide then looks like a 0.05-0.25 kg body instead of carrying the rotor's reflected
    inertia J (2 pi / lead)^2 (about 10 kg). With the true value, the friction below breakaway
    creeps ~100x less and the end stops are ~50x stiffer. Only the regularisers change.
    """
    k = params.m_per_rad
    reflected_mass = params.rotor_inertia_kg_m2 / k**2
    for axis in AXES:
        dof = model.joint(f"slide_{axis}").dofadr[0]
        own = 1.0 / model.dof_invweight0[dof]
        model.dof_invweight0[dof] = 1.0 / (own + reflected_mass)
