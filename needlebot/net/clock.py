"""The controller's estimate of the robot's clock: offset and drift from NTP-style exchanges.

One exchange: the controller sends at t1 (its clock), the robot receives at t2 and replies at t3
(the robot's clock), the controller receives at t4. With one-way delays d_up and d_down,

    offset = ((t2 - t1) + (t3 - t4)) / 2 = theta + (d_up - d_down) / 2
    rtt    = (t4 - t1) - (t3 - t2)       = d_up + d_down

so an exchange's offset is exact when the two ways are equally fast, and the error of one under
jitter is at most half its round trip. Minimum-RTT filtering: the exchanges are put in bins of
``bin_s`` of controller time and each bin keeps its fastest exchange (the least queueing); the
offset and the drift are the least-squares line through the last ``bins`` completed bins'
offsets, each weighed by the inverse of its round trip's excess over the fastest. What no
exchange can see is a *constant* asymmetry of the two ways' minimum delays: it stays in the
offset as half the difference, unless it is stated (``asymmetry_ms``, the uplink's minimum
one-way delay minus the downlink's, a calibration as IEEE 1588's ``delayAsymmetry``;
``docs/net.md``).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from needlebot.core.errors import UserError

#: Round-trip excess (s) at which a bin's weight in the fit halves.
_RTT_FLOOR_S = 0.2e-3


class ClockEstimator:
    """Offset (robot - controller, s) and drift (robot's rate error, ppm) of the robot's clock.

    Args:
        bin_s: controller time (s) whose exchanges share one minimum-RTT pick, > 0.
        bins: bins kept for the fit, >= 2.
        min_span_s: span of the bins (s) before a drift is fitted (before: the drift is 0 and
            the offset the fastest exchange's).
        asymmetry_ms: the uplink's minimum one-way delay minus the downlink's (ms), when known.
    """

    def __init__(
        self,
        bin_s: float = 1.0,
        bins: int = 60,
        min_span_s: float = 5.0,
        asymmetry_ms: float = 0.0,
    ) -> None:
        if not (math.isfinite(asymmetry_ms) and abs(asymmetry_ms) <= 2000.0):
            raise UserError(f"clock asymmetry must be within +-2000 ms, got {asymmetry_ms!r}")
        self._half_asym_s = 0.5 * asymmetry_ms * 1e-3
        if not (math.isfinite(bin_s) and bin_s > 0):
            raise UserError(f"clock bin_s must be > 0 s, got {bin_s!r}")
        if int(bins) != bins or bins < 2:
            raise UserError(f"clock bins must be an integer >= 2, got {bins!r}")
        self.bin_s = float(bin_s)
        self.min_span_s = float(min_span_s)
        # per bin: (bin index, rtt, time, offset) of its fastest exchange
        self._bins: deque[list[float]] = deque(maxlen=int(bins))
        self.samples = 0
        self.min_rtt_s = math.inf
        self._fit: tuple[float, float, float] | None = None  # (t_ref, offset at t_ref, rate)

    def add(self, t1_s: float, t2_s: float, t3_s: float, t4_s: float) -> None:
        """One exchange: t1, t4 in the controller's clock, t2, t3 in the robot's (s)."""
        rtt = (t4_s - t1_s) - (t3_s - t2_s)
        if not math.isfinite(rtt) or rtt < 0:
            return  # impossible timestamps: not an exchange
        offset = 0.5 * ((t2_s - t1_s) + (t3_s - t4_s)) - self._half_asym_s
        t_mid = 0.5 * (t1_s + t4_s)
        index = math.floor(t_mid / self.bin_s)
        self.samples += 1
        self.min_rtt_s = min(self.min_rtt_s, rtt)
        if self._bins and self._bins[-1][0] == index:
            if rtt < self._bins[-1][1]:
                self._bins[-1] = [index, rtt, t_mid, offset]
            else:
                return
        elif self._bins and index < self._bins[-1][0]:
            return  # a reply that was overtaken by a later bin's: too late to matter
        else:
            self._bins.append([index, rtt, t_mid, offset])
        self._refit()

    def _refit(self) -> None:
        data = np.asarray(self._bins, dtype=float)
        if len(data) >= 3:
            data = data[:-1]  # the newest bin is still filling: its pick may not be fast yet
        t, off, rtt = data[:, 2], data[:, 3], data[:, 1]
        if len(data) < 2 or t[-1] - t[0] < self.min_span_s:
            best = int(np.argmin(rtt))
            self._fit = (float(t[best]), float(off[best]), 0.0)
            return
        # a bin's offset is off by at most half its excess round trip: weigh it by that
        weight = 1.0 / (rtt - rtt.min() + _RTT_FLOOR_S)
        t_ref = float(t[-1])
        rate, intercept = np.polyfit(t - t_ref, off, 1, w=weight)
        self._fit = (t_ref, float(intercept), float(rate))

    @property
    def ready(self) -> bool:
        """Whether any exchange has been taken."""
        return self._fit is not None

    def offset_s(self, t_ctrl_s: float) -> float:
        """Robot clock - controller clock (s) at controller time ``t_ctrl_s``; 0 before any
        exchange."""
        if self._fit is None:
            return 0.0
        t_ref, offset, rate = self._fit
        return offset + rate * (t_ctrl_s - t_ref)

    @property
    def drift_ppm(self) -> float:
        """The robot's clock rate minus the controller's (ppm); 0 before it is fitted."""
        return 0.0 if self._fit is None else self._fit[2] * 1e6

    def to_robot(self, t_ctrl_s: float) -> float:
        """A controller time (s) in the robot's clock, by the estimate."""
        return t_ctrl_s + self.offset_s(t_ctrl_s)

    def to_controller(self, t_robot_s: float) -> float:
        """A robot time (s) in the controller's clock, by the estimate."""
        return t_robot_s - self.offset_s(t_robot_s - self.offset_s(t_robot_s))
