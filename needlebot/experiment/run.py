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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from needlebot.controllers import registry
from needlebot.core import atomic
from needlebot.core.errors import UserError
from needlebot.experiment.assemble import (
    CaseSetup,
    build_controller,
    case_setup,
    make_plant,
    run_setup,
)
from needlebot.experiment.modelstore import identify
from needlebot.experiment.preflight import validate
from needlebot.experiment.pretune import tune
from needlebot.experiment.report import TIMING_JSON, remove_report, timing_table, write_report
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, ExperimentConfig, cases
from needlebot.experiment.video import write_video
from needlebot.identification.arx import PlantModel
from needlebot.jobs.runner import ARRAYS_KEY, Job, run_jobs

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
) -> ExperimentOutcome:
    """Validate, identify, tune, run every case in parallel, then write the report and video."""
    say: Log = log or (lambda msg: print(msg, file=sys.stderr))
    out = output_dir(cfg, out_dir)
    if jobs is not None and not 0 <= jobs <= 256:
        raise UserError(f"--jobs = {jobs} must be in 0..256 (0 = every CPU)")
    validate(cfg, out, video)
    with locked(out):
        return _run(cfg, out, video, cfg.jobs if jobs is None else jobs, resume, progress, say)


def _run(
    cfg: ExperimentConfig,
    out: Path,
    video: bool,
    n_jobs: int,
    resume: bool,
    progress: bool,
    log: Log,
) -> ExperimentOutcome:
    t0 = time.perf_counter()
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
    job_list = []
    for case in all_cases:
        setup = case_setup(cfg, case, model, tuned)
        job_list.append(Job(case.key, setup, key_data=setup.key_data()))
    stored = run_jobs(
        job_list, _worker, out, n_jobs=n_jobs, resume=resume, progress=progress, desc=cfg.name
    )
    results = [
        CaseResult.from_record({k: v for k, v in r.items() if k != ARRAYS_KEY}) for r in stored
    ]
    arrays: list[dict[str, np.ndarray]] = [r.get(ARRAYS_KEY) or {} for r in stored]
    t_runs = time.perf_counter()
    files = write_report(cfg, out, all_cases, results, arrays, ident_summary, tuned)
    t_report = time.perf_counter()
    wall = {
        "identification_s": t_ident - t0,
        "tuning_s": t_tune - t_ident,
        "runs_s": t_runs - t_tune,
        "report_s": t_report - t_runs,
    }
    if video and cfg.video.enabled and cfg.video.cases:
        files["video"] = write_video(cfg, model, tuned, log=log, jobs=n_jobs, results=results)
    wall["video_s"] = time.perf_counter() - t_report
    wall["total_s"] = time.perf_counter() - t0
    files["timing"] = atomic.write_json(
        out / TIMING_JSON,
        {"wall_time_s": wall, **timing_table(all_cases, results)},
    )
    return ExperimentOutcome(cfg, out, results, files, wall)
