"""The robot side of the link (part of the plant model): a playout buffer of command plans.

Each :class:`~needlebot.link.packets.CommandPacket` carries a plan of k commands spaced by its
``period_s``. Row j of a packet starts at

- mode ``"arrival"``: arrival + j period (the command is applied on arrival: a plain transport
  delay that jitters with the link);
- mode ``"playout"``: t0 + j period with t0 = the packet's ``apply_s`` if it has one, else its
  ``sent_s`` + ``playout_delay_ms``: a constant delay as long as the packets arrive in time; a
  late packet starts at its arrival, with the row its planned schedule has reached.

At any time the plan in force is that of the newest packet (highest ``seq``) whose start has
come; its row is the last one started, the last row held when the plan runs out. A packet older
than the one in force is ignored, so reordering never brings an older command back, and a lost
packet is bridged by the rows of the one before. The buffer echoes what is in force back to the
controller in the measurement packets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_DELAY_MS
from needlebot.link.packets import CommandPacket, MeasurementPacket, new_tuple

_EPS = 1e-9
#: Fraction of a period before a row's end within which the row is found again by arithmetic.
_ROW_MARGIN = 1e-6
PlayoutMode = Literal["arrival", "playout"]


@dataclass(frozen=True)
class PlayoutParams:
    """Robot-side playout.

    Attributes:
        mode: ``"arrival"`` (apply on arrival) or ``"playout"`` (apply at the planned time).
        playout_delay_ms: delay from a packet's ``sent_s`` to its row 0 in ``"playout"`` mode when
            the packet has no ``apply_s`` (ms), 0..1000.
    """

    mode: PlayoutMode = "arrival"
    playout_delay_ms: float = field(default=0.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))

    def __post_init__(self) -> None:
        if self.mode not in ("arrival", "playout"):
            raise UserError(
                f"playout mode = {self.mode!r} is unknown; choose 'arrival' or 'playout'"
            )
        check_fields(self, "playout")


class Received(NamedTuple):
    """The command packet the robot took in last, as echoed back (-1 / nan: none yet)."""

    seq: int = -1
    sent_s: float = math.nan
    received_s: float = math.nan


class Playout:
    """Playout buffer: ``receive`` packets, ask ``command_at`` the command in force."""

    def __init__(self, params: PlayoutParams | None = None) -> None:
        self.params = params if params is not None else PlayoutParams()
        self._delay_s = self.params.playout_delay_ms * 1e-3
        self._arrival = self.params.mode == "arrival"
        self._waiting: list[tuple[int, float, CommandPacket]] = []  # (seq, start_s, packet)
        self._first_start_s = math.inf  # the earliest start among the waiting packets
        self._active: CommandPacket | None = None
        self._active_start_s = 0.0
        self._row = -1
        self._applied_s = math.nan
        self._rx = Received()
        self._in_force = (-1, -1)
        # the row found last at _row_from_s (s) holds until _row_until_s; it ends at _next_row_s
        self._row_from_s = math.inf
        self._row_until_s = -math.inf
        self._next_row_s = math.inf
        self._u = np.zeros(4)

    def receive(self, packet: CommandPacket, arrival_s: float) -> None:
        """Take in a packet that arrived at ``arrival_s`` (s); older than the one in force (or a
        duplicate): ignored."""
        self._rx = new_tuple(Received, (packet.seq, packet.sent_s, arrival_s))
        if self._active is not None and packet.seq <= self._active.seq:
            return
        if self._arrival:
            start = arrival_s
        else:
            # a late packet (start before its arrival) keeps its schedule: it takes over at once,
            # at the row the schedule has reached
            start = packet.apply_s if packet.apply_s is not None else packet.sent_s + self._delay_s
        self._waiting.append((packet.seq, start, packet))
        if start < self._first_start_s:
            self._first_start_s = start

    def _promote(self, t_s: float) -> None:
        """Put the newest started packet in force (called once the earliest start has come)."""
        waiting = self._waiting
        if len(waiting) == 1:  # the common case: the one waiting packet has started
            best = waiting[0]
            self._waiting = []
            self._first_start_s = math.inf
        else:
            found = None
            for item in waiting:
                if item[1] <= t_s + _EPS and (found is None or item[0] > found[0]):
                    found = item
            if found is None:
                return
            best = found
            self._waiting = [w for w in waiting if w[0] > best[0]]
            self._first_start_s = min((w[1] for w in self._waiting), default=math.inf)
        self._active = best[2]
        self._active_start_s = best[1]
        self._row = -1
        self._row_until_s = -math.inf

    def command_at(self, t_s: float) -> np.ndarray | None:
        """The (4,) command (rad) in force at ``t_s`` (s), or None before the first packet.
        Times must not decrease between calls."""
        if self._first_start_s <= t_s + _EPS:  # a waiting packet has started
            self._promote(t_s)
        if self._row_from_s <= t_s < self._row_until_s:  # the common case: the row found last
            return self._u
        pkt = self._active
        if pkt is None:
            return None
        plan, start, period = pkt.plan_rad, self._active_start_s, pkt.period_s
        k = len(plan)
        row = int((t_s - start) / period + _EPS)
        row = min(max(row, 0), k - 1)
        if row != self._row:
            self._row = row
            self._applied_s = t_s
            self._in_force = (pkt.seq, row)
        # times before this bound give the same row (the margin is far above the rounding of
        # the row's arithmetic, far below a physics step): a later call can skip the arithmetic
        self._next_row_s = start + (row + 1) * period if row + 1 < k else math.inf
        self._row_from_s = t_s
        self._row_until_s = self._next_row_s - _ROW_MARGIN * period
        self._u = plan[row]
        return self._u

    def next_change_s(self, t_s: float) -> float:
        """Earliest time after ``t_s`` at which the command in force may change (s; inf: none
        unless a new packet arrives)."""
        nxt = math.inf
        pkt = self._active
        if pkt is not None:
            if self._row_from_s <= t_s < self._row_until_s:  # in the row found last: its end
                nxt = self._next_row_s
            else:
                row = int((t_s - self._active_start_s) / pkt.period_s + _EPS)
                if row + 1 < len(pkt.plan_rad):
                    nxt = self._active_start_s + (row + 1) * pkt.period_s
        for _, start, _ in self._waiting:
            if t_s + _EPS < start < nxt:
                nxt = start
        return nxt

    @property
    def in_force(self) -> tuple[int, int]:
        """(seq, row) of the command in force, (-1, -1) before the first."""
        return self._in_force

    def measurement(self, seq: int, t_s: float, blocks_m: np.ndarray) -> MeasurementPacket:
        """A measurement packet of ``blocks_m`` (4,) (m) read at ``t_s`` (s), with the echoes."""
        pkt = self._active
        if pkt is None:
            return MeasurementPacket(seq, t_s, blocks_m, -1, -1, math.nan, math.nan, *self._rx)
        # positionally (seq, sent_s, blocks_m, cmd_seq, cmd_row, cmd_sent_s, cmd_applied_s,
        # then the rx fields): made every control period
        return new_tuple(
            MeasurementPacket,
            (seq, t_s, blocks_m, pkt.seq, self._row, pkt.sent_s, self._applied_s) + self._rx,
        )
