"""Real drive limits of each axis, written into the MuJoCo spec: speed limit, backlash, screw
efficiency (self-locking). Used by :mod:`needlebot.plant` when ``PlantParams.drive_limits``.

- **Torque-speed curve.** The available motor torque falls linearly from the driver's torque limit
  tau_max at rest to zero at the no-load speed w0 (the back-EMF line of a voltage-limited drive):
  tau in [-tau_max - c w, tau_max - c w] with c = tau_max / w0, and the total clipped to
  +-tau_max (the driver's current limit also bounds braking). Built from MuJoCo parts: a second
  actuator per rotor giving -c w, the servo's velocity gain lowered by c so that the unsaturated
  servo is unchanged (kp e - kv w), and the rotor joint's ``actuatorfrcrange`` = +-tau_max.
- **Backlash.** The screw equality drives a light nut (its own slide, same axis as the carriage);
  the carriage follows the nut through a fixed tendon ``slide - nut`` limited to
  [-b/2, b/2]: a spring-free gap of width b.
- **Screw efficiency.** Driving a screw of efficiency eta against an axial load F costs the
  motor F (1/eta - 1) of extra force at the nut. It is modelled as a constant Coulomb friction
  F_d (1/eta - 1) on the nut, F_d being the design axial load; the load-proportional friction of a
  real screw is thus exact at F_d. With eta < 0.5 that friction exceeds F_d: the screw holds the
  design load with the motor off (self-locking, not backdrivable); with eta >= 0.5 it does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.kinematics import AXIS_NAMES

#: Largest explicit-Euler damping ratio c * dt / J accepted for the back-EMF term (stable < 2).
_MAX_EXPLICIT_DAMPING = 1.5


@dataclass(frozen=True)
class DriveParams:
    """Drive limits of every axis (the same for all four). See ``docs/plant.md`` for sources.

    Attributes:
        motor_no_load_speed_rpm: motor speed (rpm) at which the available torque reaches zero
            (the torque-speed line through the driver's torque limit at rest), 10..100000.
        backlash_m: dead band between the screw nut and the carriage (m), 0..1e-3; 0 couples
            the screw to the carriage directly.
        screw_efficiency: forward efficiency of the screw, 0.01..1; below 0.5 the screw is
            self-locking. The default is a precision ball screw's (backdrivable); a trapezoidal
            (acme) lead screw of this lead, self-locking, is about 0.35.
        screw_design_load_n: axial load (N) at which the efficiency friction is exact, >= 0.
        nut_mass_kg: mass of the nut body used when ``backlash_m`` > 0 (kg), > 0.
        usable_speed_fraction: fraction of the no-load speed that controllers are told they
            may command (``ControlContext.max_motor_speed_rad_s``): the rest is the torque left
            to accelerate and to overcome friction, 0.05..1.
    """

    motor_no_load_speed_rpm: float = field(default=3000.0, metadata=bounds(10.0, 1e5, "rpm"))
    backlash_m: float = field(default=5e-6, metadata=bounds(0.0, 1e-3, "m"))
    screw_efficiency: float = field(default=0.9, metadata=bounds(0.01, 1.0))
    screw_design_load_n: float = field(default=5.0, metadata=bounds(0.0, 1e4, "N"))
    nut_mass_kg: float = field(default=0.005, metadata=bounds(1e-6, 10.0, "kg"))
    usable_speed_fraction: float = field(default=0.8, metadata=bounds(0.05, 1.0))

    def __post_init__(self) -> None:
        check_fields(self, "drive")

    @property
    def no_load_speed_rad_s(self) -> float:
        """The no-load motor speed w0 (rad/s)."""
        return self.motor_no_load_speed_rpm * 2.0 * math.pi / 60.0

    @property
    def usable_speed_rad_s(self) -> float:
        """The motor speed controllers may command, ``usable_speed_fraction`` w0 (rad/s)."""
        return self.usable_speed_fraction * self.no_load_speed_rad_s

    @property
    def screw_friction_n(self) -> float:
        """Efficiency friction at the nut, F_d (1/eta - 1) (N)."""
        return self.screw_design_load_n * (1.0 / self.screw_efficiency - 1.0)

    @property
    def self_locking(self) -> bool:
        """Whether the screw holds its design load with the motor off (eta < 0.5)."""
        return self.screw_efficiency < 0.5

    def emf_damping_n_m_s(self, torque_limit_n_m: float) -> float:
        """Slope c = tau_max / w0 of the torque-speed line (N m s/rad)."""
        return torque_limit_n_m / self.no_load_speed_rad_s

    def check_stable(
        self, torque_limit_n_m: float, timestep_s: float, inertia_kg_m2: float
    ) -> None:
        """Refuse a back-EMF slope the explicit integrator cannot carry (c dt / J too large).

        Raises:
            UserError: naming motor_no_load_speed_rpm and the lowest speed accepted.
        """
        ratio = self.emf_damping_n_m_s(torque_limit_n_m) * timestep_s / inertia_kg_m2
        if ratio > _MAX_EXPLICIT_DAMPING:
            lowest = torque_limit_n_m * timestep_s / (_MAX_EXPLICIT_DAMPING * inertia_kg_m2)
            raise UserError(
                f"drive.motor_no_load_speed_rpm = {self.motor_no_load_speed_rpm:g} rpm makes the "
                f"back-EMF damping c * dt / J = {ratio:.2f} > {_MAX_EXPLICIT_DAMPING}; use at "
                f"least {lowest * 60 / (2 * math.pi):.0f} rpm, a larger rotor inertia or a "
                f"smaller timestep"
            )


def apply_drive_limits(
    spec: mujoco.MjSpec,
    drive: DriveParams,
    *,
    torque_limit_n_m: float,
    solref: list[float],
    friction_solimp: list[float],
    stop_solimp: list[float],
) -> None:
    """Add the torque-speed curve, the backlash nut and the efficiency friction to ``spec``.

    ``spec`` must be the robot's spec with its parameters written (``plant.build_spec``):
    ``torque_limit_n_m`` is the servo's, ``solref`` and the solimps those of the screws, friction
    and end stops (MuJoCo's 2- and 5-number forms). The compiled model needs
    :func:`finish_drive_limits` too.
    """
    c = drive.emf_damping_n_m_s(torque_limit_n_m)
    for axis in AXIS_NAMES:
        rotor = spec.joint(f"rotor_{axis}")
        rotor.actfrclimited = True
        rotor.actfrcrange = [-torque_limit_n_m, torque_limit_n_m]
        emf = spec.add_actuator()
        emf.name = f"emf_{axis}"
        emf.target = f"rotor_{axis}"
        emf.trntype = mujoco.mjtTrn.mjTRN_JOINT
        emf.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        emf.gainprm = np.zeros(len(emf.gainprm))
        emf.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        emf_bias = np.zeros(len(emf.biasprm))
        emf_bias[2] = -c
        emf.biasprm = emf_bias

        slide = spec.joint(f"slide_{axis}")
        screw_joint = slide
        if drive.backlash_m > 0:
            screw_joint = _add_nut(spec, axis, slide, drive, solref, stop_solimp)
        screw_joint.frictionloss = float(screw_joint.frictionloss) + drive.screw_friction_n
        screw_joint.solref_friction = solref
        screw_joint.solimp_friction = friction_solimp


def _add_nut(
    spec: mujoco.MjSpec,
    axis: str,
    slide: mujoco.MjsJoint,
    drive: DriveParams,
    solref: list[float],
    stop_solimp: list[float],
) -> mujoco.MjsJoint:
    """A nut body beside the carriage on the same axis, driven by the screw; the carriage
    follows it through a gap tendon of width ``backlash_m``. Returns the nut's joint."""
    carriage = spec.body(slide.parent.name)
    nut_body = spec.body(carriage.parent.name).add_body()
    nut_body.name = f"nut_{axis}"
    nut_body.pos = carriage.pos
    nut_body.quat = carriage.quat
    nut_body.mass = drive.nut_mass_kg
    nut_body.inertia = [1e-9, 1e-9, 1e-9]
    nut_body.explicitinertial = True
    nut = nut_body.add_joint()
    nut.name = f"nut_{axis}"
    nut.type = mujoco.mjtJoint.mjJNT_SLIDE
    nut.axis = slide.axis
    spec.equality(f"screw_{axis}").name2 = nut.name
    gap = spec.add_tendon()
    gap.name = f"gap_{axis}"
    gap.limited = True
    gap.range = [-drive.backlash_m / 2, drive.backlash_m / 2]
    gap.solref_limit = solref
    gap.solimp_limit = stop_solimp
    gap.wrap_joint(slide.name, 1.0)
    gap.wrap_joint(nut.name, -1.0)
    return nut


def finish_drive_limits(
    model: mujoco.MjModel,
    drive: DriveParams,
    *,
    torque_limit_n_m: float,
    servo_kv_n_m_s_per_rad: float,
    reflected_mass_kg: float,
) -> None:
    """The compiled model's part of :func:`apply_drive_limits`.

    The servo's velocity gain becomes kv - c, so that servo plus back-EMF actuator equal the
    plain servo below the torque limit. It is written into the compiled model because kv - c is
    negative, which the compiler would read as a damping ratio (a positive ``biasprm[2]``).
    Each nut slide (and its gap tendon) gets the inverse weight it has through the screw, the
    rotor's reflected inertia ``reflected_mass_kg`` (kg) included, as the plant does for slides.
    """
    c = drive.emf_damping_n_m_s(torque_limit_n_m)
    for axis in AXIS_NAMES:
        model.actuator_biasprm[model.actuator(f"motor_{axis}").id, 2] = c - servo_kv_n_m_s_per_rad
    if drive.backlash_m == 0:
        return
    for axis in AXIS_NAMES:
        nut = model.joint(f"nut_{axis}")
        dof = nut.dofadr[0]
        own = 1.0 / model.dof_invweight0[dof]
        model.dof_invweight0[dof] = 1.0 / (own + reflected_mass_kg)
        slide_dof = model.joint(f"slide_{axis}").dofadr[0]
        gap = model.tendon(f"gap_{axis}").id
        model.tendon_invweight0[gap] = model.dof_invweight0[dof] + model.dof_invweight0[slide_dof]


def nut_qpos_addresses(model: mujoco.MjModel) -> np.ndarray:
    """(4,) qpos addresses of the nut slides, or an empty array if there is no backlash nut."""
    try:
        return np.array([model.joint(f"nut_{a}").qposadr[0] for a in AXIS_NAMES])
    except KeyError:
        return np.zeros(0, dtype=int)
