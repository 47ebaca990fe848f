"""Parameters of one closed-loop run: timing, injected delays, CT imaging, the link."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from needlebot.core.errors import UserError
from needlebot.link import LinkParams, PlayoutParams

#: Longest transport delay accepted (ms).
MAX_DELAY_MS = 1000


@dataclass(frozen=True)
class ImagingParams:
    """CT imaging of the needle tip: a slower, noisy, delayed measurement.

    Attributes:
        enabled: deliver tip images to the controller at all.
        period_s: time between images (s); rounded to whole control periods.
        noise_m: std of the Gaussian noise per coordinate (m).
        delay_s: latency from capture to delivery (s); rounded to whole control periods.
    """

    enabled: bool = False
    period_s: float = 0.5
    noise_m: float = 0.2e-3
    delay_s: float = 0.3


@dataclass(frozen=True)
class LoopParams:
    """Timing and latency of one closed-loop run.

    Attributes:
        ts_s: control period (s); a whole number of physics steps.
        duration_s: run length (s); samples at 0, Ts, ..., duration.
        command_delay_ms: transport delay of the command, controller -> motor driver (ms, 0-1000).
        measurement_delay_ms: delay of the encoder reading reaching the controller (ms).
        measurement_jitter_ms: extra measurement delay drawn uniformly from 0..jitter (ms).
        imaging: the optional CT tip measurement.
        lead_in_s: time (s) the loop runs before t = 0 with the plant at rest and the reference
            held at its first row, so a controller with preview can send, through the delay,
            the commands the start of the motion needs; not logged (the log starts at t = 0).
        seed: seed of the loop's own random sources (jitter, imaging noise, the link).
        link: the remote link (:class:`~needlebot.link.LinkParams`), or None for the constant
            preset of ``command_delay_ms`` (which must then be 0 when a link is given, as must
            the measurement delay and jitter: the link's downlink models those).
        playout: the robot's playout buffer (part of the plant model), used with a ``link``:
            ``"playout"`` applies each row of a command plan at its planned time (the
            controller's, or sender time + ``playout_delay_ms``), or on arrival when later,
            bridging a lost packet with the plan of the one before; ``"arrival"`` applies each
            packet on arrival.
        live_reference: the reference is streamed live by an operator: every preview row the
            controller gets is the current reference row (no future knowledge).
    """

    ts_s: float = 0.01
    duration_s: float = 10.0
    command_delay_ms: float = 0
    measurement_delay_ms: float = 0
    measurement_jitter_ms: float = 0
    imaging: ImagingParams = field(default_factory=ImagingParams)
    lead_in_s: float = 0.0
    seed: int = 0
    link: LinkParams | None = None
    playout: PlayoutParams = field(default_factory=lambda: PlayoutParams(mode="playout"))
    live_reference: bool = False

    def __post_init__(self) -> None:
        if self.link is None and self.playout.playout_delay_ms != 0:
            raise UserError(
                f"playout.playout_delay_ms = {self.playout.playout_delay_ms} needs a link "
                "(LoopParams.link); without one the commands are applied on arrival"
            )
        if self.link is not None:
            for name in ("command_delay_ms", "measurement_delay_ms", "measurement_jitter_ms"):
                if getattr(self, name) != 0:
                    raise UserError(
                        f"{name} = {getattr(self, name)} cannot be combined with a link "
                        "(LoopParams.link): give the delay in the link's channels instead"
                    )
        for name in ("command_delay_ms", "measurement_delay_ms", "measurement_jitter_ms"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise UserError(f"{name} must be a non-negative number of ms, got {value!r}")
            if value > MAX_DELAY_MS:
                raise UserError(f"{name} = {value} ms is beyond the {MAX_DELAY_MS} ms limit")
        if self.ts_s <= 0 or self.duration_s <= 0:
            raise UserError("ts_s and duration_s must be positive")
        if not (np.isfinite(self.lead_in_s) and self.lead_in_s >= 0):
            raise UserError(f"lead_in_s must be >= 0 s, got {self.lead_in_s!r}")
