"""What the robot process records: its samples (in the simulated loop's log format), its steps'
lateness and the command packet it received last."""

from __future__ import annotations

import math
from array import array
from pathlib import Path

import numpy as np

from needlebot.core.atomic import savez
from needlebot.loop.log import LoopLog


class RobotRecord:
    """The robot's samples of the current session and the lateness of every physics step."""

    def __init__(self) -> None:
        self._late = array("d")  # lateness (s) of every step, all sessions
        self.late_steps = 0
        self.steps = 0
        self.worst = (0.0, 0)  # the latest step's lateness (s) and its index
        self.rx: tuple[int, float, float] = (-1, math.nan, math.nan)
        self.start_session(0.0)

    def start_session(self, t0_s: float) -> None:
        """A new session starts at robot time ``t0_s`` (s): its samples start again."""
        self.t0_s = t0_s
        self.rows: list[np.ndarray] = []
        self.rx = (-1, math.nan, math.nan)

    def lateness(self, first_s: float, n: int, dt_s: float, limit_s: float) -> None:
        """A chunk of ``n`` steps started ``first_s`` (s) after the first one's due time: the
        k-th of them (due k dt later) is late by ``first_s - k dt`` (at least 0)."""
        late = np.maximum(first_s - dt_s * np.arange(n), 0.0)
        if first_s > self.worst[0]:
            self.worst = (first_s, self.steps)
        self._late.extend(late.tolist())
        self.late_steps += int(np.count_nonzero(late > limit_s))
        self.steps += n

    def sample(
        self,
        t_s: float,
        monotonic_s: float,
        encoders_m: np.ndarray,
        blocks_m: np.ndarray,
        tip_m: np.ndarray,
        command_rad: np.ndarray,
        holding: int,
    ) -> None:
        """One measurement instant (robot time ``t_s``, the machine's monotonic time)."""
        self.rows.append(
            np.concatenate(
                [[t_s - self.t0_s, monotonic_s, holding], encoders_m, blocks_m, tip_m, command_rad]
            )
        )

    def lateness_summary(self) -> dict:
        """Median, 99th percentile and maximum step lateness (ms) and the late share."""
        late = np.frombuffer(self._late, dtype=float) if len(self._late) else np.zeros(1)
        return {
            "steps": self.steps,
            "late_steps": self.late_steps,
            "late_steps_fraction": self.late_steps / self.steps if self.steps else 0.0,
            "lateness_median_ms": float(np.median(late)) * 1e3,
            "lateness_p99_ms": float(np.percentile(late, 99)) * 1e3,
            "lateness_max_ms": float(late.max()) * 1e3,
            "lateness_max_step": self.worst[1],
        }

    def save(self, path: str | Path, dt_s: float) -> Path:
        """The session's samples as a :class:`~needlebot.loop_log.LoopLog` ``.npz`` (the
        reference and the commands sent are the controller's: nan here), with the machine's
        monotonic time of each sample (``monotonic_s``) and the hold state (``holding``)."""
        rows = np.asarray(self.rows, dtype=float).reshape(-1, 18)
        n = len(rows)
        nan4 = np.full((n, 4), np.nan)
        log = LoopLog(
            t_s=rows[:, 0],
            reference_m=nan4,
            command_sent_rad=nan4,
            command_applied_rad=rows[:, 14:18],
            measured_m=rows[:, 3:7],
            blocks_m=rows[:, 7:11],
            tip_m=rows[:, 11:14],
            solve_time_s=np.zeros(n),
            applied_change_step=np.zeros(0, dtype=np.int64),
            applied_change_value_rad=np.zeros((0, 4)),
            physics_dt_s=dt_s,
            controller="robot",
        )
        return savez(
            path,
            **log.arrays(),
            physics_dt_s=dt_s,
            controller=np.array("robot"),
            command_delay_ms=0.0,
            completed=True,
            monotonic_s=rows[:, 1],
            holding=rows[:, 2],
        )
