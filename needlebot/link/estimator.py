"""The controller side of the link: delays learned from the echoes in the measurement packets.

Three delays, each a high quantile (default the 95th percentile) of its last ``window`` samples
(recomputed every few samples):

- uplink: robot arrival time - sender time of the command packet the robot received last
  (each packet counted once, whatever its order);
- downlink: controller arrival time - robot send time of each measurement packet;
- command: robot application time of the command row in force - the time it was meant for
  (``cmd_sent_s`` + row * the controller's period): what the controller must predict through.

The controller is never told the link's parameters; it learns them from the link itself.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from needlebot.core.errors import UserError
from needlebot.link.packets import LinkEcho, MeasurementPacket

#: Samples added between recomputations of a window's quantile (the delays change slowly; the
#: partial sort is most of the estimator's cost).
_REFRESH = 8
#: Command packets remembered to count each one once (reordering reaches at most this far back).
_RX_MEMORY = 64


class _Window:
    """The last ``size`` samples and a cached quantile of them, refreshed every ``_REFRESH``
    samples. A bounded deque (adding a sample, every control period, is one append) and the
    same samples in a numpy ring, which the quantile reads without converting Python floats."""

    def __init__(self, size: int, quantile: float) -> None:
        self._buf: deque[float] = deque(maxlen=size)
        self._ring = np.empty(size)
        self._next = 0  # the ring's slot for the next sample: its oldest once full
        self.size = size
        self._q = quantile
        self._cache: float | None = None
        self._stale = 0

    def add(self, value: float) -> None:
        self._buf.append(value)
        i = self._next
        self._ring[i] = value
        self._next = i + 1 if i + 1 < self.size else 0
        self._stale += 1

    @property
    def count(self) -> int:
        return len(self._buf)

    def spread(self) -> float:
        if not self._buf:
            return math.inf
        return float(max(self._buf) - min(self._buf))

    def stale(self) -> bool:
        """Whether :meth:`quantile` would recompute (never computed, or ``_REFRESH`` samples
        added since)."""
        return self._cache is None or self._stale >= _REFRESH

    def quantile(self) -> float:
        cached = self._cache
        if cached is None or self.stale():
            self._stale = 0
            n = len(self._buf)
            ring, i = self._ring, self._next
            # oldest first, as in the deque (the selection's input order, hence its result)
            data = ring[:n].copy() if n < self.size else np.concatenate((ring[i:], ring[:i]))
            kth = min(int(math.ceil(self._q * (n - 1))), n - 1)
            data.partition(kth)  # np.partition's own selection, in place on the copy
            cached = self._cache = float(data[kth])
        return cached


class DelayEstimator:
    """Learns the link's delays from measurement packets.

    Args:
        period_s: the controller's period, the spacing of its plan rows (s), > 0.
        window: samples kept per delay, >= 1.
        quantile: quantile reported, 0..1 (1: the window's maximum).
        min_samples: samples needed before an estimate is reported, 1..window.
    """

    def __init__(
        self, period_s: float, window: int = 256, quantile: float = 0.95, min_samples: int = 10
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise UserError(f"estimator period_s must be > 0 s, got {period_s!r}")
        if int(window) != window or window < 1:
            raise UserError(f"estimator window must be a positive integer, got {window!r}")
        if not 0.0 <= quantile <= 1.0:
            raise UserError(f"estimator quantile = {quantile!r} is outside 0..1")
        if int(min_samples) != min_samples or not 1 <= min_samples <= window:
            raise UserError(f"estimator min_samples = {min_samples!r} is outside 1..{window}")
        self.period_s = float(period_s)
        self.min_samples = int(min_samples)
        self._up = _Window(int(window), quantile)
        self._down = _Window(int(window), quantile)
        self._cmd = _Window(int(window), quantile)
        # recent echoes, to count each command packet once: the set to look up, the deque to
        # forget the oldest
        self._rx_seen: set[int] = set()
        self._rx_order: deque[int] = deque()
        self._in_force = (-1, -1)
        self.newest_seq = -1

    def observe(self, arrival_s: float, packet: MeasurementPacket | LinkEcho) -> bool:
        """Take the samples of a measurement packet that arrived at ``arrival_s`` (s). Returns
        whether it is the newest measurement so far (an older one arrived out of order)."""
        self._down.add(arrival_s - packet.sent_s)
        rx_seq = packet.rx_seq
        if rx_seq >= 0 and rx_seq not in self._rx_seen:
            self._rx_seen.add(rx_seq)
            self._rx_order.append(rx_seq)
            if len(self._rx_order) > _RX_MEMORY:
                self._rx_seen.discard(self._rx_order.popleft())
            self._up.add(packet.rx_received_s - packet.rx_sent_s)
        in_force = (packet.cmd_seq, packet.cmd_row)
        if packet.cmd_seq >= 0 and in_force > self._in_force:
            self._in_force = in_force
            meant_s = packet.cmd_sent_s + packet.cmd_row * self.period_s
            self._cmd.add(packet.cmd_applied_s - meant_s)
        if packet.seq > self.newest_seq:
            self.newest_seq = packet.seq
            return True
        return False

    def _get(self, window: _Window) -> float | None:
        return window.quantile() if window.count >= self.min_samples else None

    def settled(self, fraction: float = 0.25) -> bool:
        """Whether the uplink window holds at least ``fraction`` of its size in samples."""
        return self._up.count >= fraction * self._up.size

    def uplink_spread_s(self) -> float:
        """Range (max - min) of the uplink window's samples (s; inf before the first)."""
        return self._up.spread()

    def uplink_steady(self, tolerance_s: float, min_samples: int = 5) -> bool:
        """Whether the uplink delay is steady: at least ``min_samples`` samples, all within
        ``tolerance_s`` (s) of each other. A few samples of a jittery link can fall close
        together by chance; ``min_samples`` makes that unlikely."""
        return self._up.count >= min_samples and self._up.spread() < tolerance_s

    def uplink_due(self) -> bool:
        """Whether :meth:`uplink_s` would give a new value (the uplink window has enough samples
        and its cached quantile is due to be recomputed); until then it gives the same one."""
        return self._up.count >= self.min_samples and self._up.stale()

    def uplink_s(self) -> float | None:
        """Uplink (command) one-way delay estimate (s), None until enough samples."""
        return self._get(self._up)

    def downlink_s(self) -> float | None:
        """Downlink (measurement) one-way delay estimate (s), None until enough samples."""
        return self._get(self._down)

    def command_delay_s(self) -> float | None:
        """Delay from a command row's meant time to its application (s), None until enough."""
        return self._get(self._cmd)

    def round_trip_s(self) -> float | None:
        """Uplink + downlink estimate (s), None until both have enough samples."""
        up, down = self.uplink_s(), self.downlink_s()
        return None if up is None or down is None else up + down
