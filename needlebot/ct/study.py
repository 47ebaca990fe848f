"""The CT targeting error-budget study (``experiments/ct_targeting.toml``): placements x image
seeds x CT slice steps x link scenarios. One job per (placement, seed, slice step) renders the
planning CT, registers it and, for each link scenario, drives the physics to the lesion and
scans the needle where it ended. Each row holds the true tip error at the target, its
registration / control / imaging parts, the error measured in the confirmation scan, and the
registration's predicted and actual TRE at the workspace centre.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from needlebot.core.errors import UserError
from needlebot.jobs.runner import Job as RunnerJob

#: The study's kind, as the TOML's ``kind`` key names it.
KIND = "ct-targeting"


@dataclass(frozen=True)
class Scenario:
    """A link scenario: a name and a preset of :mod:`needlebot.link`."""

    name: str
    preset: str = "constant"


@dataclass(frozen=True)
class StudyConfig:
    """The study file (see ``experiments/ct_targeting.toml``)."""

    name: str
    kind: str
    description: str = ""
    placements: int = 10  # placement seeds 0 .. placements - 1
    seeds: tuple[int, ...] = (0,)  # image noise and sensor noise seeds
    slice_mm: tuple[float, ...] = (0.6, 1.0, 3.0)  # CT slice steps
    pixel_mm: float = 0.78
    controller: str = "mpc"
    duration_s: float = 2.0
    jobs: int = 2
    scenarios: tuple[Scenario, ...] = field(
        default_factory=lambda: (Scenario("none"),)
    )  # () = registration only

    def __post_init__(self) -> None:
        if self.kind != KIND:
            raise ValueError(f"kind must be {KIND!r}")
        if not 1 <= self.placements <= 1000:
            raise ValueError(f"placements must be in 1..1000, got {self.placements}")
        if not self.slice_mm or not all(0.3 <= s <= 5.0 for s in self.slice_mm):
            raise ValueError("slice_mm must list slice steps within 0.3-5 mm")
        if not 0.3 <= self.pixel_mm <= 2.0:
            raise ValueError(f"pixel_mm must be within 0.3-2 mm, got {self.pixel_mm}")


def load_study(path: str | Path) -> StudyConfig:
    from needlebot.core.config import load_config

    return load_config(StudyConfig, path)


@dataclass(frozen=True)
class Job:
    placement: int
    seed: int
    slice_mm: float
    pixel_mm: float
    controller: str
    duration_s: float
    scenarios: tuple[Scenario, ...]


def jobs_of(cfg: StudyConfig) -> list[Job]:
    return [
        Job(p, s, sl, cfg.pixel_mm, cfg.controller, cfg.duration_s, cfg.scenarios)
        for sl in cfg.slice_mm
        for p in range(cfg.placements)
        for s in cfg.seeds
    ]


def run_job(job: Job) -> list[dict]:
    """One planning CT: its registration and a targeting run per link scenario (rows)."""
    from needlebot.ct import rigid
    from needlebot.ct.markers import WORKSPACE_CENTRE_MM
    from needlebot.ct.phantom import PhantomParams, planning_grid, random_scene, render_planning
    from needlebot.ct.register import register_volume
    from needlebot.ct.target import DriveSpec, drive, measure, plan
    from needlebot.link import preset

    t0 = time.perf_counter()
    params = PhantomParams()
    scene = random_scene(job.placement, params)
    spacing = (job.pixel_mm, job.pixel_mm, job.slice_mm)
    volume = render_planning(
        scene, planning_grid(scene, spacing, params), params, seed=1000 * job.placement + job.seed
    )
    reg = register_volume(volume)
    del volume
    base = {
        "placement": job.placement,
        "seed": job.seed,
        "slice_mm": job.slice_mm,
        "fre_mm": reg.fre_mm,
        "tre_predicted_mm": reg.tre_predicted_mm,
        "tre_actual_mm": rigid.discrepancy_mm(
            reg.robot_to_lps_mm, scene.robot_to_lps_mm, WORKSPACE_CENTRE_MM[None]
        ),
        "ct_wall_s": time.perf_counter() - t0,
    }
    if not job.scenarios:
        return [{**base, "link": "registration only"}]
    rows = []
    for sc in job.scenarios:
        t1 = time.perf_counter()
        target_r, _, _ = plan(reg, scene.lesion_lps_mm, None)
        spec = DriveSpec(job.controller, preset(sc.preset), job.seed, job.duration_s)
        summary, log, planned = drive(target_r, None, spec)
        pivot = np.array([log.blocks_m[-1][2], log.blocks_m[-1][3], 0.0])
        m = measure(scene, reg, planned * 1e3, log.tip_m[-1], pivot, spacing, params, seed=job.seed)
        rows.append(
            {
                **base,
                "link": sc.name,
                "error_true_mm": m["error_true_mm"],
                "error_image_mm": m["error_image_mm"],
                "image_minus_true_mm": abs(m["error_image_mm"] - m["error_true_mm"]),
                **{f"{k}_mm": v for k, v in m["error_parts_mm"].items()},
                "axis_error_deg": m["axis_error_deg"],
                "stopped_early": summary.error,
                "run_wall_s": time.perf_counter() - t1,
            }
        )
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    """Median and p95 of each column per (slice step, link), with the TRE comparison."""
    from needlebot.ct.study_report import COLUMNS

    out = []
    for sl in sorted({r["slice_mm"] for r in rows}):
        for link in dict.fromkeys(r["link"] for r in rows):
            sel = [r for r in rows if r["slice_mm"] == sl and r["link"] == link]
            if not sel:
                continue
            entry: dict = {"slice_mm": sl, "link": link, "n": len(sel)}
            for key, _ in COLUMNS:
                if key not in sel[0]:
                    continue
                v = np.array([r[key] for r in sel])
                entry[key] = {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}
            act = np.array([r["tre_actual_mm"] for r in sel])
            pred = np.array([r["tre_predicted_mm"] for r in sel])
            entry["tre_actual_mean_mm"] = float(act.mean())
            entry["tre_actual_p95_mm"] = float(np.percentile(act, 95))
            entry["tre_predicted_mean_mm"] = float(pred.mean())
            entry["fre_mean_mm"] = float(np.mean([r["fre_mm"] for r in sel]))
            out.append(entry)
    return out


#: Row keys that are timings: they go to timing.json, so results.json depends only on the inputs.
TIMING_KEYS = ("ct_wall_s", "run_wall_s")


def job_key(job: Job) -> str:
    """The job's file name in ``OUT/runs/`` (its inputs decide its result; see :func:`jobs_of`)."""
    return f"p{job.placement}-s{job.seed}-sl{job.slice_mm:g}"


def _worker(job: RunnerJob) -> dict:
    """Runner entry point: one planning CT's rows."""
    return {"rows": run_job(job.payload)}


def run_study(
    cfg: StudyConfig,
    out_dir: Path,
    jobs: int | None = None,
    progress: bool = True,
    resume: bool = True,
    cluster: str | None = None,
) -> dict:
    """Run every job through :func:`needlebot.jobs.runner.run_jobs` (one result file per job
    in ``out_dir/runs/``, resumed on a rerun; on the local pool or the Dask ``cluster`` of
    :mod:`needlebot.jobs.executors`), then write results.json, the table, the figure
    and timing.json. A failed job raises :class:`~needlebot.jobs.runner.JobsFailed` after the
    others were written. The folder is locked for the run."""
    from needlebot.experiment.run import locked

    with locked(out_dir):  # a second run into the same folder is refused
        return _run_study(cfg, out_dir, jobs, progress, resume, cluster)


def _run_study(
    cfg: StudyConfig,
    out_dir: Path,
    jobs: int | None,
    progress: bool,
    resume: bool,
    cluster: str | None,
) -> dict:
    from needlebot.core.atomic import write_json, write_text
    from needlebot.ct.study_report import figure, table
    from needlebot.jobs.executors import check_cluster
    from needlebot.jobs.runner import run_jobs

    check_cluster(cluster)
    t0 = time.perf_counter()
    _identify_once(cfg)
    todo = jobs_of(cfg)
    runner_jobs = [RunnerJob(job_key(j), j) for j in todo]
    n = jobs if jobs is not None else cfg.jobs
    stored = run_jobs(
        runner_jobs,
        _worker,
        out_dir,
        n_jobs=max(0, n),
        cluster=cluster,
        resume=resume,
        progress=progress,
        desc=cfg.name,
    )
    rows, timings = [], []
    for job, rec in zip(runner_jobs, stored, strict=True):
        for r in rec["rows"]:
            rows.append({k: v for k, v in r.items() if k not in TIMING_KEYS})
            timings.append({"key": job.key, **{k: r[k] for k in TIMING_KEYS if k in r}})
    summary = summarise(rows)
    wall = time.perf_counter() - t0
    result = {"name": cfg.name, "rows": rows, "summary": summary, "jobs": len(todo)}
    write_json(out_dir / "results.json", result)
    write_json(out_dir / "timing.json", {"wall_s": wall, "rows": timings})
    write_text(out_dir / "ct_targeting.md", table(summary, wall, len(rows)))
    figure(rows, out_dir / "ct_targeting.png")
    return {**result, "wall_s": wall}


def _identify_once(cfg: StudyConfig) -> None:
    """Identify (or load) the controller's model before the workers need it."""
    import dataclasses

    from needlebot.controllers import registry
    from needlebot.experiment.modelstore import ModelInputs, cached_model
    from needlebot.experiment.spec import ControllerSpec, ExperimentConfig

    try:
        info = registry.info(cfg.controller)
    except UserError:
        raise
    if info.needs_model:
        exp = ExperimentConfig(name="ct", controllers=(ControllerSpec(label=cfg.controller),))
        cached_model(dataclasses.replace(ModelInputs.of(exp), seed=0), log=lambda msg: None)


def is_study_file(path: Path) -> bool:
    """Whether the TOML file at ``path`` is a CT study (``kind = "ct-targeting"``)."""
    import tomllib

    from needlebot.core.tomllines import MAX_FILE_BYTES

    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            return False  # not read here: the experiment loader names the limit
        return tomllib.loads(path.read_text(encoding="utf-8")).get("kind") == KIND
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return False  # the experiment loader reports what is wrong, in one line


def run_study_command(
    path: Path,
    out: str | Path | None,
    jobs: int | None,
    progress: bool = True,
    resume: bool = True,
    cluster: str | None = None,
) -> int:
    """``needlebot experiment`` on a CT study file: run it and print its table."""
    cfg = load_study(path)
    out_dir = Path(out) if out is not None else Path("results") / cfg.name
    result = run_study(cfg, out_dir, jobs, progress, resume, cluster)
    print((out_dir / "ct_targeting.md").read_text())
    print(
        f"experiment {cfg.name}: {result['jobs']} CTs, {len(result['rows'])} rows in "
        f"{result['wall_s']:.1f} s wall; results: {out_dir}/ (results.json, ct_targeting.md, "
        "ct_targeting.png, timing.json, runs/)"
    )
    failed = [r for r in result["rows"] if r.get("stopped_early")]
    return 1 if failed else 0
