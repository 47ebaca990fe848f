"""One direction of the link: delay, jitter, loss (independent and bursty), reordering, drift.

A packet sent at t (s) arrives at t + D, where D (ms) is the base delay at t plus a jitter draw:

- base delay: ``delay_ms``; or drifting linearly to ``drift_to_ms`` over ``drift_duration_s``
  (then held); plus, optionally, a random walk of ``walk_ms_per_sqrt_s`` (std after one second),
  kept within ``walk_min_ms``..``walk_max_ms``;
- jitter (``jitter``): ``"none"``; ``"uniform"``: uniform on base +- ``jitter_ms``;
  ``"normal"``: normal, std ``jitter_ms``; ``"gamma"``: base + a gamma variable of shape
  ``gamma_shape`` and std ``jitter_ms`` (the base is then the minimum delay, the mean
  base + ``jitter_ms`` sqrt(``gamma_shape``): the long right tail of queueing); any draw below
  zero is clipped to zero;
- loss: each packet independently with probability ``loss``, plus Gilbert-Elliott bursts: a
  two-state Markov chain per packet (good <-> bad) whose bad state drops every packet, with a
  stationary bad fraction ``burst_loss`` and mean bad run ``burst_length`` packets
  (P(good -> bad) = burst_loss / (burst_length (1 - burst_loss)), P(bad -> good) = 1 /
  burst_length);
- reordering: packets overtake each other whenever the jitter allows; in addition, with
  probability ``reorder``, a packet is held back ``reorder_delay_ms`` more; with ``fifo`` no
  packet may overtake (each arrives no earlier than the one sent before it).

Random draws come in blocks from seeded numpy generators, one per kind of draw, so that changing
one parameter (say the loss) leaves the other draws (the jitter) as they were.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_DELAY_MS

_BLOCK = 512
Jitter = Literal["none", "uniform", "normal", "gamma"]
_JITTERS = ("none", "uniform", "normal", "gamma")


@dataclass(frozen=True)
class ChannelParams:
    """One direction of the link (see the module docstring for the model). Units in the names.

    Attributes:
        delay_ms: base one-way delay (ms), 0..1000.
        jitter: jitter distribution: "none", "uniform", "normal", "gamma".
        jitter_ms: uniform: half-width; normal and gamma: standard deviation (ms), 0..1000.
        gamma_shape: shape of the gamma jitter, > 0.
        loss: probability of an independent loss per packet, 0..1.
        burst_loss: stationary fraction of packets in the Gilbert-Elliott bad state, 0..<1.
        burst_length: mean run of the bad state (packets), >= 1.
        reorder: probability that a packet is held back ``reorder_delay_ms`` more, 0..1.
        reorder_delay_ms: extra delay of a held-back packet (ms), 0..1000.
        fifo: packets never overtake each other.
        drift_to_ms: base delay reached at ``drift_duration_s`` (ms, 0..1000), or None.
        drift_duration_s: duration of the linear drift (s), > 0.
        walk_ms_per_sqrt_s: random-walk std of the base delay after 1 s (ms), >= 0.
        walk_min_ms, walk_max_ms: bounds of the random walk (ms), 0..1000.
    """

    delay_ms: float = field(default=0.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    jitter: Jitter = "none"
    jitter_ms: float = field(default=0.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    gamma_shape: float = field(default=2.0, metadata=bounds(1e-3, 1e3))
    loss: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    burst_loss: float = field(default=0.0, metadata=bounds(0.0, 0.999))
    burst_length: float = field(default=1.0, metadata=bounds(1.0, 1e6, "packets"))
    reorder: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    reorder_delay_ms: float = field(default=0.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    fifo: bool = False
    drift_to_ms: float | None = field(default=None, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    drift_duration_s: float = field(default=10.0, metadata=bounds(1e-6, 1e6, "s"))
    walk_ms_per_sqrt_s: float = field(default=0.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms/sqrt(s)"))
    walk_min_ms: float = field(default=0.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    walk_max_ms: float = field(default=MAX_DELAY_MS, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))

    def __post_init__(self) -> None:
        check_fields(self, "link")
        if self.jitter not in _JITTERS:
            raise UserError(
                f"link jitter = {self.jitter!r} is unknown; choose one of {', '.join(_JITTERS)}"
            )
        if self.walk_min_ms > self.walk_max_ms:
            raise UserError(
                f"link walk_min_ms = {self.walk_min_ms} must not exceed walk_max_ms = "
                f"{self.walk_max_ms}"
            )
        if self.jitter != "none" and self.jitter_ms == 0:
            raise UserError(f"link jitter = {self.jitter!r} needs jitter_ms > 0")
        if self.jitter == "none" and self.jitter_ms != 0:
            raise UserError(f"link jitter_ms = {self.jitter_ms} needs a jitter distribution")

    @property
    def p_good_to_bad(self) -> float:
        """Gilbert-Elliott transition probability good -> bad per packet."""
        return self.burst_loss / (self.burst_length * (1.0 - self.burst_loss))

    @property
    def p_bad_to_good(self) -> float:
        """Gilbert-Elliott transition probability bad -> good per packet."""
        return 1.0 / self.burst_length

    def base_delay_ms(self, t_s: float) -> float:
        """Base delay at time ``t_s`` (ms), the drift included and the random walk excluded."""
        if self.drift_to_ms is None:
            return self.delay_ms
        frac = min(max(t_s / self.drift_duration_s, 0.0), 1.0)
        return self.delay_ms + (self.drift_to_ms - self.delay_ms) * frac


class _Stream:
    """Pre-drawn blocks of one kind of random variable (fewer Python calls per packet)."""

    def __init__(self, rng: np.random.Generator, draw: Any) -> None:
        self._rng = rng
        self._draw = draw
        self._buf: list[float] = draw(rng, _BLOCK).tolist()  # Python floats, converted once
        self._i = 0

    def next(self) -> float:
        i = self._i
        if i == _BLOCK:
            self._buf = self._draw(self._rng, _BLOCK).tolist()
            i = 0
        self._i = i + 1
        return self._buf[i]


class Channel:
    """One direction of a link: ``send`` packets in, ``due`` packets out.

    Args:
        params: the channel model.
        seed: seed (int or :class:`numpy.random.SeedSequence`) of its random draws.
    """

    def __init__(self, params: ChannelParams, seed: int | np.random.SeedSequence = 0) -> None:
        self.params = params
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        r_jit, r_loss, r_burst, r_reord, r_walk = (np.random.default_rng(s) for s in seq.spawn(5))
        p = params
        self._jitter = _jitter_stream(p, r_jit)
        self._loss = _Stream(r_loss, lambda g, n: g.random(n))
        self._burst = _Stream(r_burst, lambda g, n: g.random(n))
        self._reorder = _Stream(r_reord, lambda g, n: g.random(n))
        self._walk = _Stream(r_walk, lambda g, n: g.standard_normal(n))
        self._heap: list[tuple[float, int, Any]] = []
        self._count = 0
        self._bad = False
        self._walk_ms = 0.0
        self._walk_t_s: float | None = None
        self._last_arrival_s = -math.inf
        self.sent = 0
        self.lost = 0
        # the parameters each packet reads, looked up once (the same values)
        self._drifts = p.drift_to_ms is not None
        self._walks = p.walk_ms_per_sqrt_s > 0
        self._bursts = p.burst_loss > 0
        self._p_good_to_bad, self._p_bad_to_good = p.p_good_to_bad, p.p_bad_to_good
        self._delay_ms, self._reorder_p, self._loss_p, self._fifo = (
            p.delay_ms, p.reorder, p.loss, p.fifo
        )

    def delay_ms(self, t_s: float) -> float:
        """Draw the delay (ms) of a packet sent at ``t_s`` (jitter, drift and walk included)."""
        base = self.params.base_delay_ms(t_s) if self._drifts else self._delay_ms
        if self._walks:
            base = self._walk_base_ms(t_s, base)
        if self._jitter is not None:
            base += self._jitter.next()
        if self._reorder_p > 0 and self._reorder.next() < self._reorder_p:
            base += self.params.reorder_delay_ms
        return base if base > 0.0 else 0.0

    def _walk_base_ms(self, t_s: float, base_ms: float) -> float:
        """``base_ms`` plus the random walk advanced to ``t_s`` (ms)."""
        p = self.params
        if self._walk_t_s is not None:
            dt = max(t_s - self._walk_t_s, 0.0)
            self._walk_ms += p.walk_ms_per_sqrt_s * math.sqrt(dt) * self._walk.next()
            low, high = p.walk_min_ms - base_ms, p.walk_max_ms - base_ms
            self._walk_ms = min(max(self._walk_ms, low), high)
        self._walk_t_s = t_s
        return base_ms + self._walk_ms

    def lost_now(self) -> bool:
        """Draw whether the next packet is lost (independent loss or a bad-state burst)."""
        if self._bursts:
            u = self._burst.next()
            if self._bad:
                self._bad = u >= self._p_bad_to_good
            else:
                self._bad = u < self._p_good_to_bad
        if self._loss_p > 0 and self._loss.next() < self._loss_p:
            return True
        return self._bad

    def send(self, t_s: float, payload: Any) -> float | None:
        """Send ``payload`` at ``t_s`` (s); its arrival time (s), or None if it is lost."""
        self.sent += 1
        delay = self.delay_ms(t_s)
        if self.lost_now():
            self.lost += 1
            return None
        arrival = t_s + delay * 1e-3
        if self._fifo and arrival < self._last_arrival_s:
            arrival = self._last_arrival_s
        self._last_arrival_s = arrival
        heapq.heappush(self._heap, (arrival, self._count, payload))
        self._count += 1
        return arrival

    def due(self, t_s: float) -> list[tuple[float, Any]]:
        """Every packet arrived by ``t_s`` (s) and not yet taken, as (arrival_s, payload), in
        order of arrival."""
        heap = self._heap
        if not heap or heap[0][0] > t_s + 1e-12:
            return []  # the common case: nothing due
        out = []
        while heap and heap[0][0] <= t_s + 1e-12:
            arrival, _, payload = heapq.heappop(heap)
            out.append((arrival, payload))
        return out

    def next_arrival_s(self) -> float | None:
        """Arrival time (s) of the next packet in flight, or None."""
        return self._heap[0][0] if self._heap else None

    @property
    def in_flight(self) -> int:
        """Packets sent, not lost, not yet taken."""
        return len(self._heap)


def _jitter_stream(p: ChannelParams, rng: np.random.Generator) -> _Stream | None:
    j = p.jitter_ms
    if p.jitter == "uniform":
        return _Stream(rng, lambda g, n: g.uniform(-j, j, n))
    if p.jitter == "normal":
        return _Stream(rng, lambda g, n: g.normal(0.0, j, n))
    if p.jitter == "gamma":
        k = p.gamma_shape
        return _Stream(rng, lambda g, n: g.gamma(k, j / math.sqrt(k), n))
    return None
