"""The closed loop's command path without a link (``LoopParams.link = None``): the paper's
constant transport delay, counted in whole physics steps, and the measurement delay (plus its
uniform jitter) on the way back.

:class:`ConstantSession` has :class:`~needlebot.link.session.LinkSession`'s interface and gives
the same results as a LinkSession of the same link (``effective_link`` of the loop), to the bit:
the same applied steps and values, the same echoes (the default MPC learns the delay from them
even without a link), the same jitter draws (the downlink :class:`Channel` with the seed a
:class:`~needlebot.link.Link` gives it). What it leaves out is the machinery a constant delay
does not need: no heap, no packets, no playout; a command in flight is (due step, seq, sent
time, command) in a deque.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from needlebot.core.checks import whole_steps
from needlebot.core.errors import UserError
from needlebot.link.channel import Channel, ChannelParams
from needlebot.link.clocks import SimClock
from needlebot.link.link import LinkParams
from needlebot.link.packets import LinkEcho, new_tuple
from needlebot.plant import Plant

#: A measurement is due at the controller when it arrived by then plus this (s), as a Channel's.
_DUE_EPS_S = 1e-12


class ConstantSession:
    """One run's command path over a constant delay: commands applied on arrival.

    Args:
        params: the link: its uplink a plain delay (no jitter, loss, drift, walk or reorder), a
            whole number of physics steps; its downlink any channel without loss.
        seed: seed of the downlink's random draws (as :class:`~needlebot.link.Link`'s).
        dt_s: the physics step (s).
        t0_s: the time (s) of physics step 0.
        u0_rad: (4,) the command held before the first one arrives (rad).
        clock: the robot's own clock (:class:`~needlebot.link.clocks.SimClock`), or None: the
            two ends share one.

    Raises:
        UserError: an uplink that is not a plain delay of whole physics steps, or a lossy
            downlink.
    """

    def __init__(
        self,
        params: LinkParams,
        seed: int,
        dt_s: float,
        t0_s: float,
        u0_rad: np.ndarray,
        clock: SimClock | None = None,
    ) -> None:
        up, down = params.uplink, params.downlink
        if up != ChannelParams(delay_ms=up.delay_ms):
            raise UserError("a constant command path needs an uplink of a plain delay")
        if down.loss or down.burst_loss or down.fifo:
            raise UserError("a constant command path needs a downlink without loss or fifo")
        self._delay_steps = whole_steps(up.delay_ms * 1e-3, dt_s, "command delay", True)
        self._no_delay = up.delay_ms == 0
        self._dt = float(dt_s)
        self._t0 = float(t0_s)
        self.clock = clock
        if clock is not None:
            clock.attach(params, seed)
        # the downlink draws as a Link's does: the second child of the seed, its own channel
        self._down = Channel(down, np.random.SeedSequence(seed).spawn(2)[1])
        steady = (
            down.jitter == "none"
            and down.drift_to_ms is None
            and not down.reorder
            and not down.walk_ms_per_sqrt_s
        )
        # a steady downlink's delay draws nothing: one draw stands for them all
        self._down_fixed_ms = self._down.delay_ms(0.0) if steady else None
        self.applied = np.asarray(u0_rad, dtype=float)
        self._flight_up: deque[tuple[int, int, float, np.ndarray]] = deque()
        self._flight_down: deque[tuple[float, np.ndarray, LinkEcho]] = deque()
        self._meas_seq = 0
        # the command in force, echoed to the controller: (seq, sent_s, applied_s); the last
        # one received is always the one in force (applied on arrival, never out of order)
        self._cmd: tuple[int, float, float] = (-1, math.nan, math.nan)
        self.change_steps: list[int] = []
        self.change_values: list[np.ndarray] = []

    def time_of(self, step: int) -> float:
        """The time (s) of physics step ``step``."""
        return self._t0 + step * self._dt

    def robot_sample(self, t_s: float, encoders_m: np.ndarray) -> None:
        """The robot reads its encoders (4,) m at ``t_s`` and sends them with its echoes."""
        seq_cmd, sent_cmd, applied_cmd = self._cmd
        sent, received = t_s, applied_cmd
        if self.clock is not None:  # the robot's stamps, as the controller's estimate reads them
            self.clock.exchange(t_s)
            e = self.clock.error_s(t_s)
            sent, applied_cmd, received = t_s + e, applied_cmd + e, applied_cmd + e
        fixed = self._down_fixed_ms
        delay_ms = fixed if fixed is not None else self._down.delay_ms(sent)
        arrival = sent + delay_ms * 1e-3
        row = 0 if seq_cmd >= 0 else -1
        echo = new_tuple(
            LinkEcho,
            (self._meas_seq, sent, arrival, seq_cmd, row, sent_cmd, applied_cmd,
             seq_cmd, sent_cmd, received),
        )  # fmt: skip
        self._meas_seq += 1
        self._flight_down.append((arrival, encoders_m, echo))

    def receive(self, t_s: float) -> tuple[np.ndarray, LinkEcho] | None:
        """The newest measurement arrived at the controller by ``t_s`` (its blocks (4,) m and
        its echo), or None when nothing newer than the last one has arrived."""
        flight = self._flight_down
        due = t_s + _DUE_EPS_S
        last = -1
        for i, item in enumerate(flight):  # in sending order: the newest due one wins
            if item[0] <= due:
                last = i
        if last < 0:
            return None
        for _ in range(last):  # older ones arriving later would be ignored: drop them now
            flight.popleft()
        _, blocks, echo = flight.popleft()
        return blocks, echo

    def send(
        self, t_s: float, seq: int, plan_rad: np.ndarray, period_s: float, apply_s: float | None
    ) -> None:
        """Send a command plan (k, 4) rad at ``t_s``; its row 0 is applied on arrival."""
        step = int(round((t_s - self._t0) / self._dt))
        self._flight_up.append((step + self._delay_steps, seq, t_s, plan_rad[0]))

    def _take(self, plant: Plant, step: int) -> None:
        """Set the commands due at ``step`` on the plant (the newest if several)."""
        flight = self._flight_up
        _, seq, sent_s, u = flight.popleft()
        while flight and flight[0][0] <= step:
            _, seq, sent_s, u = flight.popleft()
        # a command that crossed no delay comes into force at its sending time exactly, any
        # other at the time of the physics step that takes it in
        self._cmd = (seq, sent_s, sent_s if self._no_delay else self.time_of(step))
        self.applied = u
        plant.set_checked_command(u)  # the loop has checked it: 4 finite angles
        self.change_steps.append(step)
        self.change_values.append(u)

    def apply_now(self, plant: Plant, step: int) -> np.ndarray:
        """Apply what is due at ``step`` (a command with no delay); the command in force."""
        flight = self._flight_up
        if flight and flight[0][0] <= step:
            self._take(plant, step)
        return self.applied

    def advance(self, plant: Plant, step: int, end: int) -> int:
        """Step the physics from ``step`` to ``end``, switching the command at the physics step
        each one arrives. Returns ``end``."""
        flight = self._flight_up
        while step < end:
            if flight and flight[0][0] <= step:
                self._take(plant, step)
            nxt = flight[0][0] if flight else end
            stop = nxt if step < nxt < end else end
            plant.step(stop - step)
            step = stop
        return step

    def stats(self) -> dict[str, float]:
        """Nothing to report: a constant delay loses no packet."""
        return {}
