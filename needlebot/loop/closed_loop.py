"""The closed loop: physics at its own step, the controller at Ts, latency injected on purpose.

At each control instant ``t_k = k * Ts`` the robot samples its sensors and sends the encoder
reading back over the link; the controller gets the newest reading that has arrived (a
:class:`Measurement`, with the robot's echoes of the command side) and the reference preview;
its command travels to the robot's playout buffer, which sets it on the motor drivers at the
physics step (1 ms) it comes due. The command path is a link (:mod:`needlebot.link`): with
``LoopParams.link = None`` the constant command delay ``command_delay_ms`` (and the measurement
delay and jitter on the way back), commands applied on arrival, taken by a
:class:`~needlebot.link.constant.ConstantSession` (the results of a
:class:`~needlebot.link.session.LinkSession` of that link, without its packets and heap). The
physics steps in chunks between the instants at which the command in force may change.

:class:`Loop` steps like dm_control's ``Environment``: ``reset()``, ``step()`` (one control
period, a :class:`~needlebot.loop.log.StepRecord`), ``run()`` (the whole
:class:`~needlebot.loop.log.LoopLog`); hooks are called after each logged control instant.
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from typing import cast

import numpy as np

from needlebot.controllers.base import Controller, Measurement, PlanningController
from needlebot.core.checks import whole_steps as _whole_steps
from needlebot.core.errors import UserError
from needlebot.link import LinkEcho
from needlebot.link.packets import new_tuple, sum_sq4
from needlebot.loop.command_path import open_session
from needlebot.loop.imaging import tip_imaging
from needlebot.loop.log import LoopError, LoopLog, StepRecord, empty_log
from needlebot.loop.params import MAX_DELAY_MS, ImagingParams, LoopParams  # noqa: F401
from needlebot.plant import Plant

#: A command beyond this many times the largest travel command (rad) is refused as absurd.
ABSURD_COMMAND_FACTOR = 10.0
#: Consecutive non-finite encoder samples after which the run gives up (the last good reading
#: is held until then, as a drive would).
MAX_BAD_MEASUREMENTS = 10
_INF = float("inf")

#: Called after each logged control instant with (plant, k, t_s); e.g. a video recorder.
Hook = Callable[[Plant, int, float], None]


class Loop:
    """One closed-loop run of ``controller`` on ``plant`` tracking ``reference_m``.

    Args:
        plant: the plant; reset at rest to ``q0_m`` (default: the reference's first row).
        controller: the controller (:class:`~needlebot.controllers.base.Controller`).
        reference_m: (N, 4) block coordinates (m), one row per Ts; held at its last row past
            its end.
        params: timing, delays, link, imaging, lead-in.
        q0_m: (4,) initial block coordinates (m).
        hooks: called after each logged control instant with (plant, k, t_s).

    Raises:
        UserError: bad timing (Ts not a whole number of physics steps, a delay finer than the
            physics step) or a reference of the wrong shape.
    """

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        reference_m: np.ndarray,
        params: LoopParams | None = None,
        q0_m: np.ndarray | None = None,
        hooks: Sequence[Hook] = (),
    ) -> None:
        self.plant, self.controller = plant, controller
        self.params = params = params if params is not None else LoopParams()
        self.hooks: list[Hook] = list(hooks)
        dt = plant.timestep_s
        self._n_sub = _whole_steps(params.ts_s, dt, "control period ts_s")
        self._ts_s, self._live_reference = params.ts_s, params.live_reference
        for name in ("command_delay_ms", "measurement_delay_ms", "measurement_jitter_ms"):
            _whole_steps(getattr(params, name) * 1e-3, dt, name, allow_zero=True)
        ref = np.asarray(reference_m, dtype=float)
        if ref.ndim != 2 or ref.shape[1] != 4 or len(ref) == 0:
            raise UserError(f"reference must have shape (N, 4), got {ref.shape}")
        if not np.all(np.isfinite(ref)):
            raise UserError("reference contains NaN or inf")
        self.n_lead = int(round(params.lead_in_s / params.ts_s))
        self.n = int(round(params.duration_s / params.ts_s)) + 1 + self.n_lead
        if self.n_lead:
            ref = np.vstack([np.repeat(ref[:1], self.n_lead, 0), ref])
        self.preview = max(int(getattr(controller, "preview_steps", 1)), 1)
        total = self.n + self.preview  # padded so that every preview slice exists
        if len(ref) < total:
            ref = np.vstack([ref, np.repeat(ref[-1:], total - len(ref), 0)])
        self.reference_m = ref
        self._q0 = ref[0] if q0_m is None else np.asarray(q0_m, dtype=float)
        # without a link (the paper's transport delay) the command goes alone: a plan's later
        # rows are for bridging lost packets, which a constant delay does not lose
        self._sends_plans = isinstance(controller, PlanningController) and params.link is not None
        self._k = 0
        self._started = False

    # -- state -----------------------------------------------------------------------------

    @property
    def k(self) -> int:
        """Index (from 0, lead-in included) of the next control instant."""
        return self._k

    @property
    def done(self) -> bool:
        """Every control instant has been stepped."""
        return self._started and self._k >= self.n

    def t_s(self, k: int) -> float:
        """Time (s) of control instant ``k`` (lead-in included, so negative before t = 0)."""
        return (k - self.n_lead) * self.params.ts_s

    def hold_reference(self, q_m: np.ndarray) -> None:
        """From the next control instant on, track ``q_m`` (4,) m (a live target)."""
        q = np.asarray(q_m, dtype=float).reshape(4)
        if not np.isfinite(q).all():
            raise UserError(f"reference row must be 4 finite block coordinates, got {q}")
        self.reference_m[self._k :] = q
        self._log.reference_m[self._k :] = q

    # -- the loop --------------------------------------------------------------------------

    def reset(self) -> None:
        """Put the plant at rest at the start, clear the log, open the link."""
        plant, params = self.plant, self.params
        plant.reset(self._q0)
        u0 = plant.motor_angles_rad().copy()
        plant.set_command(u0)
        self._u0 = u0
        self._rng = np.random.default_rng(params.seed)
        self._log = empty_log(
            self.n,
            plant.timestep_s,
            str(getattr(self.controller, "name", type(self.controller).__name__)),
            float(params.command_delay_ms if params.link is None else params.link.uplink.delay_ms),
        )
        self._log.t_s[:] = (np.arange(self.n) - self.n_lead) * params.ts_s
        self._log.reference_m[:] = self.reference_m[: self.n]
        t_origin = -self.n_lead * params.ts_s  # time of physics step 0
        self.session = open_session(params, plant.timestep_s, t_origin, u0)
        self._change_steps: list[int] = [0]
        self._change_values: list[np.ndarray] = [u0.copy()]
        self.session.change_steps = self._change_steps
        self.session.change_values = self._change_values
        self._step = 0
        self._k = 0
        self._measured = plant.blocks_m()
        self._last_echo: LinkEcho | None = None
        self._last_good = plant.blocks_m()
        self._bad = {"total": 0, "consecutive": 0}
        img = params.imaging
        self._img_period = max(int(round(img.period_s / params.ts_s)), 1)
        self._img_delay = int(round(img.delay_s / params.ts_s))
        self._img_queue: deque[tuple[int, np.ndarray]] = deque()
        self._imaging = tip_imaging(img, self._rng, params.seed) if img.enabled else None
        self._u_absurd = ABSURD_COMMAND_FACTOR * float(np.max(np.abs(plant.u_limits_rad())))
        self._wall0 = time.perf_counter()
        self._started = True

    def step(self) -> StepRecord:
        """One control period: sense, control, send; then the physics to the next instant.

        Raises:
            LoopError: the controller failed or returned a bad command, the physics diverged
                or went unstable, the encoders stayed broken; its ``log`` has the samples so far.
        """
        return StepRecord(*self._period())

    def _period(
        self,
    ) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """:meth:`step`'s work; the fields of its record (``run`` makes none)."""
        if not self._started:
            self.reset()
        k = self._k
        if k >= self.n:
            raise UserError(f"the run is over: all {self.n} control instants were stepped")
        t_k = (k - self.n_lead) * self._ts_s  # self.t_s(k)
        plant, log = self.plant, self._log
        enc_now, blocks, tip_true = plant.sample()
        if sum_sq4(enc_now) < _INF and not self._bad["consecutive"]:
            self._last_good = enc_now  # the common case of _check_encoders: all finite, as before
        else:
            enc_now = self._check_encoders(enc_now, blocks, k, t_k)
        meas = self._measure(k, t_k, enc_now, tip_true, blocks)
        log.measured_m[k] = meas.blocks_m
        log.blocks_m[k] = blocks
        log.tip_m[k] = tip_true
        u, solve_s = self._control(k, t_k, meas)
        log.solve_time_s[k] = solve_s
        log.command_sent_rad[k] = u
        u = u.copy()  # the controller may reuse its array
        session = self.session
        if self._sends_plans:
            # checked once in __init__: a runtime Protocol's isinstance costs more than a step
            planner = cast(PlanningController, self.controller)
            plan = np.asarray(planner.plan_rad(), dtype=float)
            delay = planner.apply_delay_s
            apply_s = None if delay is None else t_k + float(delay)
        else:
            plan, apply_s = u[None, :], None
        session.send(t_k, k, plan, self._ts_s, apply_s)
        applied = session.apply_now(plant, self._step)
        log.command_applied_rad[k] = applied  # in force over [t_k, t_k + dt)
        self._k = k + 1
        if self.hooks and k >= self.n_lead:
            for hook in self.hooks:
                hook(plant, k - self.n_lead, t_k)
        if k < self.n - 1:
            self._step = session.advance(plant, self._step, self._step + self._n_sub)
            unstable = plant.instability()
            if unstable is not None:
                raise self._error(
                    f"the physics went unstable before t = {t_k + self.params.ts_s:.3f} s: "
                    f"MuJoCo reported {unstable} and reset its state; check the plant "
                    "parameters (servo gains, armature, timestep)",
                    k + 1,
                )
        return k - self.n_lead, t_k, meas.blocks_m, blocks, tip_true, u, applied, solve_s

    def run(self) -> LoopLog:
        """Reset, step every control instant, and return the log (the lead-in dropped).

        Raises:
            LoopError: as :meth:`step`; its ``log`` has the samples recorded so far.
        """
        self.reset()
        period = self._period
        for _ in range(self.n):
            period()
        return self.log(completed=True)

    def log(self, completed: bool = False) -> LoopLog:
        """The log of the instants stepped so far (the lead-in dropped)."""
        if not self._started:
            raise UserError("the loop has not been reset: call reset() or step() first")
        return self._finish(self._k, completed and self._k >= self.n)

    # -- the pieces of a step --------------------------------------------------------------

    def _check_encoders(
        self, enc: np.ndarray, blocks: np.ndarray, k: int, t_k: float
    ) -> np.ndarray:
        """The reading with non-finite axes held at the last good value (a drive's behaviour)."""
        bad = self._bad
        # |enc|^2 < inf is a cheap test of the common case (every reading finite; the same test
        # as _period's inline one); the exact test runs only when it fails. Non-finite blocks
        # make the encoders non-finite too.
        if not sum_sq4(enc) < _INF and not np.isfinite(enc).all():
            if not np.isfinite(blocks).all():
                raise self._error(
                    f"physics diverged at t = {t_k:.3f} s (non-finite block positions)", k
                )
            bad["total"] += 1
            bad["consecutive"] += 1
            enc = np.where(np.isfinite(enc), enc, self._last_good)
            if bad["consecutive"] > MAX_BAD_MEASUREMENTS:
                raise self._error(
                    f"the encoders gave {bad['consecutive']} non-finite readings in a row at "
                    f"t = {t_k:.3f} s (limit {MAX_BAD_MEASUREMENTS}); the last good reading "
                    "was held until then",
                    k,
                )
        elif bad["consecutive"]:
            bad["consecutive"] = 0
        self._last_good = enc
        return enc

    def _measure(
        self, k: int, t_k: float, enc: np.ndarray, tip_true: np.ndarray, blocks: np.ndarray
    ) -> Measurement:
        """The robot sends its reading; the controller takes the newest that has arrived."""
        session = self.session
        session.robot_sample(t_k, enc)
        got = session.receive(t_k)
        if got is not None:
            self._measured, echo = got
            self._last_echo = echo
        elif k == 0:
            self._measured, echo = enc, None  # the plant at rest, known at the start
        else:
            echo = self._last_echo  # nothing newer arrived: the newest packet's echo again
        queue, imaging, tip_meas = self._img_queue, self._imaging, None
        if imaging is not None and k % self._img_period == 0:
            queue.append((k + self._img_delay, imaging.measure(tip_true, blocks)))
        while queue and queue[0][0] <= k:  # empty without imaging
            tip_meas = queue.popleft()[1]
        return new_tuple(Measurement, (t_k, self._measured.copy(), tip_meas, echo))

    def _control(self, k: int, t_k: float, meas: Measurement) -> tuple[np.ndarray, float]:
        """The controller's command (4,) rad for instant ``k``, checked, and its solve time."""
        controller, log = self.controller, self._log
        t0 = time.perf_counter()
        try:
            if k == 0:
                controller.reset(meas, self._u0.copy())
            ref = self.reference_m
            rows = (
                np.repeat(ref[k : k + 1], self.preview, 0)
                if self._live_reference
                else ref[k : k + self.preview]
            )
            u = np.asarray(controller.step(meas, rows), dtype=float)
        except Exception as exc:  # noqa: BLE001 - a failing controller ends the case, log kept
            log.command_sent_rad[k] = np.nan
            raise self._error(
                f"controller {log.controller!r} failed at t = {t_k:.3f} s: "
                f"{type(exc).__name__}: {exc}",
                k + 1,
            ) from exc
        solve_s = time.perf_counter() - t0
        limit = self._u_absurd
        # one test for NaN, inf and the absurd: a NaN compares False; |u|^2 within the limit's
        # square (in plain floats) is the cheap sufficient test, the maximum the exact one
        if u.shape != (4,) or not (sum_sq4(u) <= limit * limit or abs(u).max() <= limit):
            log.command_sent_rad[k] = np.nan
            raise self._error(_bad_command(log.controller, t_k, u, limit), k + 1)
        return u, solve_s

    def _error(self, message: str, stop: int) -> LoopError:
        return LoopError(message, self._finish(stop, False))

    def _finish(self, stop: int, completed: bool) -> LoopLog:
        """The log's summary fields filled in, samples ``n_lead:stop`` kept."""
        log, start = self._log, self.n_lead
        log.applied_change_step = np.asarray(self._change_steps, dtype=np.int64)
        log.applied_change_value_rad = np.asarray(self._change_values, dtype=float).reshape(-1, 4)
        log.wall_time_s = time.perf_counter() - self._wall0
        try:
            log.stats = dict(self.controller.stats())
        except Exception as exc:  # a plug-in's stats() must not lose the run
            warnings.warn(f"controller stats() failed: {exc}", stacklevel=3)
        if self._bad["total"]:
            log.stats["bad_measurements"] = float(self._bad["total"])
        if self.params.link is not None:
            log.stats.update(self.session.stats())
        if completed and start == 0:
            log.completed = True
            return log
        return log.window(start, max(stop, start), completed)


def run_loop(
    plant: Plant,
    controller: Controller,
    reference_m: np.ndarray,
    params: LoopParams | None = None,
    q0_m: np.ndarray | None = None,
    observer: Hook | None = None,
) -> LoopLog:
    """``Loop(plant, controller, reference_m, params, q0_m, hooks=[observer]).run()``."""
    hooks = () if observer is None else (observer,)
    return Loop(plant, controller, reference_m, params, q0_m, hooks).run()


def _bad_command(controller: str, t_s: float, u: np.ndarray, limit_rad: float) -> str:
    """The message for a command that is not 4 finite motor angles within the absurd limit."""
    if u.shape != (4,):
        return (
            f"controller {controller!r} returned a command of shape {u.shape} at t = {t_s:.3f} s "
            "(need 4 motor angles)"
        )
    if not np.isfinite(u).all():
        return f"controller {controller!r} returned a non-finite command at t = {t_s:.3f} s: {u}"
    i = int(np.argmax(np.abs(u)))
    return (
        f"controller {controller!r} commanded {u[i]:.6g} rad on axis {i} at t = {t_s:.3f} s, "
        f"beyond {ABSURD_COMMAND_FACTOR:g} x the travel's largest command ({limit_rad:.6g} rad "
        "in all)"
    )
