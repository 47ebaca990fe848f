"""The robot process: the MuJoCo plant paced to the wall clock, talking UDP (``docs/net.md``).

The physics steps at the plant's 1 ms, each step started when the robot's clock reaches its due
time (a ``select`` on the socket is the wait, so a datagram is taken, and time-stamped, the
moment it arrives); steps that are overdue are done at once, as one chunk, with the command in
force at the chunk's start. A step's *lateness* is the robot-clock time at which it started
minus its due time. The playout (:class:`~needlebot.link.Playout`) applies each plan row at
its planned time on the robot's clock; the encoders are read and sent every measurement period.
The watchdog decelerates the motors to rest (:mod:`needlebot.net.hold`) when no valid command
has arrived for ``watchdog_ms`` and resumes with the first packet received after that; an
EMERGENCY holds at once until a new session. The robot's clock is the machine's monotonic clock
with an optional offset and drift (:class:`RobotClock`), so that the two processes do not share
one. With imaging, a tip image is taken every imaging period and sent after the imaging delay
(:class:`~needlebot.net.imaging.RobotImaging`).
"""

from __future__ import annotations

import math
import select
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from needlebot.core.errors import UserError
from needlebot.link import ChannelParams, CommandPacket, Playout, PlayoutParams
from needlebot.loop.params import ImagingParams
from needlebot.net.guard import PacketGuard
from needlebot.net.hold import HoldRamp, hold_deceleration_rad_s2
from needlebot.net.imaging import RobotImaging
from needlebot.net.impair import Impairment
from needlebot.net.realtime import enter_realtime
from needlebot.net.robot_log import RobotRecord
from needlebot.net.udp import bind_udp, receive_all
from needlebot.net.wire import (
    TO_ROBOT,
    Command,
    Header,
    Hello,
    Measurement,
    PacketType,
    SyncReply,
    encode,
)
from needlebot.plant import Plant
from needlebot.plant.params import PlantParams, SensorParams

#: SCHED_FIFO priority of the robot process (above the controller's: the physics is paced).
ROBOT_PRIORITY = 20
#: Misalignment (s) of the physics grid with the planned rows that is left as it is.
_PHASE_TOL_S = 0.1e-3


class RobotClock:
    """The robot's clock (s): the machine's monotonic clock, ``offset_ms`` ahead and running
    ``drift_ppm`` fast from the moment it is made."""

    def __init__(self, offset_ms: float = 0.0, drift_ppm: float = 0.0) -> None:
        if not (math.isfinite(offset_ms) and abs(offset_ms) <= 1e6):
            raise UserError(f"--clock-offset-ms must be within +-1e6 ms, got {offset_ms!r}")
        if not (math.isfinite(drift_ppm) and abs(drift_ppm) <= 1e4):
            raise UserError(f"--clock-drift-ppm must be within +-10000 ppm, got {drift_ppm!r}")
        self.offset_s = offset_ms * 1e-3
        self.rate = drift_ppm * 1e-6
        self._m0 = time.monotonic()

    def now(self) -> float:
        """The robot's time (s)."""
        return self.of_monotonic(time.monotonic())

    def of_monotonic(self, m_s: float) -> float:
        """The robot's time (s) at the machine's monotonic time ``m_s``."""
        return m_s + self.offset_s + self.rate * (m_s - self._m0)


@dataclass(frozen=True)
class RobotParams:
    """One robot process.

    Attributes:
        host, port: the UDP address to listen on (port 0: any free one).
        watchdog_ms: hold after this long without a valid command (ms), 10..10000.
        clock_offset_ms, clock_drift_ppm: the robot's clock against the machine's.
        duration_s: stop after this long (s), or None: run until SIGTERM.
        downlink: the impairment of the robot's outgoing datagrams.
        seed: seed of the impairment and the encoder noise.
        playout: the robot's playout buffer.
        lateness_limit_ms: a step that starts later than this is counted late (ms).
        realtime: ask for the SCHED_FIFO real-time scheduling class (kept as it is when the
            system refuses).
        imaging: the tip images sent to the controller (when ``enabled``); the period and the
            delay are rounded to whole physics steps.
    """

    host: str = "127.0.0.1"
    port: int = 0
    watchdog_ms: float = 500.0
    clock_offset_ms: float = 0.0
    clock_drift_ppm: float = 0.0
    duration_s: float | None = None
    downlink: ChannelParams = field(default_factory=ChannelParams)
    seed: int = 0
    playout: PlayoutParams = field(default_factory=lambda: PlayoutParams(mode="playout"))
    lateness_limit_ms: float = 1.0
    realtime: bool = True
    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    imaging: ImagingParams = field(default_factory=ImagingParams)

    def __post_init__(self) -> None:
        if not 10.0 <= self.watchdog_ms <= 10000.0:
            raise UserError(f"--watchdog-ms must be in 10..10000, got {self.watchdog_ms:g}")
        if self.duration_s is not None and not 0 < self.duration_s <= 86400:
            raise UserError(f"--duration-s must be in (0, 86400] s, got {self.duration_s:g}")
        if not 0 <= self.port <= 65535:
            raise UserError(f"port {self.port} is outside 0..65535")


class Robot:
    """The robot process's state; :meth:`run` is its loop."""

    def __init__(self, params: RobotParams, sock: socket.socket | None = None) -> None:
        self.params = params
        self.clock = RobotClock(params.clock_offset_ms, params.clock_drift_ppm)
        self.plant = Plant(params=params.plant, sensors=params.sensors, seed=params.seed)
        self.dt = self.plant.timestep_s
        self.sock = sock if sock is not None else bind_udp(params.host, params.port)
        self.address = self.sock.getsockname()[:2]
        t = self.clock.now()
        self.out = Impairment(params.downlink, params.seed, t)
        self.guard = PacketGuard()
        self.decel = hold_deceleration_rad_s2(params.plant)
        self.record = RobotRecord()
        img = params.imaging
        self.imaging = RobotImaging(img, self.dt, params.seed) if img.enabled else None
        self.sessions = 0
        self.emergencies = 0
        self.watchdog_holds = 0
        self._new_session(0, None, self.plant.blocks_m(), 0.01, t)
        self._streaming = False

    # ------------------------------------------------------------------ session
    def _new_session(
        self, session: int, peer: tuple[str, int] | None, q0: np.ndarray, period: float, t: float
    ) -> None:
        self.plant.reset(q0)
        self.session, self.peer, self.period_s = session, peer, period
        self.playout = Playout(self.params.playout)
        self._sent_ctrl: dict[int, float] = {}
        self.guard.reset()
        self.t0 = t  # robot time of physics step 0
        self.steps = 0
        self.next_meas = 0  # physics step of the next measurement
        self.meas_seq = 0
        self.reply_seq = 0
        self.image_seq = 0
        if self.imaging is not None:
            self.imaging.reset()
        self.last_command_s = t
        self.hold: HoldRamp | None = None
        self.hold_kind = 0
        self.resume_after_seq = -1
        self.u = self.plant.motor_angles_rad()
        self.prev_angles = self.u.copy()
        self.plant.set_command(self.u)
        self._streaming = peer is not None
        self.record.start_session(t)

    # ------------------------------------------------------------------ packets
    def _drain(self) -> None:
        for data, addr, arrival in receive_all(self.sock):
            self._handle(data, addr, self.clock.of_monotonic(arrival))

    def _handle(self, data: bytes, addr: tuple[str, int], t: float) -> None:
        packet = self.guard.open(data)
        if packet is None:
            return
        header, body = packet
        if header.type == PacketType.HELLO:
            assert isinstance(body, Hello)
            if header.session == self.session and addr == self.peer:
                return  # the session's own HELLO again
            live = self._streaming and self.hold_kind == 0
            if live and t - self.last_command_s <= self.watchdog_s:
                self.guard.drop("foreign")  # a live session is never taken over
                return
            self.sessions += 1
            self._new_session(header.session, addr, body.q0_m, body.period_s, t)
            return
        if not self.guard.admit(header, addr, self.session, self.peer, TO_ROBOT):
            return
        if header.type == PacketType.SYNC_REQUEST:
            reply = SyncReply(header.sent_s, t)
            self._send(PacketType.SYNC_REPLY, self.reply_seq, self.clock.now(), reply)
            self.reply_seq += 1
        elif header.type == PacketType.COMMAND:
            assert isinstance(body, Command)
            self._command(header, body, t)
        elif header.type == PacketType.EMERGENCY:
            self._start_hold(t, 2)
            self.emergencies += 1
        elif header.type == PacketType.BYE:
            self._start_hold(t, 3)
            self._streaming = False

    def _command(self, header: Header, body: Command, t: float) -> None:
        if self.hold_kind == 2 or not self._streaming:
            return  # after an EMERGENCY or a BYE only a new session moves the robot
        off = body.offset_s
        apply_s = None if math.isnan(body.apply_robot_s) else body.apply_robot_s
        # the playout runs on the robot's clock: the sender's time by the sender's estimate
        sent = header.sent_s + off
        packet = CommandPacket(header.seq, sent, body.rows_rad, body.period_s, apply_s)
        self.playout.receive(packet, t)
        if apply_s is not None:
            self._phase_to(apply_s)
        self._sent_ctrl[header.seq] = header.sent_s  # echoed back in the sender's own clock
        if len(self._sent_ctrl) > 256:
            for seq in sorted(self._sent_ctrl)[:128]:
                del self._sent_ctrl[seq]
        self.record.rx = (header.seq, header.sent_s, t)
        self.last_command_s = t
        if self.hold_kind == 1 and self.resume_after_seq < 0:
            self.resume_after_seq = header.seq

    def _phase_to(self, t_s: float) -> None:
        """Delay the physics grid by less than a step so that a step starts at ``t_s`` (robot
        time): the planned rows then take effect on time, not up to a step late. The grid moves
        only forward (no step is made late by it)."""
        shift = (t_s - self.t0) % self.dt
        if _PHASE_TOL_S < shift < self.dt - _PHASE_TOL_S:
            self.t0 += shift

    def _send(self, kind: PacketType, seq: int, t: float, body: object) -> None:
        if self.peer is not None:
            data = encode(kind, self.session, seq, t, body)  # type: ignore[arg-type]
            self.out.send(self.sock, t, data, self.peer)

    # ------------------------------------------------------------------ holds
    def _start_hold(self, t: float, kind: int) -> None:
        if self.hold_kind == 2:
            return
        angles = self.plant.motor_angles_rad()
        speed = (angles - self.prev_angles) / self.dt
        decel = math.inf if kind == 2 else self.decel
        self.hold = HoldRamp(t, angles, speed, decel)
        if kind == 1:
            self.watchdog_holds += 1
        self.hold_kind = kind
        self.resume_after_seq = -1

    def _command_at(self, t: float) -> np.ndarray:
        """The command (4,) rad in force for the step starting at robot time ``t``."""
        armed = self.hold_kind == 0 and self._streaming and self.record.rx[0] >= 0
        if armed and t - self.last_command_s > self.watchdog_s:
            self._start_hold(t, 1)
        playout_u = self.playout.command_at(t)
        if self.hold_kind == 1 and self.resume_after_seq >= 0:
            if self.playout.in_force[0] >= self.resume_after_seq:
                self.hold, self.hold_kind = None, 0  # a packet received after the hold is in force
        if self.hold is not None:
            return self.hold.command_at(t)
        return playout_u if playout_u is not None else self.u

    @property
    def watchdog_s(self) -> float:
        return self.params.watchdog_ms * 1e-3

    # ------------------------------------------------------------------ physics
    def _measure(self, t: float) -> None:
        enc, blocks, tip = self.plant.sample()
        self.playout.command_at(t)
        seq_row = self.playout.in_force
        m = self.playout.measurement(self.meas_seq, t, enc)
        rx_seq, rx_sent, rx_at = self.record.rx
        body = Measurement(
            enc, blocks, tip, seq_row[0], seq_row[1],
            self._sent_ctrl.get(seq_row[0], math.nan), m.cmd_applied_s,
            rx_seq, rx_sent, rx_at, self.hold_kind, self.watchdog_holds,
            self.record.late_steps, self.record.steps,
        )  # fmt: skip
        if self._streaming:
            self._send(PacketType.MEASUREMENT, self.meas_seq, t, body)
            self.meas_seq += 1
        self.record.sample(t, time.monotonic(), enc, blocks, tip, self.u, self.hold_kind)

    def _image(self, t: float) -> int:
        """Take the image of this step if it is one's, send those due; the next step at which
        the imaging has something to do."""
        assert self.imaging is not None
        if self._streaming and self.imaging.captures(self.steps):
            self.imaging.capture(self.steps, t, self.plant.tip_m(), self.plant.blocks_m())
        for image in self.imaging.due(self.steps):
            if self._streaming:
                self._send(PacketType.IMAGE, self.image_seq, t, image)
                self.image_seq += 1
        return self.imaging.next_step(self.steps)

    def _step_due(self, now: float) -> None:
        """Do the physics steps due by ``now`` (robot time) as one chunk."""
        due = self.t0 + self.steps * self.dt
        if self.steps == self.next_meas:
            self._measure(due)
            self.next_meas += max(int(round(self.period_s / self.dt)), 1)
        until = self.next_meas if self.imaging is None else min(self.next_meas, self._image(due))
        n = max(int((now - due) / self.dt) + 1, 1)
        n = min(n, until - self.steps)
        self.record.lateness(now - due, n, self.dt, self.params.lateness_limit_ms * 1e-3)
        u = self._command_at(due)
        if not np.array_equal(u, self.u):
            self.u = u
            self.plant.set_command(u)
        self.prev_angles = self.plant.motor_angles_rad()
        self.plant.step(n)
        self.steps += n

    def run(self) -> dict:
        """Serve until SIGTERM (KeyboardInterrupt) or ``duration_s``; the summary."""
        self.scheduler = enter_realtime(ROBOT_PRIORITY, self.params.realtime)
        self.t0 = self.clock.now()  # the physics starts now (the set-up is not a late step)
        end = None if self.params.duration_s is None else self.clock.now() + self.params.duration_s
        try:
            while end is None or self.clock.now() < end:
                now = self.clock.now()
                due = self.t0 + self.steps * self.dt
                flush = self.out.next_due_s()
                wake = due if flush is None else min(due, flush)
                if wake > now:
                    ready, _, _ = select.select([self.sock], [], [], wake - now)
                    if ready:
                        self._drain()
                    self.out.flush(self.sock, self.clock.now())
                    continue
                self._drain()
                self.out.flush(self.sock, now)
                if now >= due:
                    self._step_due(now)
        except KeyboardInterrupt:
            pass
        finally:
            self.sock.close()
            if self.imaging is not None:
                self.imaging.close()
        return self.summary()

    def summary(self) -> dict:
        """What the robot reports when it stops."""
        out = {
            "address": f"{self.address[0]}:{self.address[1]}",
            "clock_offset_ms": self.params.clock_offset_ms,
            "clock_drift_ppm": self.params.clock_drift_ppm,
            "clock_offset_at_stop_ms": (self.clock.now() - time.monotonic()) * 1e3,
            "sessions": self.sessions,
            "scheduler": getattr(self, "scheduler", "SCHED_OTHER"),
            "watchdog_holds": self.watchdog_holds,
            "emergency_stops": self.emergencies,
            "packets": {"sent": self.out.sent, "lost": self.out.lost, **self.guard.counts()},
            "images_captured": 0 if self.imaging is None else self.imaging.captured,
        }
        out.update(self.record.lateness_summary())
        return out
