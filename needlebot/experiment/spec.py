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

from needlebot.controllers import registry
from needlebot.core.checks import bounds, check_fields
from needlebot.core.config import ConfigError, build, load_toml
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_CASES, MAX_DELAY_MS, MAX_JOBS
from needlebot.experiment.caseloop import (
    PER_CASE_LOOP_KEYS,
    check_loop,
)
from needlebot.experiment.names import SpecError, check_name
from needlebot.experiment.tables import (
    ControllerSpec,
    ReferenceSpec,
    TuneSpec,
    VideoSpec,
    parse_video_case,
)
from needlebot.experiment.variation import MismatchSpec, ScenarioSpec
from needlebot.identification.params import IdentificationParams
from needlebot.kinematics import Geometry
from needlebot.loop import LoopParams
from needlebot.plant import PlantParams, SensorParams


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
    seed: int = field(default=0, metadata=bounds(0, math.inf, integer=True))
    seeds: tuple[int, ...] = field(default=(), metadata=bounds(0, math.inf, integer=True))
    delays_ms: tuple[float, ...] = field(default=(0.0,), metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    scenarios: tuple[ScenarioSpec, ...] = ()
    mismatch: MismatchSpec = field(default_factory=MismatchSpec)
    jobs: int = field(default=2, metadata=bounds(0, MAX_JOBS, integer=True))
    geometry: Geometry = field(default_factory=Geometry)
    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    identification: IdentificationParams = field(default_factory=IdentificationParams)
    loop: LoopParams = field(default_factory=LoopParams)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    video: VideoSpec = field(default_factory=VideoSpec)
    settle_tolerance_m: float = field(
        default=0.05e-3, metadata=bounds(0.0, 0.01, "m", low_open=True)
    )
    authors_reference: str = "../shared/reference"

    def __post_init__(self) -> None:
        check_fields(self, "")
        check_loop(self.loop)
        check_name(self.name)
        labels = [c.label for c in self.controllers]
        if not labels:
            raise UserError("an experiment needs at least one [[controllers]] entry")
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise UserError(f"controller labels must be unique; repeated: {', '.join(dup)}")
        if self.reference.kind == "tip-steps" and not self.reference.targets_mm:
            raise UserError("reference.kind = 'tip-steps' needs reference.targets_mm")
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
        prefix = f"controllers[{i}].settings"
        registry.check_settings(
            spec.registry_name, spec.settings, source=doc.path, lines=doc.lines, prefix=prefix
        )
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


__all__ = [
    "Case",
    "ControllerSpec",
    "ExperimentConfig",
    "ReferenceSpec",
    "TuneSpec",
    "VideoSpec",
    "cases",
    "first_target",
    "load_experiment",
    "parse_video_case",
]
