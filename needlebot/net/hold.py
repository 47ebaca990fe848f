"""The robot's own stops: the watchdog's controlled deceleration and the EMERGENCY stop.

A watchdog hold takes the motors from their speed at the moment the hold starts to rest at a
constant deceleration of half what the drive's torque limit gives the rotor and its reflected
load (so the servo's torque stays within its limit), then holds the angle reached. An EMERGENCY
stop holds the angles of the moment at once (the servo brakes with all the torque it has).
"""

from __future__ import annotations

import numpy as np

from needlebot.plant.params import PlantParams


def hold_deceleration_rad_s2(params: PlantParams) -> float:
    """Deceleration (rad/s^2) of a watchdog hold: half the torque limit over the rotor's
    inertia with the carriage and the heavier block reflected through the screw."""
    r = params.m_per_rad
    load_kg = params.carriage_mass_kg + max(params.block_a_mass_kg, params.block_b_mass_kg)
    inertia = params.rotor_inertia_kg_m2 + load_kg * r * r
    return 0.5 * params.servo_torque_limit_n_m / inertia


class HoldRamp:
    """A deceleration to rest per axis from ``angle_rad`` (4,) at ``speed_rad_s`` (4,), started
    at ``t0_s`` (s), at ``decel_rad_s2`` (> 0; ``inf``: at once)."""

    def __init__(
        self, t0_s: float, angle_rad: np.ndarray, speed_rad_s: np.ndarray, decel_rad_s2: float
    ) -> None:
        self.t0_s = float(t0_s)
        self._angle = np.asarray(angle_rad, dtype=float).copy()
        self._speed = np.asarray(speed_rad_s, dtype=float).copy()
        self._decel = float(decel_rad_s2)
        if np.isinf(self._decel):  # at once: no motion left to ramp down
            self._speed[:] = 0.0
            self._decel = 1.0
        self._stop_s = np.abs(self._speed) / self._decel
        self.end_s = self.t0_s + float(self._stop_s.max(initial=0.0))

    def command_at(self, t_s: float) -> np.ndarray:
        """The (4,) motor-angle command (rad) of the ramp at ``t_s`` (s)."""
        tau = np.minimum(max(t_s - self.t0_s, 0.0), self._stop_s)
        sign = np.sign(self._speed)
        return self._angle + self._speed * tau - 0.5 * sign * self._decel * tau * tau
