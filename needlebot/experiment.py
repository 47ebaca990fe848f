"""Experiments: a TOML definition -> identification -> tuned controllers -> runs -> results.

An experiment file (``experiments/*.toml``) is loaded into :class:`ExperimentConfig`; unknown keys
and wrong types are errors naming the file line (:mod:`needlebot.config`). Its cases are every
controller at every delay (and, for step experiments, every tip target); each case is one
closed-loop run on a fresh physics plant, executed by :func:`needlebot.runner.run_jobs` in
parallel processes with atomic, resumable result files. Every case of an experiment sees the
same noise realisation (the plant and loop are seeded from the experiment's ``seed``), so the
rows differ only by controller and delay, and a rerun reproduces ``results.json`` exactly.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from needlebot.arx import PlantModel
from needlebot.config import build, load_config, stable_hash, to_dict
from needlebot.controllers import registry
from needlebot.controllers.base import ControlContext
from needlebot.identification import IdentificationParams, identify_plant
from needlebot.kinematics import Geometry
from needlebot.loop import LoopError, LoopLog, LoopParams, run_loop
from needlebot.metrics import step_metrics, tracking_metrics
from needlebot.plant import Plant, PlantParams, SensorParams
from needlebot.reference import check_reference, hold, paper_sines, sample_times
from needlebot.runner import ARRAYS_KEY, Job, atomic_write_json, run_jobs

#: Controllers that need the identified model (the others run without identification).
MODEL_BASED_PREFIX = "mpc"


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of an experiment.

    Attributes:
        label: the case name in results (e.g. ``"pid-tuned"``); unique within the experiment.
        name: the registry name (``needlebot.controllers.registry``); defaults to ``label``.
        settings: keyword settings for the controller's factory.
        delays_ms: delays to run this controller at; empty: the experiment's ``delays_ms``.
        tune: PID only: tune kp and ki on the physics (delay 0, the experiment's reference)
            before the runs, starting from ``settings``; the search is written to tuning.json.
        lead_in_s: this controller's lead-in (s) before t = 0 (see ``LoopParams.lead_in_s``);
            negative: the experiment's ``loop.lead_in_s``.
        supplementary: a variant shown for comparison: its rows go to ``results.json``'s
            ``supplementary_cases`` (``cases`` keeps the experiment's main controllers) and are
            still in every table and figure.
    """

    label: str
    name: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    delays_ms: tuple[float, ...] = ()
    tune: bool = False
    lead_in_s: float = -1.0
    supplementary: bool = False

    @property
    def registry_name(self) -> str:
        return self.name or self.label


@dataclass(frozen=True)
class ReferenceSpec:
    """The reference the cases track.

    Attributes:
        kind: ``"paper-sines"`` (SPEC §6, block coordinates) or ``"tip-steps"`` (a step from
            ``start_tip_mm`` to each of ``targets_mm``, planned with ``Geometry.inverse``).
        amplitude_m, clip_m: sine amplitude and clip (m), paper-sines only.
        targets_mm: tip targets (mm) for tip-steps.
        start_tip_mm: tip position (mm) at rest before each step.
    """

    kind: Literal["paper-sines", "tip-steps"] = "paper-sines"
    amplitude_m: float = 0.0185
    clip_m: float = 0.02
    targets_mm: tuple[tuple[float, float, float], ...] = ()
    start_tip_mm: tuple[float, float, float] = (0.0, 0.0, -50.0)


@dataclass(frozen=True)
class VideoSpec:
    """The experiment's video (written unless ``--no-video``).

    Attributes:
        enabled: write a video at all.
        cases: the cases shown, as ``"label@delay_ms"``; two cases are put side by side.
        path: the MP4 path (relative to the current directory); ``{name}`` is the experiment name.
        camera: model camera to render from.
        width, height: frame size of each case (px, even).
        fps: frames per second.
        shadows: render shadows (slower).
    """

    enabled: bool = True
    cases: tuple[str, ...] = ()
    path: str = "renders/{name}.mp4"
    camera: str = "needle"
    width: int = 640
    height: int = 480
    fps: float = 30.0
    shadows: bool = True


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole experiment (see ``experiments/paper_table1.toml`` for a commented example).

    Attributes:
        name: short name, used for the default output folder ``results/<name>``.
        description: free text for the report.
        seed: seeds the plant's sensor noise, the loop's random sources and the identification.
        delays_ms: command transport delays (ms) at which each controller runs.
        jobs: parallel worker processes (the command line's ``--jobs`` overrides).
        geometry, plant, sensors: the robot (SI; see docs/plant.md).
        identification: identification settings (docs/identification.md).
        loop: timing of each run (Ts, duration); its delay is set per case.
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
    delays_ms: tuple[float, ...] = (0.0,)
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
        labels = [c.label for c in self.controllers]
        if not labels:
            raise ValueError("an experiment needs at least one controller")
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"controller labels must be unique; repeated: {', '.join(dup)}")
        if self.reference.kind == "tip-steps" and not self.reference.targets_mm:
            raise ValueError("reference.kind = 'tip-steps' needs reference.targets_mm")
        for d in self.delays_ms:
            if not (math.isfinite(d) and d >= 0):
                raise ValueError(f"delays_ms must be non-negative, got {d}")


@dataclass(frozen=True)
class Case:
    """One run: a controller at a delay (and a tip target for step experiments)."""

    label: str
    delay_ms: float
    target_mm: tuple[float, float, float] | None = None

    @property
    def key(self) -> str:
        """File-name key of the case's result, e.g. ``mpc-paper_250ms`` or
        ``pid_0ms_tip_10_0_-40``."""
        key = f"{self.label}_{self.delay_ms:g}ms"
        if self.target_mm is not None:
            key += "_tip_" + "_".join(f"{v:g}" for v in self.target_mm)
        return key

    @property
    def video_name(self) -> str:
        return f"{self.label}@{self.delay_ms:g}"


def load_experiment(path: str | Path) -> ExperimentConfig:
    """Load and validate an experiment file (errors name the key and the file line)."""
    return load_config(ExperimentConfig, path)


def cases(cfg: ExperimentConfig) -> list[Case]:
    """Every case of the experiment, in report order (controller, then delay, then target)."""
    out = []
    targets = list(cfg.reference.targets_mm) if cfg.reference.kind == "tip-steps" else [None]
    for spec in cfg.controllers:
        for delay in spec.delays_ms or cfg.delays_ms:
            for target in targets:
                out.append(
                    Case(spec.label, float(delay), None if target is None else tuple(target))
                )
    return out


def needs_model(cfg: ExperimentConfig) -> bool:
    """Whether any controller of the experiment needs the identified model."""
    return any(spec.registry_name.startswith(MODEL_BASED_PREFIX) for spec in cfg.controllers)


# ------------------------------------------------------------------ building blocks of a run
def make_plant(cfg: ExperimentConfig) -> Plant:
    """A fresh physics plant for the experiment, its sensor noise seeded from ``cfg.seed``."""
    return Plant(params=cfg.plant, geometry=cfg.geometry, sensors=cfg.sensors, seed=cfg.seed)


def make_context(
    cfg: ExperimentConfig, plant: Plant, model: PlantModel | None, delay_ms: float
) -> ControlContext:
    u_min, u_max = plant.u_limits_rad()
    return ControlContext(
        ts_s=cfg.loop.ts_s,
        geometry=cfg.geometry,
        m_per_rad=plant.m_per_rad,
        model=model,
        delay_s=delay_ms * 1e-3,
        u_min_rad=u_min,
        u_max_rad=u_max,
    )


def case_reference(
    cfg: ExperimentConfig, target_mm: tuple[float, float, float] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(reference (N, 4) m, start q (4,) m, tip target (3,) m or None) for a case."""
    t = sample_times(cfg.loop.duration_s, cfg.loop.ts_s)
    g = cfg.geometry
    if cfg.reference.kind == "paper-sines":
        ref = paper_sines(t, cfg.reference.amplitude_m, cfg.reference.clip_m)
        return check_reference(ref, g), ref[0], None
    start_q = g.inverse(np.asarray(cfg.reference.start_tip_mm) * 1e-3)
    tip = np.asarray(target_mm, dtype=float) * 1e-3
    q = g.inverse(tip)
    ref = hold(q, len(t))
    return ref, start_q, tip


def controller_settings(spec: ControllerSpec, tuned: dict[str, dict]) -> dict[str, Any]:
    """The spec's settings, with tuned gains (if any) on top."""
    settings = dict(spec.settings)
    settings.update(tuned.get(spec.label, {}))
    return settings


def run_case(
    cfg: ExperimentConfig,
    case: Case,
    model: PlantModel | None,
    tuned: dict[str, dict] | None = None,
    observer=None,
) -> tuple[dict[str, Any], LoopLog]:
    """Run one case; returns (summary dict, log). A run that fails mid-way (LoopError) returns
    what it recorded, with ``error`` set in the summary."""
    spec = next(s for s in cfg.controllers if s.label == case.label)
    plant = make_plant(cfg)
    ctx = make_context(cfg, plant, model, case.delay_ms)
    ctrl = registry.create(spec.registry_name, ctx, **controller_settings(spec, tuned or {}))
    ref, q0, tip_target = case_reference(cfg, case.target_mm)
    params = dataclasses.replace(cfg.loop, command_delay_ms=case.delay_ms, seed=cfg.seed)
    if spec.lead_in_s >= 0:
        params = dataclasses.replace(params, lead_in_s=spec.lead_in_s)
    error = None
    try:
        log = run_loop(plant, ctrl, ref, params, q0_m=q0, observer=observer)
    except LoopError as exc:
        log, error = exc.log, str(exc)
    summary: dict[str, Any] = {
        "controller": case.label,
        "registry_name": spec.registry_name,
        "delay_ms": case.delay_ms,
        "error": error,
        "samples": len(log.t_s),
    }
    if case.target_mm is not None:
        summary["target_mm"] = list(case.target_mm)
    if len(log.t_s) > 1:
        summary.update(tracking_metrics(log, cfg.geometry))
        if tip_target is not None:
            summary.update(step_metrics(log, tip_target, cfg.settle_tolerance_m))
    summary["controller_stats"] = {k: float(v) for k, v in log.stats.items()}
    summary["wall_time_s"] = log.wall_time_s
    return summary, log


def _worker(job: Job) -> dict:
    """Process-pool entry point: one case from a plain payload."""
    payload = job.payload
    cfg = build(ExperimentConfig, payload["config"])
    model = PlantModel.from_dict(payload["model"]) if payload["model"] else None
    case = Case(**{**payload["case"], "target_mm": _tuple_or_none(payload["case"]["target_mm"])})
    summary, log = run_case(cfg, case, model, payload["tuned"])
    summary[ARRAYS_KEY] = log.arrays()
    return summary


def _tuple_or_none(x):
    return None if x is None else tuple(float(v) for v in x)


# ------------------------------------------------------------------ identification and tuning
def identification_key(cfg: ExperimentConfig) -> str:
    """Hash of everything the identified model depends on."""
    return stable_hash(
        {
            "plant": to_dict(cfg.plant),
            "sensors": to_dict(cfg.sensors),
            "geometry": to_dict(cfg.geometry),
            "identification": to_dict(cfg.identification),
            "seed": cfg.seed,
        }
    )


def identify(cfg: ExperimentConfig, out_dir: Path, resume: bool = True, log=print):
    """Identify the plant (or reuse ``out_dir/identification`` when its inputs are unchanged).

    Returns (PlantModel, summary dict, IdentificationResult or None when reused).
    """
    from needlebot.identification.figures import plot_convergence, plot_validation

    ident_dir = out_dir / "identification"
    key = identification_key(cfg)
    summary_path = ident_dir / "identification.json"
    if resume and summary_path.exists():
        stored = json.loads(summary_path.read_text())
        if stored.get("key") == key and (ident_dir / "model.json").exists():
            log("identification: reusing the model identified before (same plant and settings)")
            return PlantModel.from_json(ident_dir / "model.json"), stored["summary"], None
    log("identification: exciting the four axes and fitting ARX models ...")
    params = dataclasses.replace(cfg.identification, seed=cfg.identification.seed + cfg.seed)
    result = identify_plant(lambda: make_plant(cfg), params)
    ident_dir.mkdir(parents=True, exist_ok=True)
    summary = result.to_dict()
    summary.pop("wall_time_s", None)  # timing is not part of the deterministic record
    plot_convergence(result, ident_dir / "fig6_parameter_convergence.png")
    plot_validation(result, ident_dir / "fig7_validation.png")
    atomic_write_json(ident_dir / "model.json", result.model.to_dict())
    atomic_write_json(summary_path, {"key": key, "summary": summary})
    for ax in result.axes:
        log(
            f"  {ax.name}: na={ax.kalman.na} nb={ax.kalman.nb} nk={ax.kalman.nk} "
            f"held-out fit {ax.validation.fit_percent:.1f} %"
        )
    return result.model, summary, result


def cached_model(cfg: ExperimentConfig, log=print) -> PlantModel:
    """The identified model of ``cfg``'s plant, identified once and then reused from the cache
    (:mod:`needlebot.model_cache`), keyed by everything the identification depends on."""
    from needlebot.model_cache import cache_dir

    model, _, _ = identify(cfg, cache_dir(identification_key(cfg)), log=log)
    return model


def tune(
    cfg: ExperimentConfig, model: PlantModel | None, out_dir: Path, resume: bool = True, log=print
) -> dict[str, dict]:
    """Tune the controllers marked ``tune`` (PID gains kp, ki on the physics at delay 0).

    Returns {label: tuned settings}; the whole search goes to ``out_dir/tuning.json``.
    """
    from needlebot.controllers.pid import PIDSettings, tune_pid

    specs = [s for s in cfg.controllers if s.tune]
    if not specs:
        return {}
    path = out_dir / "tuning.json"
    key = stable_hash({"config": to_dict(cfg), "model": model.to_dict() if model else None})
    if resume and path.exists():
        stored = json.loads(path.read_text())
        if stored.get("key") == key:
            log("tuning: reusing the gains tuned before")
            return {label: entry["settings"] for label, entry in stored["controllers"].items()}
    tuned: dict[str, dict] = {}
    record: dict[str, Any] = {}
    for spec in specs:
        if not spec.registry_name.startswith("pid"):
            raise ValueError(f"controller {spec.label!r}: tune = true is supported for PID only")
        log(f"tuning {spec.label}: coordinate search on kp, ki against the physics (delay 0) ...")
        base = dict(spec.settings)
        start = registry.settings_from_kwargs(PIDSettings, base, spec.label)

        def cost(settings: PIDSettings, spec=spec) -> float:
            trial = dataclasses.replace(
                cfg,
                controllers=(
                    dataclasses.replace(spec, settings=_pid_settings_dict(settings), tune=False),
                ),
            )
            summary, _ = run_case(trial, Case(spec.label, 0.0, _first_target(cfg)), model)
            if summary["error"]:
                return math.inf
            # RMS block tracking error over the four axes (m)
            rms = [summary[f"{a}_rms_mm"] for a in ("x_a", "y_a", "x_b", "y_b")]
            return float(np.sqrt(np.mean(np.square(rms))) * 1e-3)

        result = tune_pid(cost, start=start, names=("kp", "ki"), max_evaluations=40)
        gains = {"kp": result.settings.kp, "ki": result.settings.ki}
        tuned[spec.label] = gains
        record[spec.label] = {
            "settings": gains,
            "cost_rms_m": result.cost,
            "start": {"kp": start.kp, "ki": start.ki},
            "history": [{"gains": g, "cost_rms_m": c} for g, c in result.history],
        }
        log(
            f"  {spec.label}: kp = {gains['kp']:.4g}, ki = {gains['ki']:.4g} 1/s "
            f"(RMS block error {result.cost * 1e3:.4f} mm, {len(result.history)} runs)"
        )
    atomic_write_json(path, {"key": key, "controllers": record})
    return tuned


def _pid_settings_dict(settings) -> dict[str, Any]:
    return {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)}


def _first_target(cfg: ExperimentConfig):
    return tuple(cfg.reference.targets_mm[0]) if cfg.reference.kind == "tip-steps" else None


def check_controller_names(cfg: ExperimentConfig) -> None:
    """Fail before any work when a controller name is unknown (the message lists the known)."""
    known = registry.available()
    for spec in cfg.controllers:
        if spec.registry_name not in known:
            raise ValueError(
                f"controller {spec.label!r}: unknown controller {spec.registry_name!r}; "
                f"available: {', '.join(known)}"
            )


def check_controller_settings(
    cfg: ExperimentConfig, model: PlantModel | None, tuned: dict[str, dict]
) -> None:
    """Build every controller once, so that a bad setting fails before the runs start."""
    plant = make_plant(cfg)
    for spec in cfg.controllers:
        try:
            registry.create(
                spec.registry_name,
                make_context(cfg, plant, model, 0.0),
                **controller_settings(spec, tuned),
            )
        except ValueError as exc:
            raise ValueError(f"controller {spec.label!r}: {exc}") from None


# ------------------------------------------------------------------ the whole experiment
@dataclass
class ExperimentOutcome:
    """What :func:`run_experiment` produced."""

    config: ExperimentConfig
    out_dir: Path
    cases: list[dict]
    files: dict[str, Path]
    wall_time_s: dict[str, float]


def run_experiment(
    cfg: ExperimentConfig,
    out_dir: str | Path | None = None,
    *,
    video: bool = True,
    jobs: int | None = None,
    resume: bool = True,
    progress: bool = True,
    log=None,
) -> ExperimentOutcome:
    """Identify, tune, run every case in parallel, then write the report and the video."""
    import time

    from needlebot import report

    log = log or (lambda msg: print(msg, file=sys.stderr))
    t0 = time.perf_counter()
    check_controller_names(cfg)
    out = Path(out_dir) if out_dir is not None else Path("results") / cfg.name
    out.mkdir(parents=True, exist_ok=True)
    model, ident_summary = None, None
    if needs_model(cfg):
        model, ident_summary, _ = identify(cfg, out, resume, log)
    t_ident = time.perf_counter()
    tuned = tune(cfg, model, out, resume, log)
    check_controller_settings(cfg, model, tuned)
    t_tune = time.perf_counter()

    all_cases = cases(cfg)
    plain_cfg = to_dict(cfg)
    plain_model = model.to_dict() if model is not None else None
    job_list = [
        Job(
            case.key,
            {
                "config": plain_cfg,
                "model": plain_model,
                "tuned": tuned,
                "case": {
                    "label": case.label,
                    "delay_ms": case.delay_ms,
                    "target_mm": None if case.target_mm is None else list(case.target_mm),
                },
            },
        )
        for case in all_cases
    ]
    n_jobs = cfg.jobs if jobs is None else jobs
    results = run_jobs(
        job_list, _worker, out, n_jobs=n_jobs, resume=resume, progress=progress, desc=cfg.name
    )
    t_runs = time.perf_counter()
    files = report.write_report(cfg, out, all_cases, results, ident_summary, tuned)
    t_report = time.perf_counter()
    wall = {
        "identification_s": t_ident - t0,
        "tuning_s": t_tune - t_ident,
        "runs_s": t_runs - t_tune,
        "report_s": t_report - t_runs,
    }
    if video and cfg.video.enabled and cfg.video.cases:
        from needlebot import experiment_video

        files["video"] = experiment_video.write_video(cfg, model, tuned, log=log, jobs=n_jobs)
    wall["video_s"] = time.perf_counter() - t_report
    wall["total_s"] = time.perf_counter() - t0
    atomic_write_json(
        out / "timing.json", {"wall_time_s": wall, **report.timing_table(all_cases, results)}
    )
    files["timing"] = out / "timing.json"
    return ExperimentOutcome(
        cfg, out, [{k: v for k, v in r.items() if k != ARRAYS_KEY} for r in results], files, wall
    )
