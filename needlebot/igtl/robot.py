"""The simulated robot driven in real time: the project's plant and controller stepped one
control period at a time by a thread paced to the wall clock, following a reference trajectory
(:mod:`.motion`) that the server changes (move, decelerating stop, emergency hold).

The loop is the project's :class:`~needlebot.loop.Loop` (one ``step`` per control period),
behind the small :class:`PeriodStepper` interface (:class:`LoopStepper`).
EMERGENCY does not bypass the loop: the controller is wrapped (:class:`HoldSwitch`) so that it
returns the motor angles frozen at the emergency instant, and the drivers get them at once.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from needlebot.controllers.base import Controller, Measurement
from needlebot.igtl.motion import Hold, MotionParams, TargetMotion, Trajectory
from needlebot.kinematics import Geometry
from needlebot.link import preset
from needlebot.loop import Loop, LoopParams
from needlebot.plant import AXES, Plant

log = logging.getLogger(__name__)

#: A wall-clock lag (s) beyond which the pacing gives up catching up and starts afresh.
MAX_LAG_S = 0.25


class PeriodStepper(Protocol):
    """One control period at a time: what the real-time robot needs of the loop."""

    def reset(self, q0_m: np.ndarray) -> None:
        """The plant at rest at ``q0_m`` (4,) (m), the controller reset."""
        ...

    def step(self, reference_m: np.ndarray) -> None:
        """Sample, control with ``reference_m`` (preview rows, 4) (m), advance one period."""
        ...

    @property
    def wants_renewal(self) -> bool:
        """The run is past half its length: renew it (``reset`` where the robot is) at rest."""
        ...


class LoopStepper:
    """The project's :class:`~needlebot.loop.Loop` as an endless real-time stepper: a run of
    ``params.duration_s`` (a bounded log) renewed, at rest, where the robot is once it is past
    half its length (forced at its end); the reference's preview rows written live."""

    def __init__(self, plant: Plant, controller: Controller, params: LoopParams) -> None:
        self.plant, self.controller, self.params = plant, controller, params
        self.loop: Loop | None = None
        self.renewals = 0

    def reset(self, q0_m: np.ndarray) -> None:
        q0 = np.asarray(q0_m, dtype=float)
        self.loop = Loop(self.plant, self.controller, q0[None, :], self.params, q0_m=q0)
        self.loop.reset()

    @property
    def wants_renewal(self) -> bool:
        loop = self.loop
        return loop is None or loop.k > loop.n // 2

    def step(self, reference_m: np.ndarray) -> None:
        loop = self.loop
        if loop is None or loop.k >= loop.n:
            log.warning("the loop's run ended mid-motion: renewed where the robot is")
            self.renewals += 1
            self.reset(self.plant.blocks_m())
            loop = self.loop
            assert loop is not None
        k, rows = loop.k, np.asarray(reference_m, dtype=float)
        if not np.array_equal(loop.reference_m[k], rows[0]):
            loop.hold_reference(rows[0])  # from now on, in the run's log too
        loop.reference_m[k + 1 : k + len(rows)] = rows[1:]  # the preview ahead
        loop.step()


class HoldSwitch:
    """A controller wrapper: the wrapped controller, or, while ``held`` is set, the frozen
    motor angles (rad) it was given (the emergency stop)."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.name = inner.name
        self.preview_steps = int(inner.preview_steps)
        self.held: np.ndarray | None = None
        self._rejoin = False

    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        if self.held is not None:  # a run renewed during an emergency stays held where it is
            self.held = np.asarray(u0_rad, dtype=float).copy()
        self.inner.reset(measurement, u0_rad)

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        if self.held is not None:
            return self.held
        if self._rejoin:  # after a hold: the controller starts afresh where the robot is
            self._rejoin = False
            self.inner.reset(measurement, self._u_rejoin)
        return self.inner.step(measurement, reference_m)

    def hold(self, u_rad: np.ndarray) -> None:
        self.held = np.asarray(u_rad, dtype=float).copy()

    def release(self) -> None:
        if self.held is not None:
            self._u_rejoin, self.held, self._rejoin = self.held, None, True

    def stats(self) -> dict[str, float]:
        return dict(self.inner.stats())


@dataclass(frozen=True)
class RobotSample:
    """The robot at one control instant: wall-clock time (s, ``time.time()``), simulated time
    (s), true block positions (4,) (m), physics tip (3,) (m), needle direction (3,)."""

    wall_s: float
    sim_s: float
    blocks_m: np.ndarray
    tip_m: np.ndarray
    direction: np.ndarray


class RealTimeRobot(TargetMotion):
    """The plant + controller stepped by a thread at the control period, paced to real time.

    Args:
        plant, stepper, controller: the loop (``controller`` is the :class:`HoldSwitch` the
            stepper was built with).
        ts_s: control period (s).
        motion: move speed, stop deceleration, in-position band.
    """

    def __init__(
        self,
        plant: Plant,
        stepper: PeriodStepper,
        controller: HoldSwitch,
        ts_s: float,
        motion: MotionParams | None = None,
    ) -> None:
        self.plant, self.stepper, self.switch = plant, stepper, controller
        self.ts_s, self.motion = ts_s, motion if motion is not None else MotionParams()
        self.geometry: Geometry = plant.geometry
        model = plant.model
        self._filter_adr = model.actuator_actadr[[model.actuator(f"motor_{a}").id for a in AXES]]
        self._lock = threading.Lock()
        self._ticked = threading.Condition(self._lock)
        self._traj: Trajectory = Hold(np.zeros(4))
        self._k = 0
        self._target_tip: np.ndarray | None = None
        self._in_band_since: float | None = None
        self.in_position = False
        self.reached = False
        self.overruns = 0
        self.history: deque[RobotSample] = deque(maxlen=400)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.failure: str | None = None
        #: simulated time (s) of the last emergency stop
        self.emergency_sim_s = float("nan")
        self.stepper.reset(np.zeros(4))
        self._record()

    # ------------------------------------------------------------------ commands
    def move_to(self, q_m: np.ndarray, tip_target_m: np.ndarray) -> float:
        """Start a move to block coordinates ``q_m`` (4,) whose tip is ``tip_target_m`` (3,)
        (m); returns the move's duration (s)."""
        with self._lock:
            self.switch.release()
            return self._move_at(self._k * self.ts_s, q_m, tip_target_m)

    def stop(self) -> None:
        """Decelerate the reference to rest (STOP); the target is dropped."""
        with self._lock:
            self._brake_at(self._k * self.ts_s)

    def emergency(self) -> None:
        """Freeze the motors where they are, now (EMERGENCY): the drivers hold the current
        motor angles from this instant, the controller is bypassed until :meth:`release`."""
        with self._lock:
            self.emergency_sim_s = self._k * self.ts_s
            u = self.plant.motor_angles_rad()
            self.switch.hold(u)
            self.plant.set_checked_command(u)
            # a drive's quick stop: its setpoint filter jumps to the actual angle too (else the
            # filter, still ahead of the rotor, keeps pushing for its time constant)
            has_filter = self._filter_adr >= 0
            self.plant.data.act[self._filter_adr[has_filter]] = u[has_filter]
            self._traj = Hold(self.plant.blocks_m())
            self._target_tip = None

    def release(self) -> None:
        """Leave an emergency hold: the controller takes over, holding where the robot is."""
        with self._lock:
            if self.switch.held is not None:
                self._traj = Hold(self.plant.blocks_m())
                self.switch.release()

    @property
    def emergency_held(self) -> bool:
        return self.switch.held is not None

    def latest(self) -> RobotSample:
        with self._lock:
            return self.history[-1]

    def wait_next_sample(self, timeout_s: float) -> RobotSample:
        """The next control instant's sample (waiting up to ``timeout_s``), or the newest one:
        a stream that sends right after the robot samples sends a fresh pose."""
        with self._ticked:
            newest = self.history[-1]
            self._ticked.wait_for(lambda: self.history[-1] is not newest, timeout_s)
            return self.history[-1]

    def moving(self) -> bool:
        """The reference is still changing (a move or a stop under way)."""
        with self._lock:
            return self._k * self.ts_s < self._traj.end_s

    # ------------------------------------------------------------------ the thread
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="needlebot-robot", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        next_s = time.perf_counter()
        try:
            while not self._stop.is_set():
                self.tick()
                next_s += self.ts_s
                lag = time.perf_counter() - next_s
                if lag > MAX_LAG_S:
                    self.overruns += 1
                    next_s = time.perf_counter()
                elif lag < 0:
                    time.sleep(-lag)
        except Exception as exc:  # noqa: BLE001 - the robot must not die silently
            self.failure = f"{type(exc).__name__}: {exc}"
            log.exception("the robot loop failed; the motors hold")
            self.emergency()

    def tick(self) -> None:
        """One control period (the thread's body; tests may call it directly)."""
        with self._lock:
            n = self.switch.preview_steps
            t = self._k * self.ts_s
            if self.stepper.wants_renewal and t >= self._traj.end_s + self.motion.settle_s:
                self.stepper.reset(self.plant.blocks_m())  # at rest: seamless
            rows = self._traj.positions(t + self.ts_s * np.arange(n))
            self.stepper.step(rows)
            if self.switch.held is not None:  # commands still in flight on a link are void
                self.plant.set_checked_command(self.switch.held)
            self._k += 1
            self._record()
            self._update_band(self._k * self.ts_s, self.history[-1].tip_m)
            self._ticked.notify_all()

    def _record(self) -> None:
        q = self.plant.blocks_m()
        self.history.append(
            RobotSample(
                time.time(),
                self._k * self.ts_s,
                q,
                self.plant.tip_m(),
                self.geometry.direction(q),
            )
        )


#: Length of one run of the loop (s): its log is bounded by it; renewed at rest from half of it.
RUN_S = 120.0


def make_robot(
    controller: str = "pid",
    ts_s: float = 0.01,
    seed: int = 0,
    motion: MotionParams | None = None,
    say: object = None,
    link: str | None = None,
    run_s: float = RUN_S,
) -> RealTimeRobot:
    """The in-process robot: the default plant, the registry's ``controller`` built for it (with
    the identified model, cached, when it needs one), at home, not yet started; ``link``: a
    named link preset (``needlebot.link.preset``) between the controller and the robot, or None
    (commands applied at once); ``run_s``: the length of one run of the loop (s).

    ``say``: a callable for progress lines (identification), or None for silence.
    """
    from needlebot.controllers import registry
    from needlebot.controllers.base import ControlContext

    info = registry.info(controller)  # an unknown name fails here, listing the known ones
    link_params = None if link is None else preset(link)  # an unknown name fails here too
    plant = Plant(seed=seed)
    model = None
    if info.needs_model:
        from needlebot.experiment.modelstore import ModelInputs, cached_model

        quiet = say if callable(say) else (lambda msg: None)
        model = cached_model(ModelInputs(), log=quiet)
    # without a link the delay is known to be none; over one the controller learns it
    ctx = ControlContext.for_plant(plant, ts_s, model, delay_s=0.0 if link is None else None)
    switch = HoldSwitch(registry.create(controller, ctx))
    params = LoopParams(ts_s=ts_s, duration_s=run_s, seed=seed, link=link_params)
    return RealTimeRobot(plant, LoopStepper(plant, switch, params), switch, ts_s, motion)
