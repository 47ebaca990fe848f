"""The controller process: a controller at Ts on its own wall clock, the robot over UDP.

The controller's clock is the machine's monotonic clock. A session starts with HELLO (the
robot resets its plant at rest at the reference's first row) and ``sync_warmup_s`` of clock
exchanges; then at every control instant the controller sends an NTP-style SYNC_REQUEST, hands
the newest measurement (its echoes turned into the controller's clock by the clock estimate,
:class:`~needlebot.net.clock.ClockEstimator`) to the controller and sends the returned command
or plan, its application time turned into the robot's clock. Times given to the controller are
seconds from the first logged instant, as in the simulated loop (negative in the lead-in). The
robot's tip images (when it sends them) reach the controller as ``Measurement.tip_m`` at the
first instant after they arrive (:class:`~needlebot.net.imaging.ImageInbox`).
"""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from needlebot.controllers.base import Controller, LinkEcho, Measurement, PlanningController
from needlebot.core.errors import RunError
from needlebot.link import ChannelParams
from needlebot.net.clock import ClockEstimator
from needlebot.net.controller_log import ControllerRecord
from needlebot.net.guard import PacketGuard
from needlebot.net.imaging import ImageInbox
from needlebot.net.impair import Impairment
from needlebot.net.realtime import enter_realtime
from needlebot.net.udp import bind_udp, receive_all
from needlebot.net.wire import (
    TO_CONTROLLER,
    Command,
    Hello,
    Image,
    PacketType,
    SyncReply,
    encode,
)
from needlebot.net.wire import Measurement as WireMeasurement

#: SCHED_FIFO priority of the controller process (below the robot's).
CONTROLLER_PRIORITY = 10
#: Time (s) a control instant waits past the 95th percentile of the readings' arrival (the
#: robot's grid may move by up to a physics step to meet the planned rows).
_ALIGN_MARGIN_S = 1.5e-3


@dataclass(frozen=True)
class ControllerParams:
    """One controller process.

    Attributes:
        robot: the robot's UDP address (host, port).
        ts_s: control period (s).
        duration_s: logged run length (s), after ``lead_in_s``.
        lead_in_s: time (s) run before t = 0 with the reference held at its first row.
        uplink: the impairment of the controller's outgoing datagrams.
        seed: seed of the impairment.
        sync_warmup_s: clock exchanges before the first control instant (s).
        connect_timeout_s: give up when the robot has not answered a HELLO by then (s).
        emergency_at_s: send an EMERGENCY stop at this run time (s), or None.
        live_reference: every preview row is the current reference row.
        clock_asymmetry_ms: the uplink's minimum one-way delay minus the downlink's (ms), when
            known (a calibration: without it half of it stays in the clock offset estimate).
        realtime: ask for the SCHED_FIFO class (kept as it is when the system refuses).
    """

    robot: tuple[str, int]
    ts_s: float = 0.01
    duration_s: float = 2.0
    lead_in_s: float = 0.0
    uplink: ChannelParams = field(default_factory=ChannelParams)
    seed: int = 0
    sync_warmup_s: float = 0.5
    connect_timeout_s: float = 5.0
    emergency_at_s: float | None = None
    live_reference: bool = False
    clock_asymmetry_ms: float = 0.0
    realtime: bool = True


#: A live reference: (run time tau_k (s, from t = 0), preview rows n) -> (n, 4) block rows (m).
ReferenceSource = Callable[[float, int], np.ndarray]


class NetController:
    """Drive a robot process with ``controller`` along ``reference_m`` (N, 4) (m, one row per
    Ts, held past its end); ``m_per_rad`` the lead screw's (m/rad), ``q0_m`` (4,) the start
    (default: the first row).

    ``reference_source``: a live reference, asked at every control instant for the preview
    rows (it replaces ``reference_m`` from t = 0 on; the lead-in holds ``q0_m``). From another
    thread, :meth:`emergency` sends EMERGENCY at the next control instant and :meth:`stop`
    ends the session there (its BYE as at its end).
    """

    def __init__(
        self,
        controller: Controller,
        reference_m: np.ndarray,
        params: ControllerParams,
        m_per_rad: float,
        q0_m: np.ndarray | None = None,
        reference_source: ReferenceSource | None = None,
    ) -> None:
        self.ctrl = controller
        self.reference_source = reference_source
        self._emergency_now = threading.Event()
        self._stop_now = threading.Event()
        if hasattr(controller, "background_builds"):
            controller.background_builds = True  # no build may stall a period
        self.m_per_rad = float(m_per_rad)
        self.params = params
        self.ts = params.ts_s
        self.n_lead = int(round(params.lead_in_s / self.ts))
        self.n = int(round(params.duration_s / self.ts)) + 1 + self.n_lead
        self.preview = max(int(getattr(controller, "preview_steps", 1)), 1)
        ref = np.asarray(reference_m, dtype=float)
        total = self.n + self.preview
        ref = np.vstack([np.repeat(ref[:1], self.n_lead, 0), ref])
        if len(ref) < total:
            ref = np.vstack([ref, np.repeat(ref[-1:], total - len(ref), 0)])
        self.ref = ref
        self.q0 = ref[0] if q0_m is None else np.asarray(q0_m, dtype=float)
        self.sock = bind_udp("", 0)
        self.robot = (socket.gethostbyname(params.robot[0]), int(params.robot[1]))
        self.session = int.from_bytes(os.urandom(4), "big") or 1
        self.out = Impairment(params.uplink, params.seed, time.monotonic())
        self.clock = ClockEstimator(asymmetry_ms=params.clock_asymmetry_ms)
        self.guard = PacketGuard()
        self.record = ControllerRecord(self.n - self.n_lead)
        self.seq = {kind: 0 for kind in PacketType}
        # the newest measurement: (arrival, seq, robot send time, body)
        self.newest: tuple[float, int, float, WireMeasurement] | None = None
        self.meas_seqs: set[int] = set()
        self.images = ImageInbox()
        self.origin = 0.0  # controller clock of t = 0
        self.running = False
        self.prepared: list[int] = []
        self.scheduler = "SCHED_OTHER"
        self._downlink: list[float] = []  # the warm-up's reading ages (s)

    # ------------------------------------------------------------------ from other threads
    def emergency(self) -> None:
        """Send EMERGENCY at the next control instant (within one Ts, before its command)."""
        self._emergency_now.set()

    def stop(self) -> None:
        """End the session at the next control instant."""
        self._stop_now.set()

    # ------------------------------------------------------------------ wire
    def _send(self, kind: PacketType, body: object = None) -> None:
        now = time.monotonic()
        data = encode(kind, self.session, self.seq[kind], now, body)  # type: ignore[arg-type]
        self.seq[kind] += 1
        self.out.send(self.sock, now, data, self.robot)

    def _wait_until(self, t_s: float) -> None:
        """Take datagrams and flush the impairment until the controller's clock reaches t_s."""
        while True:
            now = time.monotonic()
            if now >= t_s:
                self._drain()
                self.out.flush(self.sock, now)
                return
            due = self.out.next_due_s()
            wake = t_s if due is None else min(t_s, due)
            ready, _, _ = select.select([self.sock], [], [], max(wake - now, 0.0))
            if ready:
                self._drain()
            self.out.flush(self.sock, time.monotonic())

    def _drain(self) -> None:
        for data, addr, arrival in receive_all(self.sock):
            self._handle(data, addr, arrival)

    def _handle(self, data: bytes, addr: tuple[str, int], t: float) -> None:
        packet = self.guard.open(data)
        if packet is None:
            return
        header, body = packet
        if not self.guard.admit(header, addr, self.session, self.robot, TO_CONTROLLER):
            return
        if header.type == PacketType.SYNC_REPLY:
            assert isinstance(body, SyncReply)
            self.clock.add(body.t1_ctrl_s, body.t2_s, header.sent_s, t)
            return
        if header.type == PacketType.IMAGE:
            assert isinstance(body, Image)
            if self.running:  # the warm-up's images are not the run's
                captured = self._tau(self.clock.to_controller(body.captured_s))
                self.images.receive(header.seq, body, captured, self._tau(t))
            return
        assert isinstance(body, WireMeasurement)
        self.meas_seqs.add(header.seq)
        if self.running:  # the warm-up's samples are not the run's
            t_s = self._tau(self.clock.to_controller(header.sent_s))
            self.record.received(t_s, header.sent_s, body)
        if self.newest is None or header.seq > self.newest[1]:
            self.newest = (t, header.seq, header.sent_s, body)

    def _tau(self, t_ctrl_s: float) -> float:
        return t_ctrl_s - self.origin

    def _echo(self) -> tuple[np.ndarray, LinkEcho] | None:
        if self.newest is None:
            return None
        arrival, seq, sent, m = self.newest
        to_c = self.clock.to_controller
        tau = self._tau
        echo = LinkEcho(
            seq, tau(to_c(sent)), tau(arrival), m.cmd_seq, m.cmd_row,
            tau(m.cmd_sent_ctrl_s), tau(to_c(m.cmd_applied_s)), m.rx_seq,
            tau(m.rx_sent_ctrl_s), tau(to_c(m.rx_received_s)),
        )  # fmt: skip
        return m.encoders_m, echo

    # ------------------------------------------------------------------ run
    def _connect(self) -> None:
        """HELLO until the robot streams, then the clock warm-up."""
        deadline = time.monotonic() + self.params.connect_timeout_s
        hello = Hello(self.q0, self.ts)
        while self.newest is None:
            if time.monotonic() > deadline:
                host, port = self.params.robot
                raise RunError(
                    f"no robot answered at {host}:{port} within {self.params.connect_timeout_s:g} s"
                )
            self._send(PacketType.HELLO, hello)
            self._send(PacketType.SYNC_REQUEST)
            self._wait_until(time.monotonic() + 0.05)
        hold = Command(self.q0[None, :] / self.m_per_rad, self.ts, math.nan, 0.0)
        uplink: dict[int, float] = {}
        worker: threading.Thread | None = None
        end = time.monotonic() + self.params.sync_warmup_s
        while time.monotonic() < end or (worker is not None and worker.is_alive()):
            self._send(PacketType.SYNC_REQUEST)
            # commands that hold the start: the robot's echoes of them give the uplink delay
            self._send(PacketType.COMMAND, hold._replace(offset_s=self.clock.offset_s(end)))
            self._wait_until(time.monotonic() + self.ts)
            m = self.newest[3] if self.newest is not None else None
            if self.newest is not None and self.clock.ready:
                arrival, _, sent, _ = self.newest
                self._downlink.append(arrival - self.clock.to_controller(sent))
            if m is not None and m.rx_seq >= 0 and self.clock.ready:
                uplink[m.rx_seq] = self.clock.to_controller(m.rx_received_s) - m.rx_sent_ctrl_s
            if worker is None and time.monotonic() >= end:
                worker = self._prepare(list(uplink.values()))
        if worker is not None:
            worker.join()

    def _aligned_origin(self, t_s: float) -> float:
        """A time at or after ``t_s`` (controller clock) whose control instants fall just after
        the robot's readings arrive (the robot samples on its own clock: without this, a
        reading would be up to a period older than the instant that uses it)."""
        if self.newest is None or not self._downlink:
            return t_s
        sample_s = self.clock.to_controller(self.newest[2])
        lag = float(np.quantile(self._downlink, 0.95)) + _ALIGN_MARGIN_S
        phase = (t_s - sample_s - lag) % self.ts
        return t_s + (self.ts - phase if phase > 0 else 0.0)

    def _prepare(self, uplink_s: list[float]) -> threading.Thread | None:
        """Let a controller that builds per-delay parts (``prepare(delays_s)``) build those of
        the uplink delays seen in the warm-up, in a thread, while the warm-up goes on: built
        later, mid-run, they would stall the control period."""
        prepare = getattr(self.ctrl, "prepare", None)
        if prepare is None or not uplink_s:
            return None
        lo, hi = float(np.min(uplink_s)), float(np.max(uplink_s))
        # a margin of two periods above: the run's own samples reach further than the warm-up's
        periods = np.arange(math.floor(lo / self.ts), math.ceil(hi / self.ts) + 3)
        self.prepared = [int(p) for p in periods]
        delays = periods * self.ts
        worker = threading.Thread(target=prepare, args=(delays.tolist(),), daemon=True)
        worker.start()
        return worker

    def run(self, on_start: Callable[[], None] | None = None) -> dict:
        """The whole session (``on_start`` called when the control loop starts); the run's
        figures."""
        stopped = None
        self.scheduler = enter_realtime(CONTROLLER_PRIORITY, self.params.realtime)
        try:
            self._connect()
            self.origin = self._aligned_origin(time.monotonic() + self.ts + self.n_lead * self.ts)
            self.running = True
            if on_start is not None:
                on_start()
            self._loop()
        except KeyboardInterrupt:
            stopped = "interrupted (SIGINT/SIGTERM)"
        finally:
            for _ in range(3):  # the robot holds after a BYE; three against loss
                self._send(PacketType.BYE)
            self.out.flush(self.sock, math.inf)
            self.sock.close()
        return self._summary(stopped)

    def _loop(self) -> None:
        ctrl, ts, n_lead = self.ctrl, self.ts, self.n_lead
        planner = isinstance(ctrl, PlanningController)
        emergency = self.params.emergency_at_s
        for k in range(self.n):
            tau_k = (k - n_lead) * ts
            self._wait_until(self.origin + tau_k)
            if self._emergency_now.is_set():
                self._emergency_now.clear()
                self._send(PacketType.EMERGENCY)
                self.out.flush(self.sock, time.monotonic())
            if self._stop_now.is_set():
                break
            self._send(PacketType.SYNC_REQUEST)
            got = self._echo()
            assert got is not None
            blocks, echo = got
            blocks_m = np.asarray(blocks, dtype=float).copy()
            meas = Measurement(tau_k, blocks_m, self.images.take(tau_k), echo)
            rows = self._rows(k, tau_k)
            t0 = time.perf_counter()
            if k == 0:
                ctrl.reset(meas, self.q0 / self.m_per_rad)
            u = np.asarray(ctrl.step(meas, rows), dtype=float).copy()
            solve = time.perf_counter() - t0
            if planner:
                assert isinstance(ctrl, PlanningController)
                plan = np.asarray(ctrl.plan_rad(), dtype=float)
                delay = ctrl.apply_delay_s
                apply_s = math.nan if delay is None else tau_k + float(delay)
            else:
                plan, apply_s = u[None, :], math.nan
            if not np.isfinite(plan).all():
                raise RunError(f"controller returned a non-finite command at t = {tau_k:.3f} s")
            now = time.monotonic()
            apply_robot = self.clock.to_robot(self.origin + apply_s)
            self._send(PacketType.COMMAND, Command(plan, ts, apply_robot, self.clock.offset_s(now)))
            if k >= n_lead:
                self.record.instant(k - n_lead, tau_k, rows[0], u, blocks, solve, self.newest)
            if emergency is not None and tau_k >= emergency:
                self._send(PacketType.EMERGENCY)
                emergency = None

    def _rows(self, k: int, tau_k: float) -> np.ndarray:
        """The preview rows (preview, 4) (m) of instant ``k`` at run time ``tau_k``."""
        if self.reference_source is not None and k >= self.n_lead:
            rows = np.asarray(self.reference_source(tau_k, self.preview), dtype=float)
            if rows.shape != (self.preview, 4) or not np.isfinite(rows).all():
                raise RunError(f"the live reference gave rows of shape {rows.shape} or non-finite")
            return rows
        if self.params.live_reference:
            return np.repeat(self.ref[k : k + 1], self.preview, 0)
        return self.ref[k : k + self.preview]

    def _summary(self, stopped: str | None) -> dict:
        seqs = self.meas_seqs
        gaps = (max(seqs) - min(seqs) + 1 - len(seqs)) if seqs else 0
        out = {
            "clock_offset_estimate_ms": self.clock.offset_s(time.monotonic()) * 1e3,
            "clock_drift_estimate_ppm": self.clock.drift_ppm,
            "clock_min_rtt_ms": self.clock.min_rtt_s * 1e3 if self.clock.ready else None,
            "clock_exchanges": self.clock.samples,
            "packets": {
                "sent": self.out.sent,
                "lost": gaps,
                "impairment_lost": self.out.lost,
                **self.guard.counts(),
            },
            "stopped_early": stopped,
            "origin_monotonic_s": self.origin,
            "scheduler": self.scheduler,
            "prepared_delay_periods": self.prepared,
            "imaging": self.images.summary(),
        }
        out.update(self.record.robot_status())
        return out
