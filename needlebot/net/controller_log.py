"""What the controller process records: one row per logged control instant (the simulated
loop's :class:`~needlebot.loop_log.LoopLog`) and every measurement the robot sent that arrived."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core.atomic import savez
from needlebot.loop.log import LoopLog
from needlebot.net.wire import Measurement

#: Columns of a received row: time (controller clock by the estimate, s from t = 0), robot
#: send time (robot clock), blocks (4), tip (3), late steps, steps, watchdog holds, holding
#: (13 in all).
_RX_COLUMNS = 13


class ControllerRecord:
    """Rows of the ``n`` logged control instants and of every measurement received."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.t_s = np.full(n, np.nan)
        self.reference_m = np.full((n, 4), np.nan)
        self.sent_rad = np.full((n, 4), np.nan)
        self.measured_m = np.full((n, 4), np.nan)
        self.blocks_m = np.full((n, 4), np.nan)
        self.tip_m = np.full((n, 3), np.nan)
        self.solve_s = np.zeros(n)
        self.filled = 0
        self.rx: list[np.ndarray] = []
        self.last: Measurement | None = None

    def instant(
        self,
        i: int,
        t_s: float,
        reference_m: np.ndarray,
        sent_rad: np.ndarray,
        measured_m: np.ndarray,
        solve_s: float,
        newest: tuple[float, int, float, Measurement] | None,
    ) -> None:
        """Logged instant ``i`` at ``t_s`` (s): the reference row, the command sent, the
        reading the controller used, its step time; the true blocks and tip the robot reported
        in the newest measurement (as old as the downlink made it)."""
        self.t_s[i] = t_s
        self.reference_m[i] = reference_m
        self.sent_rad[i] = sent_rad
        self.measured_m[i] = measured_m
        self.solve_s[i] = solve_s
        if newest is not None:
            self.blocks_m[i] = newest[3].blocks_m
            self.tip_m[i] = newest[3].tip_m
        self.filled = i + 1

    def received(self, t_s: float, robot_sent_s: float, m: Measurement) -> None:
        """A measurement taken at ``t_s`` (s from t = 0, by the clock estimate)."""
        self.rx.append(
            np.concatenate(
                [
                    [t_s, robot_sent_s],
                    m.blocks_m,
                    m.tip_m,
                    [m.late_steps, m.steps, m.watchdog_holds, m.holding],
                ]
            )  # fmt: skip
        )
        if self.last is None or m.steps >= self.last.steps:
            self.last = m

    def rx_array(self) -> np.ndarray:
        """(M, 13) every received row, in arrival order."""
        return np.asarray(self.rx, dtype=float).reshape(-1, _RX_COLUMNS)

    def robot_status(self) -> dict[str, Any]:
        """The robot's figures from the newest measurement received."""
        m = self.last
        if m is None:
            return {"late_steps_fraction": None, "robot_steps": 0, "watchdog_holds": None}
        return {
            "late_steps_fraction": m.late_steps / m.steps if m.steps else 0.0,
            "robot_steps": int(m.steps),
            "watchdog_holds": int(m.watchdog_holds),
            "robot_holding": int(m.holding),
        }

    def log(self, dt_s: float, controller: str) -> LoopLog:
        """The logged instants as a :class:`LoopLog` (applied commands unknown here: nan)."""
        k = self.filled
        return LoopLog(
            t_s=self.t_s[:k],
            reference_m=self.reference_m[:k],
            command_sent_rad=self.sent_rad[:k],
            command_applied_rad=np.full((k, 4), np.nan),
            measured_m=self.measured_m[:k],
            blocks_m=self.blocks_m[:k],
            tip_m=self.tip_m[:k],
            solve_time_s=self.solve_s[:k],
            applied_change_step=np.zeros(0, dtype=np.int64),
            applied_change_value_rad=np.zeros((0, 4)),
            physics_dt_s=dt_s,
            controller=controller,
            completed=k == self.n,
        )

    def save(
        self,
        path: str | Path,
        dt_s: float,
        controller: str,
        origin_s: float,
        images: np.ndarray | None = None,
    ) -> Path:
        """The :class:`LoopLog` ``.npz`` with the received rows (``rx_t_s``, ``rx_robot_s``,
        ``rx_blocks_m``, ``rx_tip_m``), the machine's monotonic time of t = 0
        (``origin_monotonic_s``) and the images received (``images``, the rows of
        :meth:`~needlebot.net.imaging.ImageInbox.array`: ``img_t_s``, ``img_robot_s``,
        ``img_arrival_s``, ``img_handed_s``, ``img_tip_m``)."""
        log = self.log(dt_s, controller)
        rx = self.rx_array()
        img = np.zeros((0, 7)) if images is None else images
        return savez(
            path,
            **log.arrays(),
            physics_dt_s=dt_s,
            controller=np.array(controller),
            command_delay_ms=0.0,
            completed=log.completed,
            rx_t_s=rx[:, 0],
            rx_robot_s=rx[:, 1],
            rx_blocks_m=rx[:, 2:6],
            rx_tip_m=rx[:, 6:9],
            origin_monotonic_s=origin_s,
            img_t_s=img[:, 0],
            img_robot_s=img[:, 1],
            img_arrival_s=img[:, 2],
            img_handed_s=img[:, 3],
            img_tip_m=img[:, 4:7],
        )
