"""The experiment file's schema (frozen dataclasses) and its list of cases.

An experiment file (``experiments/*.toml``) is loaded into :class:`ExperimentConfig` by
:func:`load_experiment`; unknown keys and wrong types are errors naming the file line
(:mod:`needlebot.core.config`). Its cases are every controller at every delay (and, for step
experiments, every tip target). Every key is used: a case's command delay comes from the delay
lists and the loop's random sources are seeded from the experiment's ``seed``, so ``[loop]``
refuses ``command_delay_ms`` and ``seed``.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from needlebot.controllers import registry
from needlebot.core.config import ConfigError, build, load_toml
from needlebot.core.errors import UserError
from needlebot.experiment.caseloop import (
    PER_CASE_LOOP_KEYS,
    check_loop,
)
from needlebot.experiment.names import SpecError, check_name
from needlebot.experiment.variation import MismatchSpec, ScenarioSpec
from needlebot.identification.pipeline import IdentificationParams
from needlebot.kinematics import Geometry
from needlebot.loop import LoopParams
from needlebot.plant import PlantParams, SensorParams

#: Most cases in one experiment.
MAX_CASES = 10_000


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

    trials: int = 40
    delays_ms: tuple[float, ...] = (0.0,)
    metric: str = "ya_error_std_cm"
    aggregate: Literal["mean", "median", "p95", "max"] = "mean"
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.trials <= 10_000:
            raise SpecError("trials", f"tuning.trials = {self.trials} must be in 1..10000")
        if not self.delays_ms or not all(math.isfinite(d) and d >= 0 for d in self.delays_ms):
            raise SpecError(
                "delays_ms",
                f"tuning.delays_ms = {list(self.delays_ms)} must be non-negative ms, at least one",
            )
        if self.seed < 0:
            raise SpecError("seed", f"tuning.seed = {self.seed} must be >= 0")


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of an experiment.

    Attributes:
        label: the case name in results (e.g. ``"pid-tuned"``); unique within the experiment.
        name: the registry name (``needlebot.controllers.registry``); defaults to ``label``.
        settings: keyword settings for the controller's factory (checked against the
            controller's declared settings type before any run).
        delays_ms: constant delays (ms) to run this controller at; not given: the
            experiment's ``delays_ms``.
        scenarios: names of the experiment's ``[[scenarios]]`` (links) to run it over; not
            given: every scenario of the experiment (``[]``: none).
        tune: tune the controller's declared search space on the physics before the runs
            (``tuning`` says how; the study and its summary go to ``tuning/`` and tuning.json).
        tuning: how it is tuned (delays, objective, trials, seed).
        lead_in_s: this controller's lead-in (s) before t = 0 (see ``LoopParams.lead_in_s``);
            negative: the experiment's ``loop.lead_in_s``.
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
    delays_ms: tuple[float, ...] | None = None
    scenarios: tuple[str, ...] | None = None
    tune: bool = False
    tuning: TuneSpec = field(default_factory=TuneSpec)
    lead_in_s: float = -1.0
    supplementary: bool = False
    delay_known: bool = False
    live_reference: bool = False

    def __post_init__(self) -> None:
        check_name(self.label, "controllers.label")
        if self.tuning != TuneSpec() and not self.tune:
            raise SpecError(
                "tuning", f"controller {self.label!r}: a tuning table needs tune = true"
            )
        if not math.isfinite(self.lead_in_s):
            raise SpecError("lead_in_s", f"lead_in_s must be finite, got {self.lead_in_s!r}")
        for d in self.delays_ms or ():
            if not (math.isfinite(d) and d >= 0):
                raise SpecError(
                    "delays_ms", f"delays_ms must be non-negative numbers of ms, got {d}"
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
        amplitude_m, clip_m: sine amplitude and clip (m), paper-sines only.
        targets_mm: tip targets (mm) for tip-steps.
        start_tip_mm: tip position (mm) at rest before each step.
        entry_mm: tip-steps only: when given, each target is reached with the needle along the
            line from this entry point (mm) to the target (``Geometry.inverse_line``); when
            empty, the planner's default needle pose (``Geometry.inverse``).
        hold_s: paper-sines only: the last ``hold_s`` seconds of the run hold the reference at
            rest (at its value when the hold starts); the static tip error
            (``tip_static_error_mm``) is measured over the hold's second half.
    """

    kind: Literal["paper-sines", "tip-steps"] = "paper-sines"
    amplitude_m: float = 0.0185
    clip_m: float = 0.02
    targets_mm: tuple[tuple[float, float, float], ...] = ()
    start_tip_mm: tuple[float, float, float] = (0.0, 0.0, -50.0)
    entry_mm: tuple[float, ...] = ()
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise SpecError("hold_s", f"reference.hold_s = {self.hold_s!r} must be >= 0 s")
        if self.entry_mm and len(self.entry_mm) != 3:
            raise UserError(f"entry_mm needs 3 coordinates, got {len(self.entry_mm)}")
        values = [self.amplitude_m, self.clip_m, *self.start_tip_mm, *self.entry_mm]
        values += [v for t in self.targets_mm for v in t]
        if not all(math.isfinite(v) for v in values):
            raise UserError("reference values must be finite numbers")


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
    width: int = 640
    height: int = 480
    fps: float = 30.0
    shadows: bool = False

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            v = getattr(self, key)
            if not 16 <= v <= 4096 or v % 2:
                raise SpecError(key, f"video.{key} = {v} must be an even number of px in 16..4096")
        if not (math.isfinite(self.fps) and 1.0 <= self.fps <= 240.0):
            raise SpecError("fps", f"video.fps = {self.fps!r} must be in 1..240")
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


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole experiment (see ``experiments/paper_table1.toml`` for a commented example).

    Attributes:
        name: a plain name, used for the default output folder ``results/<name>``.
        description: free text for the report.
        seed: seeds the identification and tuning; and the runs when ``seeds`` is empty.
        seeds: the runs' seeds (sensor noise, the loop's and the link's draws, the plant
            mismatch): every case runs once per seed; empty: once, with ``seed``.
        delays_ms: constant command transport delays (ms) at which each controller runs.
        scenarios: link scenarios (``[[scenarios]]``: name, preset, overrides) each controller
            runs over; a case is a controller at a delay or over a scenario, at a seed.
        mismatch: plant parameters perturbed per seed (the model stays the nominal plant's).
        jobs: parallel worker processes (the command line's ``--jobs`` overrides).
        geometry, plant, sensors: the robot (SI; see docs/plant.md).
        identification: identification settings (docs/identification.md).
        loop: timing of each run (Ts, duration); no ``command_delay_ms`` or ``seed`` (refused:
            the delay comes from the case, the seed from ``seed``).
        reference: what the cases track.
        controllers: the controllers compared.
        video: the video of selected cases.
        settle_tolerance_m: tip error band for settling time (m), tip-steps only.
        authors_reference: folder with the authors' data (authors-table1.csv, runs .npz), used
            for comparison when present; relative paths are tried from the current directory
            and from the repository's parent.
    """

    name: str
    controllers: tuple[ControllerSpec, ...]
    description: str = ""
    seed: int = 0
    seeds: tuple[int, ...] = ()
    delays_ms: tuple[float, ...] = (0.0,)
    scenarios: tuple[ScenarioSpec, ...] = ()
    mismatch: MismatchSpec = field(default_factory=MismatchSpec)
    jobs: int = 2
    geometry: Geometry = field(default_factory=Geometry)
    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    identification: IdentificationParams = field(default_factory=IdentificationParams)
    loop: LoopParams = field(default_factory=LoopParams)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    video: VideoSpec = field(default_factory=VideoSpec)
    settle_tolerance_m: float = 0.05e-3
    authors_reference: str = "../shared/reference"

    def __post_init__(self) -> None:
        check_loop(self.loop)
        check_name(self.name)
        if self.seed < 0:
            raise SpecError("seed", f"seed = {self.seed} must be a non-negative integer")
        if not 0 <= self.jobs <= 256:
            raise SpecError("jobs", f"jobs = {self.jobs} must be in 0..256 (0 = every CPU)")
        labels = [c.label for c in self.controllers]
        if not labels:
            raise UserError("an experiment needs at least one [[controllers]] entry")
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise UserError(f"controller labels must be unique; repeated: {', '.join(dup)}")
        if self.reference.kind == "tip-steps" and not self.reference.targets_mm:
            raise UserError("reference.kind = 'tip-steps' needs reference.targets_mm")
        if not (math.isfinite(self.settle_tolerance_m) and self.settle_tolerance_m > 0):
            raise SpecError(
                "settle_tolerance_m",
                f"settle_tolerance_m = {self.settle_tolerance_m!r} must be > 0",
            )
        for d in self.delays_ms:
            if not (math.isfinite(d) and d >= 0):
                raise SpecError(
                    "delays_ms", f"delays_ms must be non-negative numbers of ms, got {d}"
                )
        self._check_seeds()
        self._check_conditions()
        self._check_hold()
        self.mismatch.check(self.plant)
        n = case_count(self)
        if n > MAX_CASES:
            raise UserError(f"the experiment has {n} cases, beyond the {MAX_CASES} limit")

    def _check_seeds(self) -> None:
        if len(self.seeds) > MAX_CASES:
            raise SpecError(
                "seeds", f"seeds has {len(self.seeds)} entries, beyond the {MAX_CASES} case limit"
            )
        for s in self.seeds:
            if s < 0:
                raise SpecError("seeds", f"seeds: {s} must be a non-negative integer")
        dup = sorted(s for s, n in collections.Counter(self.seeds).items() if n > 1)
        if dup:
            raise SpecError("seeds", f"seeds repeats {', '.join(map(str, dup))}")

    def _check_conditions(self) -> None:
        names = [s.name for s in self.scenarios]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise SpecError(
                    f"scenarios[{i}].name", f"scenario names must be unique; {name!r} repeats"
                )
        if not self.delays_ms and not self.scenarios:
            raise SpecError(
                "delays_ms",
                "delays_ms = [] and no [[scenarios]]: nothing to run at; give a delay, e.g. [0], "
                "or a scenario",
            )
        for i, spec in enumerate(self.controllers):
            for name in spec.scenarios or ():
                if name not in names:
                    raise SpecError(
                        f"controllers[{i}].scenarios",
                        f"controllers[{i}].scenarios: {name!r} is not a scenario of the "
                        f"experiment ({', '.join(names) or 'none'})",
                    )
            if spec.live_reference and self.reference.kind != "paper-sines":
                raise SpecError(
                    f"controllers[{i}].live_reference",
                    "live_reference needs a moving reference (reference.kind = 'paper-sines')",
                )
            delays = self.delays_ms if spec.delays_ms is None else spec.delays_ms
            if not delays and (spec.scenarios == () or not self.scenarios):
                raise SpecError(
                    f"controllers[{i}].label",
                    f"controller {spec.label!r} has no delay and no scenario to run",
                )
        if self.scenarios and self.reference.kind != "paper-sines":
            raise SpecError("scenarios", "scenarios are for reference.kind = 'paper-sines'")

    def _check_hold(self) -> None:
        hold = self.reference.hold_s
        if hold and self.reference.kind != "paper-sines":
            raise SpecError("reference.hold_s", "reference.hold_s is for kind = 'paper-sines'")
        if hold >= self.loop.duration_s:
            raise SpecError(
                "reference.hold_s",
                f"reference.hold_s = {hold:g} s must be shorter than loop.duration_s = "
                f"{self.loop.duration_s:g} s",
            )

    @property
    def case_seeds(self) -> tuple[int, ...]:
        """The runs' seeds: ``seeds``, or ``(seed,)``."""
        return self.seeds or (self.seed,)

    def scenario(self, name: str) -> ScenarioSpec:
        """The scenario named ``name``."""
        for spec in self.scenarios:
            if spec.name == name:
                return spec
        raise UserError(f"no scenario named {name!r}")

    def controller(self, label: str) -> ControllerSpec:
        """The controller spec labelled ``label``."""
        for spec in self.controllers:
            if spec.label == label:
                return spec
        raise UserError(f"no controller labelled {label!r}")


@dataclass(frozen=True)
class Case:
    """One run: a controller at a constant delay or over a link scenario (``delay_ms`` is then
    the scenario's nominal delay), a tip target for step experiments, and a seed (None: the
    experiment's single seed)."""

    label: str
    delay_ms: float
    target_mm: tuple[float, float, float] | None = None
    scenario: str | None = None
    seed: int | None = None

    @property
    def key(self) -> str:
        """File-name key of the case's result, e.g. ``mpc-paper_250ms``,
        ``pid_0ms_tip_10_0_-40`` or ``mpc_jittery-250_seed3``."""
        key = (
            f"{self.label}_{self.scenario}"
            if self.scenario
            else f"{self.label}_{self.delay_ms:g}ms"
        )
        if self.target_mm is not None:
            key += "_tip_" + "_".join(f"{v:g}" for v in self.target_mm)
        if self.seed is not None:
            key += f"_seed{self.seed}"
        return key

    @property
    def condition(self) -> str:
        """The scenario's name, or the constant delay as ``"<delay>ms"``."""
        return self.scenario or f"{self.delay_ms:g}ms"

    @property
    def video_name(self) -> str:
        return f"{self.label}@{self.delay_ms:g}"


def load_experiment(path: str | Path) -> ExperimentConfig:
    """Load and validate an experiment file (errors name the key and the file line)."""
    doc = load_toml(path)
    loop = doc.data.get("loop")
    if isinstance(loop, dict):
        for key in PER_CASE_LOOP_KEYS:
            if key in loop:
                raise ConfigError(
                    doc.path,
                    f"loop.{key}",
                    doc.line(f"loop.{key}"),
                    f"'loop.{key}' is not an experiment setting: the delay and the link come "
                    "from delays_ms and [[scenarios]], the seed from the experiment's seed and "
                    "seeds, the live reference from the controller",
                )
    try:
        cfg = build(ExperimentConfig, doc.data, source=doc.path, lines=doc.lines)
    except ConfigError as exc:
        # a cross-table check names an indexed key (controllers[2].scenarios): point at it
        cause = exc.__cause__
        if isinstance(cause, SpecError) and "[" in cause.key:
            raise ConfigError(doc.path, cause.key, doc.line(cause.key), str(cause)) from None
        raise
    known = registry.available()  # an unknown name is refused by the run's checks
    for i, spec in enumerate(cfg.controllers):  # settings checked by their declared type
        if spec.registry_name not in known:
            continue
        settings_type = registry.info(spec.registry_name).settings_type
        if settings_type is not None:
            prefix = f"controllers[{i}].settings"
            build(settings_type, spec.settings, source=doc.path, lines=doc.lines, prefix=prefix)
    return cfg


def case_count(cfg: ExperimentConfig) -> int:
    """How many cases :func:`cases` gives, counted without listing them."""
    per_target = len(cfg.reference.targets_mm) if cfg.reference.kind == "tip-steps" else 1
    per_seed = len(cfg.seeds) or 1
    total = 0
    for spec in cfg.controllers:
        delays = cfg.delays_ms if spec.delays_ms is None else spec.delays_ms
        names = cfg.scenarios if spec.scenarios is None else spec.scenarios
        total += (len(delays) + len(names)) * per_target * per_seed
    return total


def cases(cfg: ExperimentConfig) -> list[Case]:
    """Every case of the experiment, in report order: controller, then its delays and
    scenarios, then target, then seed."""
    out = []
    targets: list[tuple[float, float, float] | None] = (
        list(cfg.reference.targets_mm) if cfg.reference.kind == "tip-steps" else [None]
    )
    seeds: list[int | None] = list(cfg.seeds) if cfg.seeds else [None]
    for spec in cfg.controllers:
        delays = cfg.delays_ms if spec.delays_ms is None else spec.delays_ms
        names = tuple(s.name for s in cfg.scenarios) if spec.scenarios is None else spec.scenarios
        conditions: list[tuple[float, str | None]] = [(float(d), None) for d in delays]
        conditions += [(cfg.scenario(n).nominal_delay_ms, n) for n in names]
        for delay, scenario in conditions:
            for target in targets:
                for seed in seeds:
                    out.append(Case(spec.label, delay, target, scenario, seed))
    return out


def first_target(cfg: ExperimentConfig) -> tuple[float, float, float] | None:
    """The first tip target of a step experiment, None for paper-sines."""
    return cfg.reference.targets_mm[0] if cfg.reference.kind == "tip-steps" else None
