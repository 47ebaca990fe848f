"""The MPC over a link: the command delay learned from the robot's echoes (or given), plans sent
with every command.

:class:`LinkMPC` drives a fixed-delay :class:`~needlebot.controllers.mpc.controller.MPC` core
and, for ``delay_compensation = "learned"``, switches between cores built (once each, cached)
for whole numbers of control periods of delay:

- every measurement's :class:`~needlebot.link.packets.LinkEcho` goes into a
  :class:`~needlebot.link.DelayEstimator`;
- the commands are planned to take effect P periods after they are sent, P the uplink delay's
  ``delay_quantile`` rounded up to a period (``apply_delay_s``: the robot's playout applies a row
  at that time, or on arrival when the packet is later, at the row its schedule has reached), and
  the prediction runs through the same P; before the first echoes P comes from
  ``initial_delay_ms``;
- the core is switched when P changes: up at once by two periods or more (by one only once the
  window has settled: a switch up by one in motion costs a transient, a plan one period short
  only a few late packets, applied on arrival), down at once only on a steady delay
  (``_STEADY_SAMPLES`` samples or more, all within half a period), else once the window has
  settled, since under jitter the first packets to arrive are the fast ones; the new core
  takes over the old one's state (the model outputs, the disturbance estimate and the commands
  sent, which the new delay reads as in flight or applied);
- a measurement that is older than the control instant (the downlink delay, from the echo's
  timestamps) is compared with the model output of its own instant.

``"known"`` uses ``context.delay_s`` (required) with the same plans and the same measurement-age
correction; the delay is then not learned. The formulation is in ``docs/controllers.md``.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from needlebot.controllers.base import ControlContext, Measurement
from needlebot.controllers.mpc.controller import MPC
from needlebot.controllers.mpc.corecache import mpc_core
from needlebot.controllers.mpc.settings import MPCConfigError, MPCSettings, resolved_delay_s
from needlebot.core.config import build
from needlebot.link.estimator import DelayEstimator

_ACCUMULATE = np.add.accumulate
try:  # the ufunc np.clip calls for float arrays and array bounds
    from numpy._core.umath import clip as _CLIP  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - another numpy layout
    _CLIP = np.clip

#: Uplink samples, all within half a period, that make a steady delay. With 3, a jittery link's
#: first samples fell that close by chance (2 seeds in 16 over 250 +- 50 ms); more samples learn a
#: constant delay later, which a short lead-in feels (the paper experiment's 250 ms row).
_STEADY_SAMPLES = 5


class LinkMPC:
    """The MPC with a fixed (``"known"``) or learned (``"learned"``) command delay.

    Args:
        context: the control context (``delay_s`` used only for ``"known"``).
        settings: the MPC settings (``delay_compensation`` "known" or "learned").
        name: the controller's name.
    """

    def __init__(self, context: ControlContext, settings: MPCSettings, name: str = "mpc") -> None:
        if settings.delay_compensation == "off":
            raise MPCConfigError("LinkMPC needs delay_compensation 'known' or 'learned'")
        self.name = name
        self.settings = settings
        self.context = context
        self._ts = float(context.ts_s)
        self._learn = settings.delay_compensation == "learned"
        self._offset_free = settings.offset_free
        d0 = resolved_delay_s(context, settings)
        self._core_settings = replace(settings, delay_compensation="known")
        self._cores: dict[int, MPC] = {}
        self._prior = int(round(d0 / self._ts))
        if self._learn:
            self._periods = self._prior
            self._max_periods = int(math.floor(settings.max_delay_ms * 1e-3 / self._ts + 1e-9))
            self.core = self._core(self._periods)
            extra = self._max_periods - self._periods
            self.preview_steps = self.core.preview_steps + max(extra, 0)
            self.apply_delay_s: float | None = self._periods * self._ts
        else:
            self._periods = int(round(d0 / self._ts))
            self._max_periods = self._periods
            self.core = mpc_core(replace(context, delay_s=d0), self._core_settings, name)
            self.preview_steps = self.core.preview_steps
            self.apply_delay_s = d0
        self._estimator = DelayEstimator(self._ts, quantile=settings.delay_quantile, min_samples=3)
        self._history: deque[np.ndarray] = deque()
        self._y_model: deque[np.ndarray] = deque()
        self._pre_xi = np.zeros(0)
        self._blocks = np.zeros(4)
        self._echo_seq = -1
        self._held_back = False
        self._learned = False  # the first uplink estimate has come
        self._last_plan: np.ndarray | None = None
        self._plans = False
        self._switches = 0
        #: build a missing core in a thread and switch once it is built (real-time runs; the
        #: simulated loop builds it at once, so that a run does not depend on the wall clock)
        self.background_builds = False
        self._building: dict[int, threading.Thread] = {}
        self._last_u = np.zeros(4)
        self._times: list[float] = []

    # ------------------------------------------------------------------ cores
    def _core(self, periods: int) -> MPC:
        core = self._cores.get(periods)
        if core is None:
            ctx = replace(self.context, delay_s=periods * self._ts)
            core = mpc_core(ctx, self._core_settings, self.name)
            self._cores[periods] = core
        return core

    def prepare(self, delays_s: list[float]) -> None:
        """Build the cores of these delays (s; rounded to periods within the learned range)
        now, so that a switch to one of them in a real-time run costs no build."""
        for d in delays_s:
            periods = min(max(int(round(d / self._ts)), 0), self._max_periods)
            if self._learn:
                self._core(periods)

    def _core_ready(self, periods: int) -> bool:
        """Whether the core of ``periods`` is built; if not, build it in a thread (a real-time
        run must not stall its control period for a build)."""
        if periods in self._cores:
            return True
        if periods not in self._building:
            worker = threading.Thread(target=self._core, args=(periods,), daemon=True)
            self._building[periods] = worker
            worker.start()
        return False

    def _switch(self, periods: int) -> None:
        """Hand the run over to the core of ``periods`` delay, with the old core's state."""
        old = self.core
        new = self._core(periods)
        applied = self._as_applied(periods - self._periods)
        new.reset_from(old, applied)
        # the history from now on is the one the new core reads (the bridging rows in, the
        # overtaken commands out): a later switch hands over from it again
        self._history = deque(applied, maxlen=self._history.maxlen)
        self.core = new
        self._periods = periods
        self._switches += 1

    def _as_applied(self, shift: int) -> list[np.ndarray]:
        """The commands so far (oldest first) as the new core must read them after a switch by
        ``shift`` periods: the last one is what will be in force one period before the first
        command planned with the new delay.

        Without plans sent (the fast path: commands applied on arrival, whatever the delay the
        controller assumed), the commands were applied at the true delay all along, which the
        new delay is: the history as it is. With plans sent, the robot's playout applies each at
        the time planned with the old delay: after a switch up by ``shift`` periods the last
        plan's rows 1..shift bridge the gap; after a switch down the commands in flight are
        overtaken by the first new one, so the history is read ``-shift`` periods older.
        """
        history = list(self._history)
        plan = self._last_plan
        if plan is None or shift == 0:
            return history
        if shift > 0:
            rows = [plan[min(j, len(plan) - 1)] for j in range(1, shift + 1)]
            return history + rows
        return history[:shift] if len(history) > -shift else history[:1]

    # ------------------------------------------------------------------ protocol
    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        """Start a run at rest holding ``u0_rad`` (4,) rad (a learned delay starts again from
        the prior)."""
        if self._learn:
            self._periods = self._prior
            self.core = self._core(self._prior)
            self.apply_delay_s = self._prior * self._ts
        self._estimator = DelayEstimator(
            self._ts, quantile=self.settings.delay_quantile, min_samples=3
        )
        self._echo_seq = -1
        self._held_back = False
        self._learned = False
        self._last_plan = None
        self._plans = False
        for core in self._cores.values():  # the counters are of this run, whichever core
            core.clear_counters()
        self.core.reset(measurement, u0_rad)
        u0 = np.asarray(u0_rad, dtype=float).copy()
        depth = max(self._max_periods, self._periods) + 64
        self._history = deque([u0] * depth, maxlen=depth)
        self._y_model = deque(maxlen=depth)
        self._last_u = u0
        self._switches = 0
        self._times.clear()

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        """The (4,) command (rad) for this period (see the module docstring)."""
        t0 = time.perf_counter()
        echo = measurement.link
        blocks = measurement.blocks_m
        if echo is not None:
            if self._learn and echo.seq > self._echo_seq:  # a new packet (the loop repeats
                self._echo_seq = echo.seq  # the newest one while nothing newer arrives)
                est = self._estimator
                est.observe(echo.received_s, echo)
                # the estimate moves only when refreshed; a switch held back (the window not
                # yet steady or settled) is looked at again with every new sample
                if self._held_back or est.uplink_due():
                    self._update_delay()
            if echo.sent_s != measurement.time_s:
                blocks = self._aged(blocks, measurement.time_s - echo.sent_s)
                # a new tuple directly: NamedTuple._replace is a Python-level rebuild
                measurement = Measurement(measurement.time_s, blocks, measurement.tip_m, echo)
        if self._learn and not self._learned:
            if self._estimator.uplink_s() is None:
                # no estimate yet and no plans sent (commands applied on arrival, not at their
                # planned time): a prior longer than the delay would move the robot ahead of its
                # reference; track the present row only
                if not self._plans:
                    reference_m = np.repeat(reference_m[:1], len(reference_m), 0)
            else:
                self._learned = True
        core = self.core
        if self._offset_free:
            self._y_model.append(core._s.take(core._y_slot))
        if self._plans:  # only where plans are sent (the link path)
            self._pre_xi = core._xi.copy()
            self._blocks = np.asarray(blocks, dtype=float)
        u = core.step(measurement, reference_m)
        self._history.append(u)  # a fresh array of the core's
        self._last_u = u
        self._times.append(time.perf_counter() - t0)
        return u

    def _aged(self, blocks: np.ndarray, age_s: float) -> np.ndarray:
        """The reading shifted by the model's own change since it was taken ``age_s`` ago."""
        lag = int(round(age_s / self._ts))
        if lag <= 0 or not self.settings.offset_free or lag > len(self._y_model):
            return blocks
        core = self.core
        now = core._s.take(core._y_slot)
        return np.asarray(blocks, dtype=float) + (now - self._y_model[-lag])

    def _update_delay(self) -> None:
        up = self._estimator.uplink_s()
        if up is None:
            return
        periods = min(max(int(math.ceil(up / self._ts - 1e-6)), 0), self._max_periods)
        self._held_back = False
        # Up at once (a packet later than planned is only bridged), by one period only on a
        # settled window (from a short prior the few first samples step up one period at a
        # time, and each switch in motion costs a transient). Down at once on a steady
        # delay; under jitter only on a settled window (the first packets to arrive are the
        # fast ones) and half a period below the next lower delay, so that a quantile
        # wandering about a period boundary does not switch back and forth (a longer assumed
        # delay is exact under a playout, which applies each row at its planned time).
        if periods == self._periods:
            return
        est = self._estimator
        steady = est.uplink_steady(0.5 * self._ts, _STEADY_SAMPLES)
        settled_down = est.settled() and up / self._ts <= self._periods - 1.5
        go_up = periods > self._periods + 1 or (periods > self._periods and est.settled())
        if go_up or steady or settled_down:
            if self.background_builds and not self._core_ready(periods):
                self._held_back = True  # switched with a later sample, once built
                return
            self._switch(periods)
            self.apply_delay_s = periods * self._ts
        else:
            self._held_back = True

    def plan_rad(self) -> np.ndarray:
        """(Nc, 4) planned commands (rad): the command just sent, then the core's unconstrained
        planned moves of this step added up, clipped to the travel (one row in tip or naive
        mode)."""
        core = self.core
        if not self._plans:  # the first call: plans from the next step on
            self._plans = True
            self._last_plan = self._last_u[None, :]
            return self._last_plan
        if core.settings.track != "blocks" or core.settings.naive:
            self._last_plan = self._last_u[None, :]
            return self._last_plan
        z = core._z.copy()
        z[: len(self._pre_xi)] = self._pre_xi
        if not core.settings.offset_free:
            z[core._y_slot] = self._blocks  # the measured outputs the step used
        nc = core.settings.nc_steps
        moves = core._K.dot(z).reshape(4, nc)  # the gemv of K @ z, without matmul's overhead
        # np.cumsum and np.clip are Python wrappers around these ufuncs (the same arithmetic);
        # the sum's operands swapped (IEEE addition commutes)
        plan = _ACCUMULATE(moves[:, 1:], axis=1)
        plan += self._last_u[:, None]
        out = np.empty((nc, 4))
        out[0] = self._last_u
        _CLIP(plan.T, core._u_min, core._u_max, out=out[1:])
        self._last_plan = out
        return out

    def _all(self) -> list[MPC]:
        return [self.core, *self._cores.values()]

    def delay_estimate_s(self) -> float:
        """The delay (s) the prediction runs through now."""
        return self._periods * self._ts

    def stats(self) -> dict[str, float]:
        """The core's counters, the step times (s) of the whole run (every core, the delay
        learning included) and the delay figures."""
        out: dict[str, float] = {"steps": float(len(self._times))}
        cores = {id(c): c for c in self._all()}.values()
        for key in ("fallbacks", "qp_solves", "constrained_steps"):
            out[key] = float(sum(c.counters()[key] for c in cores))
        t = np.asarray(self._times) if self._times else np.zeros(1)
        out["solve_time_median_s"] = float(np.median(t))
        out["solve_time_p99_s"] = float(np.percentile(t, 99))
        out["solve_time_max_s"] = float(t.max())
        out["last_solve_time_s"] = float(t[-1])
        out["delay_model_ms"] = self._periods * self._ts * 1e3
        out["delay_switches"] = float(self._switches)
        for key, value in (
            ("delay_uplink_estimate_ms", self._estimator.uplink_s()),
            ("delay_command_estimate_ms", self._estimator.command_delay_s()),
            ("delay_downlink_estimate_ms", self._estimator.downlink_s()),
        ):
            if value is not None:
                out[key] = value * 1e3
        return out

    @property
    def step_times_s(self) -> np.ndarray:
        """Wall time (s) of every step of the run so far."""
        return np.asarray(self._times)


def make_mpc(context: ControlContext, name: str = "mpc", **settings: Any) -> MPC | LinkMPC:
    """The MPC from keyword settings (names of :class:`MPCSettings` fields), checked by the
    package's one settings validator: an :class:`MPC` for ``delay_compensation = "off"``, else
    a :class:`LinkMPC` (the delay known or learned, plans sent with the commands)."""
    s = build(MPCSettings, settings, source=f"controller {name!r}")
    if s.delay_compensation == "off":
        return mpc_core(context, s, name)
    return LinkMPC(context, s, name=name)
