"""The plant's parameters: :class:`PlantParams` (physics, drives, tissue) and
:class:`SensorParams` (encoders), SI units; what each sets in the MuJoCo model is in
``docs/plant.md``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import mujoco

from needlebot.core.errors import UserError
from needlebot.plant.drive import DriveParams
from needlebot.plant.tissue import TissueParams

#: MuJoCo integrators by name.
INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
}


@dataclass(frozen=True)
class PlantParams:
    """Physical and numerical parameters of the plant (SI). Defaults are those of the XML.

    The same value applies to all four axes. See ``docs/plant.md`` for the MuJoCo attribute each
    field sets.

    Attributes:
        lead_m: lead-screw lead, carriage travel per motor revolution (m/rev).
        rotor_inertia_kg_m2: motor rotor + screw inertia about the screw axis (kg m^2), the
            rotor joint's armature.
        rotor_mass_kg: mass of each rotor + screw body (kg); the y-rotors ride on the x-carriages.
        rotor_damping_n_m_s_per_rad: viscous damping of the motor bearings (N m s/rad).
        carriage_mass_kg: each x-carriage (the bridge that carries the y-slide and y-motor) (kg).
        block_a_mass_kg, block_b_mass_kg: the blocks on the y-slides (kg).
        needle_mass_kg, gimbal_mass_kg, sleeve_mass_kg: the needle linkage's bodies (kg).
        slide_damping_n_s_per_m: viscous damping of each carriage slide (N s/m).
        screw_friction_n: Coulomb friction of each screw + slide, at the carriage (N).
        servo_kp_n_m_per_rad: motor driver position gain (N m/rad).
        servo_kv_n_m_s_per_rad: motor driver velocity (damping) gain (N m s/rad).
        servo_torque_limit_n_m: motor torque saturation, symmetric (N m).
        servo_timeconst_s: first-order lag of the driver's command (s).
        needle_joint_damping: damping of the passive needle joints (N m s/rad on the gimbal,
            N s/m on the sleeve slide).
        gravity_m_s2: gravitational acceleration, along -z (m/s^2).
        timestep_s: physics step (s).
        integrator: MuJoCo integrator name ("Euler", "implicitfast", "implicit", "RK4").
        solver_iterations: constraint solver (Newton) iteration limit.
        constraint_timeconst_s: solref time constant of the screws, socket, stops and friction
            (s); MuJoCo needs it >= 2 * timestep_s.
        screw_solimp: solimp of the screw and socket equalities (dmin, dmax, width).
        stop_solimp: solimp of the end stops (dmin, dmax, width (m)).
        friction_solimp: solimp of the Coulomb friction (dmin, dmax, width).
        drive_limits: switch on the real drive limits (``drive``: torque-speed curve, backlash,
            screw efficiency) and the needle-tissue force (``tissue``); off, both are unused.
        drive: the drive limits (:class:`needlebot.plant.drive.DriveParams`).
        tissue: the needle-tissue force (:class:`needlebot.plant.tissue.TissueParams`).
    """

    lead_m: float = 0.002
    rotor_inertia_kg_m2: float = 1.0e-6
    rotor_mass_kg: float = 0.02
    rotor_damping_n_m_s_per_rad: float = 2.0e-6
    carriage_mass_kg: float = 0.15
    block_a_mass_kg: float = 0.05
    block_b_mass_kg: float = 0.06
    needle_mass_kg: float = 0.004
    gimbal_mass_kg: float = 0.001
    sleeve_mass_kg: float = 0.002
    slide_damping_n_s_per_m: float = 2.0
    screw_friction_n: float = 3.0
    servo_kp_n_m_per_rad: float = 0.016
    servo_kv_n_m_s_per_rad: float = 1.8e-4
    servo_torque_limit_n_m: float = 0.2
    servo_timeconst_s: float = 0.005
    needle_joint_damping: float = 1.0e-5
    gravity_m_s2: float = 9.81
    timestep_s: float = 0.001
    integrator: str = "Euler"
    solver_iterations: int = 30
    constraint_timeconst_s: float = 0.002
    screw_solimp: tuple[float, float, float] = (0.9999, 0.9999, 0.001)
    stop_solimp: tuple[float, float, float] = (0.99, 0.9999, 0.0001)
    friction_solimp: tuple[float, float, float] = (0.9999, 0.9999, 0.001)
    drive_limits: bool = True
    drive: DriveParams = field(default_factory=DriveParams)
    tissue: TissueParams = field(default_factory=TissueParams)

    def __post_init__(self) -> None:
        positive = (
            "lead_m",
            "rotor_inertia_kg_m2",
            "rotor_mass_kg",
            "carriage_mass_kg",
            "block_a_mass_kg",
            "block_b_mass_kg",
            "needle_mass_kg",
            "gimbal_mass_kg",
            "sleeve_mass_kg",
            "servo_kp_n_m_per_rad",
            "servo_torque_limit_n_m",
            "servo_timeconst_s",
            "timestep_s",
            "constraint_timeconst_s",
        )
        non_negative = (
            "rotor_damping_n_m_s_per_rad",
            "slide_damping_n_s_per_m",
            "screw_friction_n",
            "servo_kv_n_m_s_per_rad",
            "needle_joint_damping",
            "gravity_m_s2",
        )
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in positive and not (math.isfinite(value) and value > 0):
                raise UserError(f"PlantParams.{f.name} must be positive and finite, got {value!r}")
            if f.name in non_negative and not (math.isfinite(value) and value >= 0):
                raise UserError(f"PlantParams.{f.name} must be >= 0 and finite, got {value!r}")
        if self.integrator not in INTEGRATORS:
            raise UserError(
                f"PlantParams.integrator {self.integrator!r} unknown; choose one of "
                f"{', '.join(INTEGRATORS)}"
            )
        if int(self.solver_iterations) != self.solver_iterations or self.solver_iterations < 1:
            raise UserError(
                f"PlantParams.solver_iterations must be a positive integer, got "
                f"{self.solver_iterations!r}"
            )
        if self.constraint_timeconst_s < 2 * self.timestep_s:
            raise UserError(
                f"PlantParams.constraint_timeconst_s = {self.constraint_timeconst_s} s must be at "
                f"least 2 * timestep_s = {2 * self.timestep_s} s (MuJoCo's stability limit)"
            )
        for name in ("screw_solimp", "stop_solimp", "friction_solimp"):
            imp = tuple(getattr(self, name))
            if len(imp) != 3 or not (0 < imp[0] < 1 and 0 < imp[1] < 1 and imp[2] > 0):
                raise UserError(
                    f"PlantParams.{name} must be (dmin, dmax, width) with 0 < d < 1 and width > 0, "
                    f"got {imp!r}"
                )
        if self.integrator == "Euler":
            # Euler treats the servo's velocity gain explicitly: kv * dt / J must stay well below 2.
            ratio = self.servo_kv_n_m_s_per_rad * self.timestep_s / self.rotor_inertia_kg_m2
            if ratio > 1.0:
                raise UserError(
                    f"servo_kv * timestep / rotor_inertia = {ratio:.2f} > 1: the explicit Euler "
                    f"integrator would be unstable; use integrator='implicitfast' or a smaller "
                    f"timestep"
                )
            if self.drive_limits:
                self.drive.check_stable(
                    self.servo_torque_limit_n_m, self.timestep_s, self.rotor_inertia_kg_m2
                )

    @property
    def max_motor_speed_rad_s(self) -> float | None:
        """The motor speed (rad/s) controllers may command (the drive's usable speed), None
        without ``drive_limits`` (no modelled limit)."""
        return self.drive.usable_speed_rad_s if self.drive_limits else None

    @property
    def m_per_rad(self) -> float:
        """Lead-screw ratio lead / (2 pi): carriage travel per motor radian (m/rad)."""
        return self.lead_m / (2.0 * math.pi)


@dataclass(frozen=True)
class SensorParams:
    """Encoder model.

    Attributes:
        encoder_resolution_m: quantisation step of the block encoders (m); 0 disables it.
        encoder_noise_m: standard deviation of Gaussian noise added before quantisation (m).
    """

    encoder_resolution_m: float = 1.0e-6
    encoder_noise_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("encoder_resolution_m", "encoder_noise_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UserError(f"SensorParams.{name} must be >= 0 and finite, got {value!r}")
