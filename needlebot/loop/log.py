"""The record of one closed-loop run (:class:`LoopLog`) and the error that keeps it
(:class:`LoopError`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from needlebot.core.atomic import savez
from needlebot.core.errors import RunError
from needlebot.identification.arx import AXIS_NAMES
from needlebot.kinematics import Geometry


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

    def metrics(self, geometry: Geometry | None = None) -> dict[str, float]:
        """Figures of merit of the run (:func:`needlebot.loop.metrics.tracking_metrics`:
        per-axis error std in cm, tip errors in mm), for ``geometry`` (default: the paper's)."""
        return tracking_metrics(self, geometry if geometry is not None else Geometry())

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


@dataclass(frozen=True)
class StepRecord:
    """What one control instant logged (SI; shapes in brackets).

    Attributes:
        k: index of the instant in the log (negative during the lead-in).
        t_s: time of the instant (s; negative during the lead-in).
        measured_m: [4] the encoder reading the controller saw (m).
        blocks_m: [4] true block positions (m).
        tip_m: [3] true physics tip (m).
        command_sent_rad: [4] what the controller returned (rad).
        command_applied_rad: [4] what the motor drivers held at ``t_s`` (rad).
        solve_time_s: wall time of ``controller.step`` (s).
    """

    k: int
    t_s: float
    measured_m: np.ndarray
    blocks_m: np.ndarray
    tip_m: np.ndarray
    command_sent_rad: np.ndarray
    command_applied_rad: np.ndarray
    solve_time_s: float


def empty_log(n: int, dt: float, controller: str, command_delay_ms: float) -> LoopLog:
    """A log of ``n`` zero rows for a run of ``controller`` at physics step ``dt`` (s)."""
    return LoopLog(
        t_s=np.zeros(n),
        reference_m=np.zeros((n, 4)),
        command_sent_rad=np.zeros((n, 4)),
        command_applied_rad=np.zeros((n, 4)),
        measured_m=np.zeros((n, 4)),
        blocks_m=np.zeros((n, 4)),
        tip_m=np.zeros((n, 3)),
        solve_time_s=np.zeros(n),
        applied_change_step=np.zeros(0, dtype=np.int64),
        applied_change_value_rad=np.zeros((0, 4)),
        physics_dt_s=dt,
        controller=controller,
        command_delay_ms=command_delay_ms,
    )


def tracking_metrics(log: LoopLog, geometry: Geometry) -> dict[str, float]:
    """Tracking errors of a run: Table 1's figure and the per-axis and tip errors.

    ``ya_error_std_cm`` is the sample std (N - 1) of the y_a error (reference - true block) in cm,
    as the authors computed Table 1; ``ya_error_var_cm2`` its square (the paper's caption).
    """
    err = log.reference_m - log.blocks_m
    out: dict[str, float] = {
        "ya_error_std_cm": float(np.std(err[:, 1], ddof=1) * 100.0),
    }
    out["ya_error_var_cm2"] = out["ya_error_std_cm"] ** 2
    for i, name in enumerate(AXIS_NAMES):
        out[f"{name}_rms_mm"] = float(np.sqrt(np.mean(err[:, i] ** 2)) * 1e3)
        out[f"{name}_max_mm"] = float(np.max(np.abs(err[:, i])) * 1e3)
    tip_err = np.linalg.norm(log.tip_m - geometry.forward(log.reference_m), axis=1)
    out["tip_rms_mm"] = float(np.sqrt(np.mean(tip_err**2)) * 1e3)
    out["tip_max_mm"] = float(np.max(tip_err) * 1e3)
    out.update(solver_metrics(log))
    return out


def solver_metrics(log: LoopLog) -> dict[str, float]:
    """Controller step-time statistics (us)."""
    st = log.solve_time_s * 1e6
    return {
        "step_time_median_us": float(np.median(st)),
        "step_time_p99_us": float(np.percentile(st, 99)),
        "step_time_max_us": float(np.max(st)),
    }
