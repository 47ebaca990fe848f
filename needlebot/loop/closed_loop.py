"""The closed loop: physics at its own step, the controller at Ts, latency injected on purpose.

Timeline (SI): the physics steps every ``plant.timestep_s`` (1 ms); at each control instant
``t_k = k * Ts`` the loop samples the sensors, hands the controller a :class:`Measurement` and the
reference preview, and sends the returned motor-angle command to the motor drivers through a
transport delay of ``command_delay_ms`` (1 ms resolution: the command sent at t_k takes effect at
physics step ``t_k + delay``). The measurement may be delayed and jittered too. Every random source
draws from generators seeded from ``LoopParams.seed``.

Every run goes through the link model (``docs/link.md``): with ``link = None`` the link is the
``constant(command_delay_ms)`` preset (commands applied on arrival), run on a fast path without
packet objects, whose echoes (:class:`~needlebot.link.LinkEcho`: the command in force, when it
was sent and applied) are still handed to a controller that sends plans
(:class:`~needlebot.controllers.base.PlanningController`); with a ``link``, packets both ways
(:mod:`needlebot.link.session`), the robot's playout buffer (``playout``) on the plant side.
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from collections.abc import Callable

import numpy as np

from needlebot.controllers.base import Controller, Measurement, PlanningController
from needlebot.core.errors import UserError
from needlebot.link import LinkEcho
from needlebot.link.session import LinkSession
from needlebot.loop.log import LoopError, LoopLog
from needlebot.loop.params import MAX_DELAY_MS, ImagingParams, LoopParams  # noqa: F401
from needlebot.plant import Plant

#: A command beyond this many times the largest travel command (rad) is refused as absurd.
ABSURD_COMMAND_FACTOR = 10.0
#: Consecutive non-finite encoder samples after which the run gives up (the last good reading
#: is held until then, as a drive would).
MAX_BAD_MEASUREMENTS = 10


#: Called after each control instant with (plant, k, t_s); e.g. a video recorder.
Observer = Callable[[Plant, int, float], None]


def run_loop(
    plant: Plant,
    controller: Controller,
    reference_m: np.ndarray,
    params: LoopParams = LoopParams(),
    q0_m: np.ndarray | None = None,
    observer: Observer | None = None,
) -> LoopLog:
    """Run ``controller`` on ``plant`` tracking ``reference_m`` (N, 4) (m, one row per Ts).

    The plant is reset at rest to ``q0_m`` (default: the reference's first row). The run has
    ``round(duration / Ts) + 1`` samples; the reference is held at its last row past its end.

    Raises:
        ValueError: bad timing (Ts not a whole number of physics steps, a delay finer than the
            physics step) or a reference of the wrong shape.
        LoopError: the controller returned a non-finite command or the physics diverged; the
            error's ``log`` has the samples recorded so far.
    """
    dt = plant.timestep_s
    n_sub = _whole_steps(params.ts_s, dt, "control period ts_s")
    delay_steps = _whole_steps(
        params.command_delay_ms * 1e-3, dt, "command_delay_ms", allow_zero=True
    )
    meas_delay_steps = _whole_steps(
        params.measurement_delay_ms * 1e-3, dt, "measurement_delay_ms", allow_zero=True
    )
    jitter_steps = _whole_steps(
        params.measurement_jitter_ms * 1e-3, dt, "measurement_jitter_ms", allow_zero=True
    )
    reference_m = np.asarray(reference_m, dtype=float)
    if reference_m.ndim != 2 or reference_m.shape[1] != 4 or len(reference_m) == 0:
        raise UserError(f"reference must have shape (N, 4), got {reference_m.shape}")
    if not np.all(np.isfinite(reference_m)):
        raise UserError("reference contains NaN or inf")

    n_lead = int(round(params.lead_in_s / params.ts_s))
    n = int(round(params.duration_s / params.ts_s)) + 1 + n_lead
    if n_lead:
        reference_m = np.vstack([np.repeat(reference_m[:1], n_lead, 0), reference_m])
    preview = max(int(getattr(controller, "preview_steps", 1)), 1)
    # reference padded by holding its last row, so that every preview slice exists
    total = n + preview
    if len(reference_m) < total:
        reference_m = np.vstack(
            [reference_m, np.repeat(reference_m[-1:], total - len(reference_m), 0)]
        )

    rng = np.random.default_rng(params.seed)
    q0 = reference_m[0] if q0_m is None else np.asarray(q0_m, dtype=float)
    plant.reset(q0)
    u0 = plant.motor_angles_rad().copy()
    plant.set_command(u0)

    # Per-step encoder history is needed only when the measurement delay is not a whole number
    # of control periods or is jittered; otherwise the control-instant samples suffice.
    fine_history = (meas_delay_steps % n_sub != 0) or jitter_steps > 0
    max_lag = meas_delay_steps + jitter_steps
    fine_enc: list[np.ndarray] = []

    log = _empty_log(n, dt, controller, params)
    # (physics step at which it applies, command, seq, sent time); with no delay a command
    # applies at once
    pending: deque[tuple[int, np.ndarray, int, float]] = deque()
    direct = delay_steps == 0
    applied = u0.copy()
    change_steps: list[int] = [0]
    change_values: list[np.ndarray] = [u0.copy()]
    planner = isinstance(controller, PlanningController)
    t_origin = -n_lead * params.ts_s  # time of physics step 0
    session = (
        LinkSession(params.link, params.playout, params.seed, dt, t_origin, u0)
        if params.link is not None
        else None
    )
    if session is not None:
        session.change_steps, session.change_values = change_steps, change_values
    # the fast path's echo: (seq, sent time, applied time) of the command in force
    force: list[float] = [-1, np.nan, np.nan]
    live = params.live_reference
    last_echo: LinkEcho | None = None

    img = params.imaging
    img_period = max(int(round(img.period_s / params.ts_s)), 1)
    img_delay = int(round(img.delay_s / params.ts_s))
    img_queue: deque[tuple[int, np.ndarray]] = deque()

    def apply_due(step: int, applied: np.ndarray) -> np.ndarray:
        """Send the pending commands due at physics ``step`` to the drivers; the one in force."""
        while pending and pending[0][0] <= step:
            _, applied, seq, sent = pending.popleft()
            force[0], force[1], force[2] = seq, sent, t_origin + step * dt
            plant.set_checked_command(applied)  # checked when the controller returned it
            change_steps.append(step)
            change_values.append(applied)
        return applied

    # the log's arrays, bound once: the loop below writes one row of each per control instant
    log_t, log_ref, log_meas = log.t_s, log.reference_m, log.measured_m
    log_blocks, log_tip, log_solve = log.blocks_m, log.tip_m, log.solve_time_s
    log_sent, log_applied = log.command_sent_rad, log.command_applied_rad
    ts_s = params.ts_s
    # known before the run: the sample times and the reference rows
    log_t[:] = (np.arange(n) - n_lead) * ts_s
    log_ref[:] = reference_m[:n]
    keep_instants = meas_delay_steps > 0 and not fine_history
    enc_at_instants = np.empty((n, 4))
    u_absurd = ABSURD_COMMAND_FACTOR * float(np.max(np.abs(plant.u_limits_rad())))
    u_absurd_sq = u_absurd * u_absurd
    last_good = plant.blocks_m()
    bad = {"total": 0, "consecutive": 0}
    isfinite = np.isfinite
    inf = np.inf
    perf_counter = time.perf_counter
    wall0 = perf_counter()
    step = 0
    for k in range(n):
        t_k = (k - n_lead) * ts_s
        enc_now, blocks, tip_true = plant.sample()
        # |enc|^2 < inf is a cheap test of the common case (every reading finite); the exact
        # test runs only when it fails. Non-finite blocks make the encoders non-finite too.
        if not enc_now.dot(enc_now) < inf and not isfinite(enc_now).all():
            if not isfinite(blocks).all():
                raise LoopError(
                    f"physics diverged at t = {t_k:.3f} s (non-finite block positions)",
                    _finish(
                        log, n_lead, k, change_steps, change_values, controller, wall0, bad, session
                    ),
                )
            enc_now = _hold_last_good(enc_now, last_good, bad)
            if bad["consecutive"] > MAX_BAD_MEASUREMENTS:
                raise LoopError(
                    f"the encoders gave {bad['consecutive']} non-finite readings in a row at "
                    f"t = {t_k:.3f} s (limit {MAX_BAD_MEASUREMENTS}); the last good reading "
                    "was held until then",
                    _finish(
                        log, n_lead, k, change_steps, change_values, controller, wall0, bad, session
                    ),
                )
        elif bad["consecutive"]:
            bad["consecutive"] = 0
        last_good = enc_now
        if keep_instants:
            enc_at_instants[k] = enc_now
        if fine_history:
            fine_enc.append(enc_now)
        echo = None
        if session is not None:
            session.robot_sample(t_k, enc_now)
            got = session.receive(t_k)
            if got is not None:
                measured, echo = got
                last_echo = echo
            elif k == 0:
                measured = enc_now  # the plant at rest, known at the start
            else:
                echo = last_echo  # nothing newer arrived: the newest packet's echo again
        else:
            lag = meas_delay_steps + (int(rng.integers(0, jitter_steps + 1)) if jitter_steps else 0)
            if lag == 0:
                measured = enc_now
            elif not fine_history:
                measured = enc_at_instants[max(k - lag // n_sub, 0)]
            else:
                measured = fine_enc[max(len(fine_enc) - 1 - lag, 0)]
            if planner:
                seq = int(force[0])
                echo = LinkEcho(
                    k, t_k - lag * dt, t_k, seq, 0 if seq >= 0 else -1, force[1], force[2],
                    seq, force[1], force[2],
                )  # fmt: skip
        tip_meas = None
        if img.enabled:
            if k % img_period == 0:
                noisy = tip_true + rng.normal(0.0, img.noise_m, 3)
                img_queue.append((k + img_delay, noisy))
            while img_queue and img_queue[0][0] <= k:
                tip_meas = img_queue.popleft()[1]
        meas = Measurement(t_k, measured.copy(), tip_meas, echo)
        log_meas[k] = measured
        log_blocks[k] = blocks
        log_tip[k] = tip_true

        t0 = perf_counter()
        try:
            if k == 0:
                controller.reset(meas, u0.copy())
            rows = (
                np.repeat(reference_m[k : k + 1], preview, 0)
                if live
                else reference_m[k : k + preview]
            )
            u = np.asarray(controller.step(meas, rows), dtype=float)
        except Exception as exc:  # noqa: BLE001 - a failing controller ends the case, log kept
            log_sent[k] = np.nan
            raise LoopError(
                f"controller {log.controller!r} failed at t = {t_k:.3f} s: "
                f"{type(exc).__name__}: {exc}",
                _finish(
                    log, n_lead, k + 1, change_steps, change_values, controller, wall0, bad, session
                ),
            ) from exc
        log_solve[k] = perf_counter() - t0
        # one test for NaN, inf and the absurd: a NaN compares False; |u|^2 within the limit's
        # square is the cheap sufficient test, the maximum the exact one
        if u.shape != (4,) or not (u.dot(u) <= u_absurd_sq or abs(u).max() <= u_absurd):
            log_sent[k] = np.nan
            raise LoopError(
                _bad_command(log.controller, t_k, u, u_absurd),
                _finish(
                    log, n_lead, k + 1, change_steps, change_values, controller, wall0, bad, session
                ),
            )
        log_sent[k] = u
        u = u.copy()  # the controller may reuse its array
        if session is not None:
            if planner:
                assert isinstance(controller, PlanningController)
                plan = np.asarray(controller.plan_rad(), dtype=float)
                delay = controller.apply_delay_s
                apply_s = None if delay is None else t_k + float(delay)
            else:
                plan, apply_s = u[None, :], None
            session.send(t_k, k, plan, ts_s, apply_s)
            applied = session.apply_now(plant, step)
        elif direct:
            plant.set_checked_command(u)
            change_steps.append(step)
            change_values.append(u)
            applied = u
            force[0], force[1], force[2] = k, t_k, t_k
        else:
            pending.append((step + delay_steps, u, k, t_k))
            applied = apply_due(step, applied)
        log_applied[k] = applied  # in force over [t_k, t_k + dt)
        if observer is not None and k >= n_lead:
            observer(plant, k - n_lead, t_k)
        if k == n - 1:
            break

        end = step + n_sub
        if session is not None:
            step = session.advance(plant, step, end)
        elif direct and not fine_history:
            plant.step(n_sub)
            step = end
        # advance the physics to the next control instant, switching the applied command at the
        # exact physics step each pending command comes due
        while session is None and step < end:
            applied = apply_due(step, applied)
            next_change = pending[0][0] if pending else end
            chunk = min(end, max(next_change, step + 1)) - step
            if fine_history:
                for _ in range(chunk):
                    plant.step(1)
                    fine_enc.append(plant.encoders_m())
                del fine_enc[: max(len(fine_enc) - max_lag - 1, 0)]
            else:
                plant.step(chunk)
            step += chunk
        unstable = plant.instability()
        if unstable is not None:
            raise LoopError(
                f"the physics went unstable before t = {t_k + ts_s:.3f} s: MuJoCo "
                f"reported {unstable} and reset its state; check the plant parameters (servo "
                "gains, armature, timestep)",
                _finish(
                    log, n_lead, k + 1, change_steps, change_values, controller, wall0, bad, session
                ),
            )
    return _finish(
        log, n_lead, n, change_steps, change_values, controller, wall0, bad, session, True
    )


def _hold_last_good(enc: np.ndarray, last_good: np.ndarray, bad: dict[str, int]) -> np.ndarray:
    """The reading with its non-finite axes replaced by the last good values; counts it."""
    bad["total"] += 1
    bad["consecutive"] += 1
    return np.where(np.isfinite(enc), enc, last_good)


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


def _finish(
    log: LoopLog,
    start: int,
    stop: int,
    change_steps: list[int],
    change_values: list[np.ndarray],
    controller: Controller,
    wall0: float,
    bad: dict[str, int],
    session: LinkSession | None = None,
    completed: bool = False,
) -> LoopLog:
    """Fill in the log's summary fields and keep samples ``start:stop`` (the lead-in dropped)."""
    log.applied_change_step = np.asarray(change_steps, dtype=np.int64)
    log.applied_change_value_rad = np.asarray(change_values, dtype=float).reshape(-1, 4)
    log.wall_time_s = time.perf_counter() - wall0
    try:
        log.stats = dict(controller.stats())
    except Exception as exc:  # a plug-in's stats() must not lose the run
        warnings.warn(f"controller stats() failed: {exc}", stacklevel=2)
    if bad["total"]:
        log.stats["bad_measurements"] = float(bad["total"])
    if session is not None:
        log.stats.update(session.stats())
    if completed and start == 0:
        return log
    return log.window(start, max(stop, start), completed)


def _empty_log(n: int, dt: float, controller: Controller, params: LoopParams) -> LoopLog:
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
        controller=str(getattr(controller, "name", type(controller).__name__)),
        command_delay_ms=float(
            params.command_delay_ms if params.link is None else params.link.uplink.delay_ms
        ),
    )


def _whole_steps(duration_s: float, dt: float, what: str, allow_zero: bool = False) -> int:
    steps = duration_s / dt
    n = int(round(steps))
    if abs(steps - n) > 1e-6:
        raise UserError(
            f"{what} = {duration_s * 1e3:g} ms is not a whole number of physics steps "
            f"({dt * 1e3:g} ms)"
        )
    if n == 0 and not allow_zero:
        raise UserError(f"{what} must be at least one physics step ({dt * 1e3:g} ms)")
    return n
