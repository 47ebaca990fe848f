"""The simulated robot driven in real time: the project's plant and controller stepped one
control period at a time by a thread paced to the wall clock, following a reference trajectory
(:mod:`.motion`) that the server changes (move, decelerating stop, emergency hold).

The loop machinery is behind :class:`PeriodStepper` (reset, then one control period per
``step``): :class:`InterimLoop` until ``needlebot.loop.Loop`` is steppable, then that class.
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
from needlebot.core.errors import RunError
from needlebot.igtl.motion import Brake, Hold, MinJerk, MotionParams, Trajectory
from needlebot.kinematics import Geometry
from needlebot.plant import AXES, Plant

log = logging.getLogger(__name__)

#: A wall-clock lag (s) beyond which the pacing gives up catching up and starts afresh.
MAX_LAG_S = 0.25


class PeriodStepper(Protocol):
    """One control period at a time: what the real-time robot needs of the loop."""

    def reset(self, q0_m: np.ndarray) -> None:
        """The plant at rest at ``q0_m`` (4,) (m), the controller reset, time zero."""
        ...

    def step(self, reference_m: np.ndarray) -> None:
        """Sample, control with ``reference_m`` (preview rows, 4) (m), advance one period."""
        ...


class InterimLoop:
    """The closed loop as one call per control period (no link, no injected delay): stands in
    for ``needlebot.loop.Loop`` until that class lands; same plant and controller API."""

    def __init__(self, plant: Plant, controller: Controller, ts_s: float) -> None:
        self.plant, self.controller, self.ts_s = plant, controller, ts_s
        self.n_sub = int(round(ts_s / plant.timestep_s))
        self.k = 0

    def reset(self, q0_m: np.ndarray) -> None:
        self.plant.reset(q0_m)
        u0 = self.plant.motor_angles_rad()
        self.plant.set_command(u0)
        self.k = 0
        self.controller.reset(Measurement(0.0, self.plant.encoders_m()), u0)

    def step(self, reference_m: np.ndarray) -> None:
        encoders = self.plant.encoders_m()
        u = np.asarray(
            self.controller.step(Measurement(self.k * self.ts_s, encoders), reference_m), float
        )
        if u.shape != (4,) or not np.isfinite(u).all():
            raise RunError(f"controller returned a bad command {u!r} at step {self.k}")
        self.plant.set_checked_command(u)
        self.plant.step(self.n_sub)
        self.k += 1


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
        self.held = None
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


class RealTimeRobot:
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
            t = self._k * self.ts_s
            q_now = self._traj.positions(np.array([t]))[0]
            traj = MinJerk(q_now, q_m, t, self.motion)
            self._traj = traj
            self._target_tip = np.asarray(tip_target_m, dtype=float).copy()
            self._in_band_since = None
            self.in_position = self.reached = False
            return traj.duration_s

    def stop(self) -> None:
        """Decelerate the reference to rest (STOP); the target is dropped."""
        with self._lock:
            t = self._k * self.ts_s
            q = self._traj.positions(np.array([t]))[0]
            self._traj = Brake(q, self._traj.velocity(t), t, self.motion.stop_decel_m_s2)
            self._target_tip = None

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
            rows = self._traj.positions(t + self.ts_s * np.arange(n))
            self.stepper.step(rows)
            self._k += 1
            self._record()
            self._update_band()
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

    def _update_band(self) -> None:
        if self._target_tip is None or self.reached:
            return
        t = self._k * self.ts_s
        err = float(np.linalg.norm(self.history[-1].tip_m - self._target_tip))
        if t < self._traj.end_s or err > self.motion.tolerance_m:
            self._in_band_since = None
            return
        self.in_position = True
        if self._in_band_since is None:
            self._in_band_since = t
        if t - self._in_band_since >= self.motion.settle_s:
            self.reached = True


def make_robot(
    controller: str = "pid",
    ts_s: float = 0.01,
    seed: int = 0,
    motion: MotionParams | None = None,
    say: object = None,
) -> RealTimeRobot:
    """The in-process robot: the default plant, the registry's ``controller`` built for it (with
    the identified model, cached, when it needs one), at home, not yet started.

    ``say``: a callable for progress lines (identification), or None for silence.
    """
    from needlebot.controllers import registry
    from needlebot.controllers.base import ControlContext

    info = registry.info(controller)  # an unknown name fails here, listing the known ones
    plant = Plant(seed=seed)
    model = None
    if info.needs_model:
        from needlebot.experiment.modelstore import ModelInputs, cached_model

        quiet = say if callable(say) else (lambda msg: None)
        model = cached_model(ModelInputs(), log=quiet)
    u_min, u_max = plant.u_limits_rad()
    ctx = ControlContext(
        ts_s=ts_s,
        geometry=plant.geometry,
        m_per_rad=plant.m_per_rad,
        model=model,
        delay_s=0.0,
        u_min_rad=u_min,
        u_max_rad=u_max,
        max_motor_speed_rad_s=plant.params.max_motor_speed_rad_s,
    )
    switch = HoldSwitch(registry.create(controller, ctx))
    return RealTimeRobot(plant, InterimLoop(plant, switch, ts_s), switch, ts_s, motion)
