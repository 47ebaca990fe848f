"""The networked robot behind the OpenIGTLink server: a running ``needlebot robot`` process
driven over UDP by :class:`~needlebot.net.controller.NetController`, with the same commands as
the in-process :class:`~needlebot.igtl.robot.RealTimeRobot` (the workphases' ``RobotPort``).

There is no physics here: the plant steps in the robot process. This side keeps the reference
trajectory (:mod:`.motion`, on the machine's monotonic clock) that the controller reads live at
every control instant, and the robot's newest reading (its true blocks and physics tip) as the
pose for CURRENT_POSITION. EMERGENCY is the wire's EMERGENCY packet (sent at the next control
instant); the robot then ignores commands until a new session, so leaving the emergency (START_UP)
ends the session and starts a new one (HELLO) where the robot stands. A session is renewed, at
rest, once past half its length (the controller's log is bounded by it).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

import numpy as np

from needlebot.controllers.base import Controller
from needlebot.core.errors import RunError
from needlebot.igtl.motion import Hold, MotionParams, TargetMotion, Trajectory
from needlebot.igtl.robot import RUN_S, RobotSample
from needlebot.kinematics import Geometry
from needlebot.net.controller import ControllerParams, NetController

log = logging.getLogger(__name__)

#: A robot silent this long (s) is reported failed (the workphases say HARDWARE_FAILURE).
SILENCE_S = 0.5
#: The wire's ``holding`` value of a robot held by an EMERGENCY.
HOLDING_EMERGENCY = 2


class NetRobot(TargetMotion):
    """A robot process at ``address`` (host, port) driven by ``controller`` at ``ts_s``.

    Args:
        controller: a registry controller built for the robot's plant.
        address: the robot's UDP address.
        geometry: the robot's kinematics; ``m_per_rad``: its lead screw (m/rad).
        motion: move speed, stop deceleration, in-position band.
        run_s: the length of one session (s); renewed at rest from half of it.
    """

    def __init__(
        self,
        controller: Controller,
        address: tuple[str, int],
        geometry: Geometry,
        m_per_rad: float,
        ts_s: float = 0.01,
        motion: MotionParams | None = None,
        run_s: float = RUN_S,
        connect_timeout_s: float = 5.0,
    ) -> None:
        self.controller, self.address, self.geometry = controller, address, geometry
        self.m_per_rad, self.ts_s, self.run_s = float(m_per_rad), ts_s, run_s
        self.motion = motion if motion is not None else MotionParams()
        self.connect_timeout_s = connect_timeout_s
        self._lock = threading.Lock()
        self._ticked = threading.Condition(self._lock)
        self._traj: Trajectory = Hold(np.zeros(4))
        self._target_tip: np.ndarray | None = None
        self._in_band_since: float | None = None
        self.in_position = False
        self.reached = False
        self.failure: str | None = None
        self.history: deque[RobotSample] = deque(maxlen=400)
        self.history.append(RobotSample(time.time(), 0.0, np.zeros(4), np.full(3, np.nan),
                                        geometry.direction(np.zeros(4))))  # fmt: skip
        #: the robot's newest ``holding`` (0 none, 1 watchdog, 2 EMERGENCY, 3 after BYE)
        self.robot_holding = 0
        self.sessions = 0
        self.emergency_sim_s = float("nan")
        self._held = False
        self._net: NetController | None = None
        self._closed = threading.Event()
        self._released = threading.Event()
        self._started = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ commands
    def move_to(self, q_m: np.ndarray, tip_target_m: np.ndarray) -> float:
        """Start a move to block coordinates ``q_m`` (4,) whose tip is ``tip_target_m`` (3,)
        (m); returns the move's duration (s)."""
        with self._lock:
            return self._move_at(time.monotonic(), q_m, tip_target_m)

    def stop(self) -> None:
        """Decelerate the reference to rest (STOP); the target is dropped."""
        with self._lock:
            self._brake_at(time.monotonic())

    def emergency(self) -> None:
        """The wire's EMERGENCY (at the next control instant): the robot holds its motors."""
        with self._lock:
            self._held = True
            self._released.clear()
            self.emergency_sim_s = self.history[-1].sim_s
            self._traj = Hold(self.history[-1].blocks_m)
            self._target_tip = None
            if self._net is not None:
                self._net.emergency()

    def release(self) -> None:
        """Leave an emergency hold: a new session, holding where the robot stands."""
        with self._lock:
            if not self._held:
                return
            self._held = False
            self._traj = Hold(self.history[-1].blocks_m)
            if self._net is not None:
                self._net.stop()
            self._released.set()

    @property
    def emergency_held(self) -> bool:
        return self._held

    def latest(self) -> RobotSample:
        with self._lock:
            return self.history[-1]

    def wait_next_sample(self, timeout_s: float) -> RobotSample:
        """The next control instant's reading (waiting up to ``timeout_s``), or the newest."""
        with self._ticked:
            newest = self.history[-1]
            self._ticked.wait_for(lambda: self.history[-1] is not newest, timeout_s)
            return self.history[-1]

    def moving(self) -> bool:
        """The reference is still changing (a move or a stop under way)."""
        with self._lock:
            return time.monotonic() < self._traj.end_s

    # ------------------------------------------------------------------ sessions
    def start(self) -> None:
        """Start the sessions' thread and wait for the first session's control loop."""
        self._thread = threading.Thread(target=self._run, name="needlebot-net", daemon=True)
        self._thread.start()
        if not self._started.wait(self.connect_timeout_s + 5.0) or self.failure is not None:
            self.close()
            host, port = self.address
            raise RunError(
                f"the robot at {host}:{port} is not driven: {self.failure or 'no start'}"
            )
        self.wait_next_sample(1.0)  # the first reading: the pose is the robot's from now on

    def close(self) -> None:
        self._closed.set()
        self._released.set()
        with self._lock:
            if self._net is not None:
                self._net.stop()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _session(self, q0_m: np.ndarray) -> NetController:
        params = ControllerParams(
            robot=self.address,
            ts_s=self.ts_s,
            duration_s=self.run_s,
            connect_timeout_s=self.connect_timeout_s,
            realtime=False,  # threads of the server's process: its scheduling is left alone
        )
        return NetController(
            self.controller, q0_m[None, :], params, self.m_per_rad, q0_m, self._rows
        )

    def _run(self) -> None:
        try:
            while not self._closed.is_set():
                with self._lock:
                    q0 = self.history[-1].blocks_m.copy()
                    net = self._net = self._session(q0)
                    self.sessions += 1
                net.run(on_start=self._started.set)
                with self._lock:
                    self._net = None
                if self._held:  # the robot ignores this session now: wait for START_UP
                    self._released.wait()
        except Exception as exc:  # noqa: BLE001 - the server must learn the robot is gone
            self.failure = f"{type(exc).__name__}: {exc}"
            if self._started.is_set():  # mid-service: the log says why; at start, start() does
                log.exception("the networked robot's session failed; the workphases report it")
            self._started.set()

    def _rows(self, tau_s: float, n: int) -> np.ndarray:
        """The controller's live reference: ``n`` preview rows (n, 4) (m) from now; records the
        newest reading first (the pose and the in-position band)."""
        with self._lock:
            net = self._net
            assert net is not None
            t = net.origin + tau_s
            if net.newest is not None:
                m = net.newest[3]
                self.robot_holding = int(m.holding)
                blocks = np.asarray(m.blocks_m, dtype=float)
                self.history.append(RobotSample(time.time(), tau_s, blocks,
                                                np.asarray(m.tip_m, dtype=float),
                                                self.geometry.direction(blocks)))  # fmt: skip
                self._update_band(t, self.history[-1].tip_m)
                self._ticked.notify_all()
                silent_s = time.monotonic() - net.newest[0]
                if silent_s > SILENCE_S and self.failure is None:
                    self.failure = f"the robot process sent no reading for {silent_s:.2f} s"
                    log.error("%s; the server reports it", self.failure)
            at_rest = t >= self._traj.end_s + self.motion.settle_s
            if tau_s > self.run_s / 2 and at_rest and not self._held:
                net.stop()  # renewed at rest: the next session starts where the robot is
            return self._traj.positions(t + self.ts_s * np.arange(n))


def make_net_robot(
    address: tuple[str, int],
    controller: str = "pid",
    ts_s: float = 0.01,
    seed: int = 0,
    motion: MotionParams | None = None,
    say: object = None,
) -> NetRobot:
    """The networked robot at ``address``: the registry's ``controller`` built for the default
    plant (its model identified and cached when it needs one), not yet started. The plant built
    here only gives the controller its context and the kinematics; it is never stepped."""
    from needlebot.controllers import registry
    from needlebot.controllers.base import ControlContext
    from needlebot.plant import Plant

    info = registry.info(controller)
    plant = Plant(seed=seed)
    model = None
    if info.needs_model:
        from needlebot.experiment.modelstore import ModelInputs, cached_model

        quiet = say if callable(say) else (lambda msg: None)
        model = cached_model(ModelInputs(), log=quiet)
    ctx = ControlContext.for_plant(plant, ts_s, model, delay_s=None)  # the link's delay: learnt
    ctrl = registry.create(controller, ctx)
    return NetRobot(ctrl, address, plant.geometry, plant.m_per_rad, ts_s, motion)
