"""Reference trajectories of the real-time robot, in block coordinates q (4,) (m), time in s.

A move is a minimum-jerk profile (zero speed and acceleration at both ends); a decelerating stop
brakes the reference at a constant deceleration from its current velocity; a hold is a constant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from needlebot.core.errors import UserError


@dataclass(frozen=True)
class MotionParams:
    """How the robot moves.

    Attributes:
        max_speed_m_s: peak block speed of a move (m/s).
        stop_decel_m_s2: deceleration of a STOP (m/s^2).
        min_move_s: shortest move (s).
        tolerance_m: the tip's in-position band around the target (m).
        settle_s: time the tip must stay in the band before the target counts as reached (s).
    """

    max_speed_m_s: float = 0.01
    stop_decel_m_s2: float = 0.05
    min_move_s: float = 0.2
    tolerance_m: float = 0.05e-3
    settle_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("max_speed_m_s", "stop_decel_m_s2", "min_move_s", "tolerance_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise UserError(f"motion {name} must be a positive number, got {value!r}")
        if not (np.isfinite(self.settle_s) and self.settle_s >= 0):
            raise UserError(f"motion settle_s must be >= 0 s, got {self.settle_s!r}")


class Hold:
    """The reference held at ``q_m`` (4,)."""

    def __init__(self, q_m: np.ndarray) -> None:
        self.q_m = np.asarray(q_m, dtype=float).copy()
        self.end_s = -np.inf

    def positions(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 4) positions (m) at times ``t_s`` (N,) (s)."""
        return np.repeat(self.q_m[None, :], len(t_s), 0)

    def velocity(self, t_s: float) -> np.ndarray:
        return np.zeros(4)


class MinJerk:
    """A minimum-jerk move from ``q0_m`` to ``q1_m`` (4,) starting at ``t0_s``, its duration set
    by the peak speed (1.875 x the mean speed of the largest axis move)."""

    def __init__(self, q0_m: np.ndarray, q1_m: np.ndarray, t0_s: float, params: MotionParams):
        self.q0 = np.asarray(q0_m, dtype=float).copy()
        self.q1 = np.asarray(q1_m, dtype=float).copy()
        self.t0 = float(t0_s)
        span = float(np.max(np.abs(self.q1 - self.q0)))
        self.duration_s = max(1.875 * span / params.max_speed_m_s, params.min_move_s)
        self.end_s = self.t0 + self.duration_s

    def _s(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = np.clip((np.asarray(t_s, dtype=float) - self.t0) / self.duration_s, 0.0, 1.0)
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / self.duration_s
        return s, ds

    def positions(self, t_s: np.ndarray) -> np.ndarray:
        s, _ = self._s(t_s)
        return self.q0[None, :] + s[:, None] * (self.q1 - self.q0)[None, :]

    def velocity(self, t_s: float) -> np.ndarray:
        _, ds = self._s(np.array([t_s]))
        return ds[0] * (self.q1 - self.q0)


class Brake:
    """From ``q0_m`` at speed ``v0_m_s`` (4,) at ``t0_s``, braking at ``decel_m_s2`` (along the
    velocity, every axis stopping at the same instant) to rest."""

    def __init__(self, q0_m: np.ndarray, v0_m_s: np.ndarray, t0_s: float, decel_m_s2: float):
        self.q0 = np.asarray(q0_m, dtype=float).copy()
        self.v0 = np.asarray(v0_m_s, dtype=float).copy()
        self.t0 = float(t0_s)
        speed = float(np.max(np.abs(self.v0)))
        self.duration_s = speed / decel_m_s2
        self.end_s = self.t0 + self.duration_s

    def positions(self, t_s: np.ndarray) -> np.ndarray:
        if self.duration_s == 0:
            return np.repeat(self.q0[None, :], len(t_s), 0)
        tau = np.clip(np.asarray(t_s, dtype=float) - self.t0, 0.0, self.duration_s)
        gain = tau - 0.5 * tau**2 / self.duration_s  # distance per unit of v0
        return self.q0[None, :] + gain[:, None] * self.v0[None, :]

    def velocity(self, t_s: float) -> np.ndarray:
        if self.duration_s == 0:
            return np.zeros(4)
        tau = min(max(t_s - self.t0, 0.0), self.duration_s)
        return (1.0 - tau / self.duration_s) * self.v0


Trajectory = Hold | MinJerk | Brake


class TargetMotion:
    """The reference a robot adapter tracks and the tip target it reports on: the in-process
    robot and the one over UDP differ only in their clock (the time ``t`` passed in, s)."""

    motion: MotionParams
    _traj: Trajectory
    _target_tip: np.ndarray | None
    _in_band_since: float | None
    in_position: bool
    reached: bool

    def _move_at(self, t: float, q_m: np.ndarray, tip_target_m: np.ndarray) -> float:
        """From where the reference is at ``t``, a move to ``q_m`` (4,) m whose tip is
        ``tip_target_m`` (3,) m; returns its duration (s)."""
        q_now = self._traj.positions(np.array([t]))[0]
        traj = MinJerk(q_now, q_m, t, self.motion)
        self._traj = traj
        self._target_tip = np.asarray(tip_target_m, dtype=float).copy()
        self._in_band_since = None
        self.in_position = self.reached = False
        return traj.duration_s

    def _update_band(self, t: float, tip_m: np.ndarray) -> None:
        """The in-position band at ``t`` for the tip at ``tip_m`` (3,) m: in position once the
        move is over with the tip within the tolerance, reached after ``settle_s`` in it."""
        if self._target_tip is None or self.reached:
            return
        err = float(np.linalg.norm(tip_m - self._target_tip))
        if t < self._traj.end_s or err > self.motion.tolerance_m:
            self._in_band_since = None
            return
        self.in_position = True
        if self._in_band_since is None:
            self._in_band_since = t
        if t - self._in_band_since >= self.motion.settle_s:
            self.reached = True

    def _brake_at(self, t: float) -> None:
        """Decelerate the reference to rest from ``t``; the target is dropped."""
        q = self._traj.positions(np.array([t]))[0]
        self._traj = Brake(q, self._traj.velocity(t), t, self.motion.stop_decel_m_s2)
        self._target_tip = None
