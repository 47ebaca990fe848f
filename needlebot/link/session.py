"""The closed loop's side of a remote link (``LoopParams.link``): packets both ways, the robot's
playout buffer on the plant side, the physics stepped in chunks between the instants at which
the command in force may change (see ``docs/link.md``)."""

from __future__ import annotations

import math

import numpy as np

from needlebot.link import Link, LinkEcho, LinkParams, Playout, PlayoutParams
from needlebot.link.clocks import SimClock
from needlebot.link.packets import sum_sq4
from needlebot.plant import Plant

#: Tolerance (in physics steps) when an event time is turned into the step that carries it.
_STEP_EPS = 1e-6


class LinkSession:
    """One run's link: the controller's packets out, the robot's measurements back.

    Args:
        params: the link (both directions).
        playout: the robot's playout buffer.
        seed: seed of the link's random draws.
        dt_s: the physics step (s).
        t0_s: the time (s) of physics step 0.
        u0_rad: (4,) the command held before the first packet arrives (rad).
        clock: the robot's own clock (:class:`~needlebot.link.clocks.SimClock`), or None: the
            two ends share one.
    """

    def __init__(
        self,
        params: LinkParams,
        playout: PlayoutParams,
        seed: int,
        dt_s: float,
        t0_s: float,
        u0_rad: np.ndarray,
        clock: SimClock | None = None,
    ) -> None:
        self.link = Link(params, seed=seed)
        self._uplink = self.link.uplink  # asked every physics chunk (Link's methods wrap it)
        self.clock = clock
        self._last_step = 0
        if clock is not None:
            clock.attach(params, seed)
        self.robot = Playout(playout)
        self._dt = float(dt_s)
        self._t0 = float(t0_s)
        self.applied = np.asarray(u0_rad, dtype=float)
        self._meas_seq = 0
        self._newest = -1
        self._in_force = (-1, -1)
        self._events_step = -1  # the physics step whose events were processed last
        self.change_steps: list[int] = []
        self.change_values: list[np.ndarray] = []

    def time_of(self, step: int) -> float:
        """The time (s) of physics step ``step``."""
        return self._t0 + step * self._dt

    def robot_sample(self, t_s: float, encoders_m: np.ndarray) -> None:
        """The robot reads its encoders (4,) m at ``t_s`` and sends them with its echoes."""
        self.robot.command_at(t_s)  # brings the echoed row up to date
        packet = self.robot.measurement(self._meas_seq, t_s, encoders_m)
        if self.clock is not None:  # the robot's stamps, as the controller's estimate reads them
            self.clock.exchange(t_s)
            e = self.clock.error_s(t_s)
            packet = packet._replace(
                sent_s=packet.sent_s + e,
                cmd_applied_s=packet.cmd_applied_s + e,
                rx_received_s=packet.rx_received_s + e,
            )
        self._meas_seq += 1
        self.link.send_measurement(packet)

    def receive(self, t_s: float) -> tuple[np.ndarray, LinkEcho] | None:
        """The newest measurement arrived at the controller by ``t_s`` (its blocks (4,) m and
        its echo), or None when nothing newer than the last one has arrived."""
        best = None
        for arrival_s, packet in self.link.measurements_due(t_s):
            if packet.seq > self._newest:
                self._newest = packet.seq
                best = (arrival_s, packet)
        if best is None:
            return None
        arrival_s, packet = best
        return packet.blocks_m, LinkEcho.of(packet, arrival_s)

    def send(
        self, t_s: float, seq: int, plan_rad: np.ndarray, period_s: float, apply_s: float | None
    ) -> None:
        """Send a command plan (k, 4) rad at ``t_s``."""
        if self.clock is not None and apply_s is not None:
            apply_s -= self.clock.error_s(t_s)  # the robot's clock is not the controller's
        self.link.send_command(t_s, seq, plan_rad, period_s, apply_s)

    def _events(self, plant: Plant, step: int) -> None:
        """Deliver the packets due at ``step`` and set the command in force on the plant."""
        self._events_step = step
        t = self._t0 + step * self._dt  # time_of(step)
        robot = self.robot
        for arrival_s, packet in self._uplink.due(t):
            robot.receive(packet, arrival_s)
        u = robot.command_at(t)
        in_force = robot.in_force
        if u is not None and in_force != self._in_force:
            self._in_force = in_force
            self.applied = u
            # the plan's rows are unchecked: four finite angles go straight to the drivers (a
            # finite |u|^2 is the cheap sufficient test), anything else through the checks
            if u.shape == (4,) and sum_sq4(u) < math.inf:
                plant.set_checked_command(u)
            else:
                plant.set_command(u)
            self.change_steps.append(step)
            self.change_values.append(u)

    def apply_now(self, plant: Plant, step: int) -> np.ndarray:
        """Process what is due at ``step`` (a packet with no delay); the command in force."""
        self._events(plant, step)
        return self.applied

    def advance(self, plant: Plant, step: int, end: int) -> int:
        """Step the physics from ``step`` to ``end``, switching the command at the physics step
        of each change (arrival, playout start, plan row). Returns ``end``."""
        uplink, robot, physics = self._uplink, self.robot, plant.step
        t0, dt = self._t0, self._dt
        while step < end:
            if step != self._events_step:  # apply_now may have processed this step already
                self._events(plant, step)
            nxt = robot.next_change_s(t0 + step * dt)  # at time_of(step)
            arrival = uplink.next_arrival_s()
            if arrival is not None and arrival < nxt:
                nxt = arrival
            stop = end
            if nxt < math.inf:  # (not inf, nor nan)
                nxt_step = int(math.ceil((nxt - t0) / dt - _STEP_EPS))
                if nxt_step < end:
                    stop = nxt_step if nxt_step > step else step + 1
            physics(stop - step)
            step = stop
        self._last_step = step
        return step

    def stats(self) -> dict[str, float]:
        """Packets sent and lost per direction; with a robot clock, the estimate's figures at
        the last sample (``clock_offset_estimate_ms``, ``clock_drift_estimate_ppm``,
        ``clock_error_ms``: the estimate's error)."""
        up, down = self.link.uplink, self.link.downlink
        out = {
            "link_commands_sent": float(up.sent),
            "link_commands_lost": float(up.lost),
            "link_measurements_sent": float(down.sent),
            "link_measurements_lost": float(down.lost),
        }
        clock = self.clock
        if clock is not None:
            t = self.time_of(self._last_step)
            out["clock_offset_estimate_ms"] = clock.estimator.offset_s(t) * 1e3
            out["clock_drift_estimate_ppm"] = clock.estimator.drift_ppm
            out["clock_error_ms"] = clock.error_s(t) * 1e3
        return out
