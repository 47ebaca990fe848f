"""Parameters of one closed-loop run: timing, injected delays, CT imaging, the link."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_DELAY_MS, MAX_DURATION_S, MAX_SENSOR_NOISE_M
from needlebot.link import LinkParams, PlayoutParams

#: Where the ``[loop.imaging]`` tip measurement comes from.
IMAGING_SOURCES = ("noise", "ct")


@dataclass(frozen=True)
class ImagingParams:
    """CT imaging of the needle tip: a slower, noisy, delayed measurement.

    Attributes:
        enabled: deliver tip images to the controller at all.
        period_s: time between images (s), 0 (excluded)..60; rounded to whole control periods.
        noise_m: std of the Gaussian noise per coordinate (m), 0..1e-3.
        delay_s: latency from capture to delivery (s), 0..1; rounded to whole control periods.
        source: ``"noise"``: the true tip plus Gaussian noise of ``noise_m``; ``"ct"``: a
            synthetic CT slab of the needle around the tip, the tip found from the image (the
            confirmation scan's renderer and finder, :mod:`needlebot.ct.tip_imaging`);
            ``noise_m`` is then unused (the image has its own noise).
        slab_up_mm: ``"ct"``: the slab covers the needle this far up from the tip (mm), 15..60
            (the finder fits the axis over the last 25 mm).
        slab_margin_mm: ``"ct"``: margin of the slab around the needle (mm), 5..30.
        pixel_mm: ``"ct"``: in-plane pixel size (mm), 0.3..2.
        slice_mm: ``"ct"``: slice step (mm), 0.3..5.
    """

    enabled: bool = False
    period_s: float = field(default=0.5, metadata=bounds(0.0, 60.0, "s", low_open=True))
    noise_m: float = field(default=0.2e-3, metadata=bounds(0.0, MAX_SENSOR_NOISE_M, "m"))
    delay_s: float = field(default=0.3, metadata=bounds(0.0, MAX_DELAY_MS * 1e-3, "s"))
    source: str = "noise"
    slab_up_mm: float = field(default=25.0, metadata=bounds(15.0, 60.0, "mm"))
    slab_margin_mm: float = field(default=6.0, metadata=bounds(5.0, 30.0, "mm"))
    pixel_mm: float = field(default=0.78, metadata=bounds(0.3, 2.0, "mm"))
    slice_mm: float = field(default=1.0, metadata=bounds(0.3, 5.0, "mm"))

    def __post_init__(self) -> None:
        check_fields(self, "imaging")
        if self.source not in IMAGING_SOURCES:
            raise UserError(
                f"imaging.source = {self.source!r} must be one of {', '.join(IMAGING_SOURCES)}"
            )


@dataclass(frozen=True)
class LoopParams:
    """Timing and latency of one closed-loop run.

    Attributes:
        ts_s: control period (s), 0 (excluded)..1; a whole number of physics steps.
        duration_s: run length (s), 0 (excluded)..3600; samples at 0, Ts, ..., duration.
        command_delay_ms: transport delay of the command, controller -> motor driver (ms, 0-1000).
        measurement_delay_ms: delay of the encoder reading reaching the controller (ms, 0-1000).
        measurement_jitter_ms: extra measurement delay drawn uniformly from 0..jitter (ms,
            0-1000).
        imaging: the optional CT tip measurement.
        lead_in_s: time (s, 0..3600) the loop runs before t = 0 with the plant at rest and the
            reference held at its first row, so a controller with preview can send, through the
            delay, the commands the start of the motion needs; not logged (the log starts at
            t = 0).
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
        clock_offset_ms, clock_drift_ppm: the robot's clock ahead of the controller's by this
            much at t = 0 (ms) and fast by this rate (ppm); both 0: the two share one clock.
            Otherwise the controller estimates the robot's clock from NTP-style
            exchanges over the link (``docs/net.md``) and the robot's echoes and application
            times go through that estimate.
        clock_asymmetry_ms: the link's asymmetry stated to that estimate (ms; ``docs/net.md``).
    """

    ts_s: float = field(default=0.01, metadata=bounds(0.0, 1.0, "s", low_open=True))
    duration_s: float = field(
        default=10.0, metadata=bounds(0.0, MAX_DURATION_S, "s", low_open=True)
    )
    command_delay_ms: float = field(default=0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    measurement_delay_ms: float = field(default=0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    measurement_jitter_ms: float = field(default=0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    imaging: ImagingParams = field(default_factory=ImagingParams)
    lead_in_s: float = field(default=0.0, metadata=bounds(0.0, MAX_DURATION_S, "s"))
    seed: int = field(default=0, metadata=bounds(0, math.inf, integer=True))
    link: LinkParams | None = None
    playout: PlayoutParams = field(default_factory=lambda: PlayoutParams(mode="playout"))
    live_reference: bool = False
    clock_offset_ms: float = field(default=0.0, metadata=bounds(-1e6, 1e6, "ms"))
    clock_drift_ppm: float = field(default=0.0, metadata=bounds(-1e4, 1e4, "ppm"))
    clock_asymmetry_ms: float = field(default=0.0, metadata=bounds(-2000.0, 2000.0, "ms"))

    def __post_init__(self) -> None:
        check_fields(self, "loop")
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
