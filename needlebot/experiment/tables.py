"""The experiment file's sub-tables: a controller (:class:`ControllerSpec`, with its
:class:`TuneSpec`), the reference (:class:`ReferenceSpec`) and the video (:class:`VideoSpec`).
Each numeric setting's range is declared next to it (:func:`needlebot.core.checks.bounds`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_DELAY_MS, MAX_DURATION_S, MAX_TRIALS
from needlebot.experiment.names import SpecError, check_name

#: Largest sine amplitude or clip of the reference (m): beyond any axis's travel.
MAX_REFERENCE_M = 0.1
#: Largest tip coordinate (mm) of a target, start or entry point: far outside the workspace.
MAX_TIP_MM = 1000.0


@dataclass(frozen=True)
class TuneSpec:
    """How a controller marked ``tune = true`` is tuned (its ``[controllers.tuning]`` table):
    an Optuna study (one worker, seeded) over the controller's declared search space, on this
    experiment's plant, loop, reference and seed.

    Attributes:
        trials: trials of the study (a rerun into the same folder reuses those already run).
        delays_ms: command delays (ms) the trials run at.
        metric: the deterministic case metric minimised, e.g. ``ya_error_std_cm``.
        aggregate: ``mean``, ``median``, ``p95`` or ``max`` of the metric over the delays.
        seed: seeds the sampler.
    """

    trials: int = field(default=40, metadata=bounds(1, MAX_TRIALS, integer=True))
    delays_ms: tuple[float, ...] = field(default=(0.0,), metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    metric: str = "ya_error_std_cm"
    aggregate: Literal["mean", "median", "p95", "max"] = "mean"
    seed: int = field(default=0, metadata=bounds(0, math.inf, integer=True))

    def __post_init__(self) -> None:
        check_fields(self, "tuning")
        if not self.delays_ms:
            raise SpecError("delays_ms", "tuning.delays_ms = [] must give at least one delay")


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of an experiment.

    Attributes:
        label: the case name in results (e.g. ``"pid-tuned"``); unique within the experiment.
        name: the registry name (``needlebot.controllers.registry``); defaults to ``label``.
        settings: keyword settings for the controller's factory (checked against the
            controller's declared settings type before any run).
        delays_ms: constant delays (ms, 0..1000) to run this controller at; not given: the
            experiment's ``delays_ms``.
        scenarios: names of the experiment's ``[[scenarios]]`` (links) to run it over; not
            given: every scenario of the experiment (``[]``: none).
        tune: tune the controller's declared search space on the physics before the runs
            (``tuning`` says how; the study and its summary go to ``tuning/`` and tuning.json).
        tuning: how it is tuned (delays, objective, trials, seed).
        lead_in_s: this controller's lead-in (s) before t = 0 (see ``LoopParams.lead_in_s``);
            -1..3600; negative: the experiment's ``loop.lead_in_s``.
        supplementary: a variant shown for comparison: its rows go to ``results.json``'s
            ``supplementary_cases`` (``cases`` keeps the experiment's main controllers) and are
            still in every table and figure.
        delay_known: the controller is told the case's delay (``ControlContext.delay_s``: the
            constant delay, or a scenario's nominal uplink delay), as the paper's authors assumed
            theirs known; false: ``delay_s`` is None and a controller that needs the delay
            learns it from the link.
        live_reference: the operator streams the reference live: the controller sees no
            preview of it (``LoopParams.live_reference``).
    """

    label: str
    name: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    delays_ms: tuple[float, ...] | None = field(
        default=None, metadata=bounds(0.0, MAX_DELAY_MS, "ms")
    )
    scenarios: tuple[str, ...] | None = None
    tune: bool = False
    tuning: TuneSpec = field(default_factory=TuneSpec)
    lead_in_s: float = field(default=-1.0, metadata=bounds(-1.0, MAX_DURATION_S, "s"))
    supplementary: bool = False
    delay_known: bool = False
    live_reference: bool = False

    def __post_init__(self) -> None:
        check_fields(self, "controllers")
        check_name(self.label, "controllers.label")
        if self.tuning != TuneSpec() and not self.tune:
            raise SpecError(
                "tuning", f"controller {self.label!r}: a tuning table needs tune = true"
            )
        if self.delays_ms is not None and self.scenarios is not None:
            if not self.delays_ms and not self.scenarios:
                raise SpecError(
                    "delays_ms", f"controller {self.label!r} has no delay and no scenario to run"
                )

    @property
    def registry_name(self) -> str:
        return self.name or self.label


@dataclass(frozen=True)
class ReferenceSpec:
    """The reference the cases track.

    Attributes:
        kind: ``"paper-sines"`` (block coordinates) or ``"tip-steps"`` (a step from
            ``start_tip_mm`` to each of ``targets_mm``).
        amplitude_m, clip_m: sine amplitude (0..0.1) and clip (0 excluded..0.1) (m),
            paper-sines only.
        targets_mm: tip targets (mm, each coordinate within +-1000) for tip-steps.
        start_tip_mm: tip position (mm, within +-1000) at rest before each step.
        entry_mm: tip-steps only: when given, each target is reached with the needle along the
            line from this entry point (mm) to the target (``Geometry.inverse_line``); when
            empty, the planner's default needle pose (``Geometry.inverse``).
        hold_s: paper-sines only: the last ``hold_s`` seconds of the run hold the reference at
            rest (at its value when the hold starts); the settling tip error
            (``tip_settling_error_mm``, the tail of the transient) is measured over the hold's
            second half, Table 1's figure over the sines before it.
    """

    kind: Literal["paper-sines", "tip-steps"] = "paper-sines"
    amplitude_m: float = field(default=0.0185, metadata=bounds(0.0, MAX_REFERENCE_M, "m"))
    clip_m: float = field(default=0.02, metadata=bounds(0.0, MAX_REFERENCE_M, "m", low_open=True))
    targets_mm: tuple[tuple[float, float, float], ...] = field(
        default=(), metadata=bounds(-MAX_TIP_MM, MAX_TIP_MM, "mm")
    )
    start_tip_mm: tuple[float, float, float] = field(
        default=(0.0, 0.0, -50.0), metadata=bounds(-MAX_TIP_MM, MAX_TIP_MM, "mm")
    )
    entry_mm: tuple[float, ...] = field(default=(), metadata=bounds(-MAX_TIP_MM, MAX_TIP_MM, "mm"))
    hold_s: float = field(default=0.0, metadata=bounds(0.0, MAX_DURATION_S, "s"))

    def __post_init__(self) -> None:
        check_fields(self, "reference")
        if self.entry_mm and len(self.entry_mm) != 3:
            raise SpecError("entry_mm", f"entry_mm needs 3 coordinates, got {len(self.entry_mm)}")


@dataclass(frozen=True)
class VideoSpec:
    """The experiment's video (written unless ``--no-video``).

    Attributes:
        enabled: write a video at all.
        cases: the cases shown, as ``"label@delay_ms"``, side by side in this order.
        path: the MP4 path (relative to the current directory); ``{name}`` is the experiment name.
        camera: model camera to render from when ``views`` is empty.
        views: what each case's panel shows: model cameras (one above the other) and ``"tip"``
            (the tip close-up inset); empty: ``(camera, "tip")``.
        width, height: frame size of each camera view (px, even, 16..4096).
        fps: frames per second (1..240).
        shadows: render shadows (slower).
    """

    enabled: bool = True
    cases: tuple[str, ...] = ()
    path: str = "renders/{name}.mp4"
    camera: str = "robot"
    views: tuple[str, ...] = ()
    width: int = field(default=640, metadata=bounds(16, 4096, "px", integer=True))
    height: int = field(default=480, metadata=bounds(16, 4096, "px", integer=True))
    fps: float = field(default=30.0, metadata=bounds(1.0, 240.0, "frames/s"))
    shadows: bool = False

    def __post_init__(self) -> None:
        check_fields(self, "video")
        for key in ("width", "height"):
            v = getattr(self, key)
            if v % 2:
                raise SpecError(key, f"video.{key} = {v} must be an even number of px in 16..4096")
        if not self.path.endswith(".mp4"):
            raise SpecError("path", f"video.path = {self.path!r} must end in .mp4")
        for text in self.cases:
            parse_video_case(text)
        cams = [v for v in self.views if v != "tip"]
        if self.views and (not cams or len(set(self.views)) < len(self.views)):
            raise SpecError(
                "views",
                f"video.views = {list(self.views)!r} must name at least one camera and each "
                "view once ('tip' is the tip close-up)",
            )

    @property
    def shown_views(self) -> tuple[str, ...]:
        """The views of each panel (``views``, or ``(camera, "tip")`` when that is empty)."""
        return self.views or (self.camera, "tip")


def parse_video_case(text: str) -> tuple[str, float]:
    """``"label@delay_ms"`` -> (label, delay in ms)."""
    label, sep, delay = text.rpartition("@")
    if not sep or not label:
        raise UserError(f"video case {text!r} must look like 'label@delay_ms', e.g. 'mpc@250'")
    try:
        value = float(delay)
    except ValueError:
        raise UserError(f"video case {text!r}: delay {delay!r} is not a number of ms") from None
    if not math.isfinite(value):
        raise UserError(f"video case {text!r}: delay must be finite")
    return label, value
