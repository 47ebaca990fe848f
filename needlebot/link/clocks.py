"""The robot's own clock in the simulated loop (``LoopParams.clock_offset_ms``,
``clock_drift_ppm``): the controller estimates it as the real processes do.

The robot's clock reads r(t) = t + theta(t), theta(t) = offset + drift t (t the simulation's
time). Every control period an NTP-style exchange crosses the link's channels (their own random
draws, so the command and measurement packets draw as before) and reaches the controller's
:class:`~needlebot.net.clock.ClockEstimator` when its reply arrives. With e(t) = theta(t) minus
the estimate, the robot's timestamps reach the controller e late and a row planned for t takes
effect at t - e.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from needlebot.link.channel import Channel
from needlebot.link.link import LinkParams
from needlebot.net.clock import ClockEstimator


class SimClock:
    """The robot's clock and the controller's estimate of it in one simulated run.

    Args:
        offset_ms: the robot's clock ahead at t = 0 (ms).
        drift_ppm: its rate error (ppm).
        asymmetry_ms: the asymmetry stated to the estimate (ms; see ``docs/net.md``).
    """

    def __init__(self, offset_ms: float, drift_ppm: float, asymmetry_ms: float = 0.0) -> None:
        self.offset_s = offset_ms * 1e-3
        self.rate = drift_ppm * 1e-6
        self.estimator = ClockEstimator(asymmetry_ms=asymmetry_ms)
        self._pending: deque[tuple[float, float, float, float]] = deque()
        self._up: Channel | None = None
        self._down: Channel | None = None

    def attach(self, params: LinkParams, seed: int) -> None:
        """Draw the exchanges' delays from channels of ``params`` seeded apart from the link's."""
        up, down = np.random.SeedSequence([seed, 0x5C0C]).spawn(2)
        self._up = Channel(params.uplink, up)
        self._down = Channel(params.downlink, down)

    def theta_s(self, t_s: float) -> float:
        """Robot clock - true time (s) at ``t_s``."""
        return self.offset_s + self.rate * t_s

    def exchange(self, t_s: float) -> None:
        """Send one exchange at ``t_s`` and take in the replies that have arrived by then."""
        while self._pending and self._pending[0][3] <= t_s:
            self.estimator.add(*self._pending.popleft())
        if self._up is None or self._down is None:
            return
        d_up = self._up.delay_ms(t_s) * 1e-3
        d_down = self._down.delay_ms(t_s) * 1e-3
        if self._up.lost_now() or self._down.lost_now():
            return
        t2 = t_s + d_up + self.theta_s(t_s + d_up)
        t4 = t_s + d_up + d_down
        self._pending.append((t_s, t2, t2, t4))
        if len(self._pending) > 1 and self._pending[-2][3] > t4:  # keep arrival order
            self._pending = deque(sorted(self._pending, key=lambda x: x[3]))

    def error_s(self, t_s: float) -> float:
        """e(t): the robot's clock minus the controller's estimate of it, less true time (s)."""
        return self.theta_s(t_s) - self.estimator.offset_s(t_s)
