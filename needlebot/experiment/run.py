"""Run a whole experiment: validate, identify, tune, run every case in parallel, report, video.

The output folder is locked for the run (a second run into it is refused), the previous run's
report is removed at the start (so a failed rerun leaves nothing that looks current), and each
case runs in a worker process from its frozen :class:`~needlebot.experiment.assemble.CaseSetup`,
keyed for resume by what determines its result.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from needlebot.controllers import registry
from needlebot.core import atomic
from needlebot.core.errors import UserError
from needlebot.core.fingerprint import code_fingerprint
from needlebot.experiment.assemble import (
    CaseSetup,
    build_controller,
    case_setup,
    make_plant,
    run_setup,
)
from needlebot.experiment.bound import bound, physics_only_rtf, simulated_s
from needlebot.experiment.modelstore import identify
from needlebot.experiment.preflight import validate
from needlebot.experiment.pretune import tune
from needlebot.experiment.report import TIMING_JSON, remove_report, timing_table, write_report
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, ExperimentConfig, cases
from needlebot.experiment.video import write_video
from needlebot.identification.arx import PlantModel
from needlebot.jobs.executors import check_cluster
from needlebot.jobs.records import load_arrays
from needlebot.jobs.runner import ARRAYS_KEY, RUNS_DIR, Job, run_jobs_report

LOCK_FILE = ".needlebot.lock"
IDENTIFICATION_DIR = "identification"

Log = Callable[[str], None]


def needs_model(cfg: ExperimentConfig) -> bool:
    """Whether any controller of the experiment declares that it needs the identified model."""
    return any(registry.info(spec.registry_name).needs_model for spec in cfg.controllers)


@contextlib.contextmanager
def locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on the output folder ``out`` (created) for the block."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            raise UserError(
                f"--out {out} is in use by another needlebot run (pid {holder}); wait for it "
                "or choose another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        os.close(fd)


def _worker(job: Job) -> dict:
    """Process-pool entry point: one case from its frozen setup."""
    setup: CaseSetup = job.payload
    result, log = run_setup(setup)
    record = result.to_record()
    record[ARRAYS_KEY] = log.arrays()
    return record


def _check_free_settings(cfg: ExperimentConfig, model: PlantModel | None, tuned: dict) -> None:
    """Controllers without a declared settings type: build each once (after identification,
    which a model-based one needs), so a bad setting fails before the runs."""
    plant = None
    for spec in cfg.controllers:
        if registry.info(spec.registry_name).settings_type is not None:
            continue
        plant = plant or make_plant(cfg)
        setup = case_setup(cfg, Case(spec.label, 0.0), model, tuned)
        try:
            build_controller(setup, plant)
        except ValueError as exc:
            raise UserError(f"controller {spec.label!r}: {exc}") from None


@dataclass
class ExperimentOutcome:
    """What :func:`run_experiment` produced.

    Attributes:
        failed: the cases that stopped early (no table row; the command exits non-zero).
    """

    config: ExperimentConfig
    out_dir: Path
    cases: list[CaseResult]
    files: dict[str, Path]
    wall_time_s: dict[str, float]
    bound: dict[str, Any] = field(default_factory=dict)

    @property
    def failed(self) -> list[CaseResult]:
        return [r for r in self.cases if not r.complete]


def output_dir(cfg: ExperimentConfig, out_dir: str | Path | None) -> Path:
    """``out_dir``, or ``results/<name>``; an empty path is refused."""
    if out_dir is None:
        return Path("results") / cfg.name
    if str(out_dir).strip() == "":
        raise UserError('--out "" names no folder; give a folder, e.g. --out results/x')
    return Path(out_dir)


def run_experiment(
    cfg: ExperimentConfig,
    out_dir: str | Path | None = None,
    *,
    video: bool = True,
    jobs: int | None = None,
    resume: bool = True,
    progress: bool = True,
    log: Log | None = None,
    cluster: str | None = None,
) -> ExperimentOutcome:
    """Validate, identify, tune, run every case in parallel (local processes, or on the Dask
    cluster ``cluster``: see :mod:`needlebot.jobs.executors`), then write the report and
    video."""
    say: Log = log or (lambda msg: print(msg, file=sys.stderr))
    out = output_dir(cfg, out_dir)
    if jobs is not None and not 0 <= jobs <= 256:
        raise UserError(f"--jobs = {jobs} must be in 0..256 (0 = every CPU)")
    check_cluster(cluster)
    validate(cfg, out, video)
    n_jobs = cfg.jobs if jobs is None else jobs
    with locked(out):
        return _run(cfg, out, video, _Runs(n_jobs, cluster, resume, progress), say)


@dataclass(frozen=True)
class _Runs:
    """How the cases run: local processes (``n_jobs``) or a Dask ``cluster``; resumed or not."""

    n_jobs: int
    cluster: str | None
    resume: bool
    progress: bool


def _run(cfg: ExperimentConfig, out: Path, video: bool, how: _Runs, log: Log) -> ExperimentOutcome:
    t0 = time.perf_counter()
    n_jobs, resume = how.n_jobs, how.resume
    remove_report(out)
    atomic.remove_stale_temps(out)
    model, ident_summary = None, None
    if needs_model(cfg):
        model, ident_summary, _ = identify(cfg, out / IDENTIFICATION_DIR, resume, log)
    t_ident = time.perf_counter()
    tuned = tune(cfg, model, out, resume, log)
    _check_free_settings(cfg, model, tuned)
    t_tune = time.perf_counter()

    all_cases = cases(cfg)
    setups = [case_setup(cfg, case, model, tuned) for case in all_cases]
    job_list = [
        Job(c.key, s, key_data=s.key_data()) for c, s in zip(all_cases, setups, strict=True)
    ]
    rtf = physics_only_rtf(cfg)
    t_probe = time.perf_counter()
    report = run_jobs_report(
        job_list,
        _worker,
        out,
        n_jobs=n_jobs,
        cluster=how.cluster,
        resume=resume,
        progress=how.progress,
        desc=cfg.name,
        arrays=False,  # the report reads a case's arrays only where a figure draws it
    )
    del job_list  # each job's key data (a few kB a case): not needed by the report
    results = [CaseResult.from_record(r) for r in report.results]
    t_runs = time.perf_counter()
    ran = set(report.ran)
    sim = simulated_s(
        [s for c, s in zip(all_cases, setups, strict=True) if c.key in ran],
        [r.samples for c, r in zip(all_cases, results, strict=True) if c.key in ran],
    )
    figures = bound(sim, rtf, _physics_workers(report.n_workers, how.cluster), t_runs - t_probe)
    runs_dir = out / RUNS_DIR
    files = write_report(
        cfg, out, all_cases, results, lambda c: load_arrays(runs_dir, c.key), ident_summary, tuned
    )
    t_report = time.perf_counter()
    wall = {
        "identification_s": t_ident - t0,
        "tuning_s": t_tune - t_ident,
        "probe_s": t_probe - t_tune,
        "runs_s": t_runs - t_probe,
        "report_s": t_report - t_runs,
    }
    if video and cfg.video.enabled and cfg.video.cases:
        files["video"] = write_video(cfg, model, tuned, log=log, jobs=n_jobs, results=results)
    wall["video_s"] = time.perf_counter() - t_report
    wall["total_s"] = time.perf_counter() - t0
    timing = {
        "wall_time_s": wall,
        **figures,
        "executor": report.executor,
        "code_fingerprint": code_fingerprint(),  # of every case's result (not in results.json)
    }
    files["timing"] = atomic.write_json(
        out / TIMING_JSON, {**timing, **timing_table(all_cases, results)}
    )
    return ExperimentOutcome(cfg, out, results, files, wall, figures)


def _physics_workers(n_workers: int, cluster: str | None) -> int:
    """Workers that can step physics at once: on this machine (the pool, a LocalCluster) no
    more than its CPUs; on a remote cluster its worker threads."""
    if cluster is not None and not cluster.startswith("local"):
        return n_workers
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(n_workers, cpus or 1))
