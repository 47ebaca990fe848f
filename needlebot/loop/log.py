"""The record of one closed-loop run (:class:`LoopLog`) and the error that keeps it
(:class:`LoopError`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from needlebot.core.atomic import savez
from needlebot.core.errors import RunError


class LoopError(RunError):
    """The run could not go on (a failing controller, a bad or absurd command, an unstable
    plant, a sensor that stays broken); ``log`` holds the samples recorded up to the failure,
    so no result is lost."""

    def __init__(self, message: str, log: LoopLog) -> None:
        super().__init__(message)
        self.log = log


@dataclass(eq=False)
class LoopLog:
    """Every signal of a run, one row per control instant (SI units; shapes in brackets).

    t_s [N], reference_m [N, 4], command_sent_rad [N, 4] (what the controller returned at t_k),
    command_applied_rad [N, 4] (what the motor drivers held at t_k), measured_m [N, 4] (what the
    controller saw), blocks_m [N, 4] (true block positions), tip_m [N, 3] (true physics tip),
    solve_time_s [N] (wall time of ``controller.step``), and ``applied_changes``: the physics-step
    index and value of every change of the applied command, to check the delay to 1 ms.
    """

    t_s: np.ndarray
    reference_m: np.ndarray
    command_sent_rad: np.ndarray
    command_applied_rad: np.ndarray
    measured_m: np.ndarray
    blocks_m: np.ndarray
    tip_m: np.ndarray
    solve_time_s: np.ndarray
    applied_change_step: np.ndarray
    applied_change_value_rad: np.ndarray
    physics_dt_s: float
    controller: str = ""
    command_delay_ms: float = 0.0
    stats: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    completed: bool = True

    def window(self, start: int, stop: int, completed: bool = False) -> LoopLog:
        """Samples ``start:stop`` (drops a lead-in, or keeps what was recorded before a
        failure). Applied-command changes are re-based to the window's first physics step."""
        sps = self._steps_per_sample()
        steps, values = self.applied_change_step, self.applied_change_value_rad
        s0, s1 = start * sps, stop * sps
        if start > 0:
            before = np.flatnonzero(steps <= s0)
            first = before[-1] if len(before) else 0
            keep = (steps > s0) & (steps <= s1)
            steps = np.concatenate([[s0], steps[keep]]) - s0
            values = np.vstack([values[first : first + 1], values[keep]])
        else:
            keep = steps <= s1
            steps, values = steps[keep], values[keep]
        return LoopLog(
            **{
                name: getattr(self, name)[start:stop]
                for name in (
                    "t_s",
                    "reference_m",
                    "command_sent_rad",
                    "command_applied_rad",
                    "measured_m",
                    "blocks_m",
                    "tip_m",
                    "solve_time_s",
                )
            },
            applied_change_step=steps,
            applied_change_value_rad=values,
            physics_dt_s=self.physics_dt_s,
            controller=self.controller,
            command_delay_ms=self.command_delay_ms,
            stats=dict(self.stats),
            wall_time_s=self.wall_time_s,
            completed=completed,
        )

    def _steps_per_sample(self) -> int:
        if len(self.t_s) < 2:
            return 1
        return int(round((self.t_s[1] - self.t_s[0]) / self.physics_dt_s))

    def arrays(self) -> dict[str, np.ndarray]:
        """All array signals by name (for ``np.savez``)."""
        return {
            "t_s": self.t_s,
            "reference_m": self.reference_m,
            "command_sent_rad": self.command_sent_rad,
            "command_applied_rad": self.command_applied_rad,
            "measured_m": self.measured_m,
            "blocks_m": self.blocks_m,
            "tip_m": self.tip_m,
            "solve_time_s": self.solve_time_s,
            "applied_change_step": self.applied_change_step,
            "applied_change_value_rad": self.applied_change_value_rad,
        }

    def save_npz(self, path: str | Path) -> Path:
        """Write every signal to ``path`` (.npz) atomically; returns the path."""
        path = Path(path)
        savez(
            path,
            **self.arrays(),
            physics_dt_s=self.physics_dt_s,
            controller=np.array(self.controller),
            command_delay_ms=self.command_delay_ms,
            completed=self.completed,
        )
        return path
