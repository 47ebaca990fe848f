"""The plant's parameters: :class:`PlantParams` (physics, drives, tissue) and
:class:`SensorParams` (encoders), SI units; what each sets in the MuJoCo model is in
``docs/plant.md``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_SENSOR_NOISE_M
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
    field sets; each field's range is declared in its metadata (``bounds``).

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

    lead_m: float = field(default=0.002, metadata=bounds(0.0, 0.1, "m/rev", low_open=True))
    rotor_inertia_kg_m2: float = field(
        default=1.0e-6, metadata=bounds(0.0, 1.0, "kg m^2", low_open=True)
    )
    rotor_mass_kg: float = field(default=0.02, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    rotor_damping_n_m_s_per_rad: float = field(
        default=2.0e-6, metadata=bounds(0.0, 1.0, "N m s/rad")
    )
    carriage_mass_kg: float = field(default=0.15, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    block_a_mass_kg: float = field(default=0.05, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    block_b_mass_kg: float = field(default=0.06, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    needle_mass_kg: float = field(default=0.004, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    gimbal_mass_kg: float = field(default=0.001, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    sleeve_mass_kg: float = field(default=0.002, metadata=bounds(0.0, 100.0, "kg", low_open=True))
    slide_damping_n_s_per_m: float = field(default=2.0, metadata=bounds(0.0, 1e4, "N s/m"))
    screw_friction_n: float = field(default=3.0, metadata=bounds(0.0, 1e3, "N"))
    servo_kp_n_m_per_rad: float = field(
        default=0.016, metadata=bounds(0.0, 1e10, "N m/rad", low_open=True)
    )
    servo_kv_n_m_s_per_rad: float = field(default=1.8e-4, metadata=bounds(0.0, 10.0, "N m s/rad"))
    servo_torque_limit_n_m: float = field(
        default=0.2, metadata=bounds(0.0, 1e10, "N m", low_open=True)
    )
    servo_timeconst_s: float = field(default=0.005, metadata=bounds(0.0, 10.0, "s", low_open=True))
    needle_joint_damping: float = field(default=1.0e-5, metadata=bounds(0.0, 10.0))
    gravity_m_s2: float = field(default=9.81, metadata=bounds(0.0, 100.0, "m/s^2"))
    timestep_s: float = field(default=0.001, metadata=bounds(0.0, 0.1, "s", low_open=True))
    integrator: str = "Euler"
    solver_iterations: int = field(default=30, metadata=bounds(1, 10_000, integer=True))
    constraint_timeconst_s: float = field(
        default=0.002, metadata=bounds(0.0, 10.0, "s", low_open=True)
    )
    screw_solimp: tuple[float, float, float] = (0.9999, 0.9999, 0.001)
    stop_solimp: tuple[float, float, float] = (0.99, 0.9999, 0.0001)
    friction_solimp: tuple[float, float, float] = (0.9999, 0.9999, 0.001)
    drive_limits: bool = True
    drive: DriveParams = field(default_factory=DriveParams)
    tissue: TissueParams = field(default_factory=TissueParams)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.integrator not in INTEGRATORS:
            raise UserError(
                f"PlantParams.integrator {self.integrator!r} unknown; choose one of "
                f"{', '.join(INTEGRATORS)}"
            )
        if self.constraint_timeconst_s < 2 * self.timestep_s:
            raise UserError(
                f"PlantParams.constraint_timeconst_s = {self.constraint_timeconst_s} s must be at "
                f"least 2 * timestep_s = {2 * self.timestep_s} s (MuJoCo's stability limit)"
            )
        for name in ("screw_solimp", "stop_solimp", "friction_solimp"):
            imp = tuple(getattr(self, name))
            if len(imp) != 3 or not (0 < imp[0] < 1 and 0 < imp[1] < 1 and 0 < imp[2] <= 1):
                raise UserError(
                    f"PlantParams.{name} must be (dmin, dmax, width) with 0 < d < 1 and "
                    f"0 < width <= 1, got {imp!r}"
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
        encoder_resolution_m: quantisation step of the block encoders (m), 0..1e-3; 0 disables
            it.
        encoder_noise_m: standard deviation of Gaussian noise added before quantisation (m),
            0..1e-3.
    """

    encoder_resolution_m: float = field(
        default=1.0e-6, metadata=bounds(0.0, MAX_SENSOR_NOISE_M, "m")
    )
    encoder_noise_m: float = field(default=0.0, metadata=bounds(0.0, MAX_SENSOR_NOISE_M, "m"))

    def __post_init__(self) -> None:
        check_fields(self)
