"""Run many independent jobs reproducibly: in parallel (local processes or a Dask cluster),
each result written once, atomically, and resumed on a rerun.

>>> jobs = [Job(f"mpc-{d}ms", RunConfig(delay_ms=d)) for d in (0, 50)]
>>> results = run_jobs(jobs, simulate_one, Path("out"), n_jobs=2)

The workers only compute (:func:`~.records.compute`); this process writes each job's
``out_dir/runs/<key>.json`` (and ``<key>.npz``, or ``<key>.error.json``) as its result comes
back (:mod:`.records` gives the format), so the files are the same whichever executor
(:mod:`.executors`) ran the job, and a run on one resumes a run on another. A stored file that
cannot be read is recomputed with a warning naming it; a stored result computed by other code
(another :func:`~needlebot.core.fingerprint.code_fingerprint`: needlebot's sources or the
numerical libraries differ) is recomputed, and one line says how many.

Local worker processes die with their parent: each sets ``PR_SET_PDEATHSIG`` (Linux) and
watches the parent's pid.

JSON convention: non-finite floats (NaN, +-inf) are written as ``null``; numpy scalars and arrays
become numbers and lists; tuples lists; paths strings.
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from needlebot.core import atomic
from needlebot.core.config import stable_hash, to_plain
from needlebot.core.errors import RunError
from needlebot.core.fingerprint import WHAT_DIFFERS, code_fingerprint
from needlebot.core.outputs import disk_full
from needlebot.jobs.executors import Executor, InlineExecutor, open_executor
from needlebot.jobs.pool import check_picklable
from needlebot.jobs.records import (
    ARRAYS_KEY,
    Failure,
    Stored,
    compute,
    load_result,
    one_line,
    record_failure,
    store,
    stored_state,
)

__all__ = ["ARRAYS_KEY", "Job", "JobsFailed", "JobsReport", "load_result", "run_jobs"]

#: Folder under ``out_dir`` holding the per-job files.
RUNS_DIR = "runs"
#: Job keys: a letter or digit first (temporary files start with a dot), then ``[A-Za-z0-9._-]``.
_KEY_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")
#: Failed jobs named in the one-line :class:`JobsFailed` message.
_MAX_LISTED = 3


@dataclass(frozen=True)
class Job:
    """One independent unit of work.

    Attributes:
        key: unique name, used for the file names (``[A-Za-z0-9][A-Za-z0-9._-]*``, not ending in
            ``.error``).
        payload: the worker's input; picklable (frozen dataclasses are fine).
        key_data: what determines the result, as data :func:`~.core.config.to_plain` converts;
            its :func:`needlebot.core.config.stable_hash` decides whether a stored result is still
            valid. None: the payload itself.
    """

    key: str
    payload: Any
    key_data: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not _KEY_RE.match(self.key):
            raise ValueError(
                f"job key {self.key!r} must match [A-Za-z0-9][A-Za-z0-9._-]* (it names files)"
            )
        if self.key.endswith(".error"):
            raise ValueError(f"job key {self.key!r} must not end in '.error'")

    def plain_key_data(self) -> Any:
        return to_plain(self.payload if self.key_data is None else self.key_data)


class JobsFailed(RunError):
    """Some jobs raised; every other job's result was written. The message is one line.

    Attributes:
        failures: job key -> one-line ``"Type: message"``, in job order.
        results: per job, in job order, its result dict or None if it failed.
    """

    def __init__(self, failures: dict[str, str], results: list[dict | None], runs_dir: Path):
        self.failures = failures
        self.results = results
        shown = list(failures.items())[:_MAX_LISTED]
        listed = "; ".join(f"{key}: {message}" for key, message in shown)
        if len(failures) > len(shown):
            listed += f"; and {len(failures) - len(shown)} more"
        super().__init__(
            f"{len(failures)} of {len(results)} jobs failed ({listed}; tracebacks in "
            f"{runs_dir}/<key>.error.json)"
        )


@dataclass
class JobsReport:
    """What :func:`run_jobs_report` did.

    Attributes:
        results: one dict per job, in job order, as stored (see :func:`run_jobs`).
        ran: the keys of the jobs computed in this call (the others were resumed).
        other_code: the keys of those among them whose stored result of the same key data was
            computed by other code.
        executor: where they ran (e.g. ``"2 local processes"``).
        n_workers: calls that could run at once.
        elapsed_s: wall time of the call (s).
    """

    results: list[dict]
    ran: list[str] = field(default_factory=list)
    other_code: list[str] = field(default_factory=list)
    executor: str = ""
    n_workers: int = 1
    elapsed_s: float = 0.0


def run_jobs(
    jobs: Sequence[Job], worker: Callable[[Job], dict], out_dir: str | Path, **kw: Any
) -> list[dict]:
    """Run ``worker(job)`` for every job, writing each result to ``out_dir/runs/``; the results
    (:attr:`JobsReport.results`). Keywords as :func:`run_jobs_report`."""
    return run_jobs_report(jobs, worker, out_dir, **kw).results


def _check_jobs(jobs: list[Job], n_jobs: int) -> None:
    for job in jobs:
        if not isinstance(job, Job):
            raise ValueError(f"jobs must be Job instances, got {type(job).__name__}")
    seen: set[str] = set()
    duplicates = sorted({j.key for j in jobs if j.key in seen or seen.add(j.key)})  # type: ignore[func-returns-value]
    if duplicates:
        raise ValueError(f"duplicate job keys: {', '.join(duplicates)}")
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 0:
        raise ValueError(f"n_jobs must be an integer >= 0 (0 = all CPUs), got {n_jobs!r}")


def _key_hashes(jobs: Sequence[Job]) -> tuple[dict[str, Any], dict[str, str]]:
    """Each job's key data as plain data and its stable hash, by key."""
    plain, hashes = {}, {}
    for job in jobs:
        try:
            plain[job.key] = job.plain_key_data()
            hashes[job.key] = stable_hash(plain[job.key])
        except TypeError as exc:
            raise ValueError(f"job {job.key!r}: key data must be plain config data: {exc}") from exc
    return plain, hashes


def _to_do(
    jobs: list[Job], runs_dir: Path, hashes: dict[str, str], resume: bool, label: str
) -> tuple[list[Job], list[str]]:
    """The jobs to compute (every one without ``resume``, else those without a reusable stored
    result), and the keys of those whose stored result was computed by other code (one line on
    stderr says how many)."""
    code_fingerprint()  # of the sources now, before any job runs (cached for the records)
    if not resume:
        return list(jobs), []
    todo, other_code = [], []
    for job in jobs:
        state = stored_state(runs_dir, job.key, hashes[job.key])
        if state is not Stored.REUSABLE:
            todo.append(job)
        if state is Stored.OTHER_CODE:
            other_code.append(job.key)
    if other_code:
        print(
            f"{label}resume: {len(other_code)} stored results were computed by other code "
            f"({WHAT_DIFFERS}): recomputing them",
            file=sys.stderr,
        )
    return todo, other_code


def run_jobs_report(
    jobs: Sequence[Job],
    worker: Callable[[Job], dict],
    out_dir: str | Path,
    *,
    n_jobs: int = 1,
    cluster: str | None = None,
    resume: bool = True,
    progress: bool = True,
    desc: str = "",
    arrays: bool = True,
) -> JobsReport:
    """Run ``worker(job)`` for every job, writing each result to ``out_dir/runs/``.

    Args:
        jobs: the jobs; keys must be unique.
        worker: a module-level function (it is pickled to the workers) taking a :class:`Job`
            and returning a JSON-able dict, optionally with numpy arrays under
            :data:`ARRAYS_KEY`.
        out_dir: output folder (created).
        n_jobs: local worker processes; 1 runs inline in this process, 0 uses every CPU.
        cluster: run on Dask instead: ``"local[:N]"`` or a scheduler address
            (:mod:`.executors`); None: the local pool.
        resume: skip jobs whose result file exists for the same key data and was computed by
            this code (the same :func:`~needlebot.core.fingerprint.code_fingerprint`).
        progress: show a progress bar on stderr (only when stderr is a terminal). A one-line
            summary (run / resumed / failed counts, where, wall time) is printed to stderr
            always.
        desc: label for the progress bar and the summary line.
        arrays: the results hold their arrays (under :data:`ARRAYS_KEY`); False: they do not
            (read one job at a time with :func:`~.records.load_arrays` where needed), so the
            memory does not grow with the jobs' arrays.

    Returns:
        The report; its ``results`` hold one dict per job, in job order, as stored (read back
        from the files, so fresh and resumed results are identical; NaN comes back as None).

    Raises:
        JobsFailed: some jobs raised (after all other results were written).
        KeyboardInterrupt: pending jobs were cancelled and running ones stopped; completed
            files stay.
    """
    jobs = list(jobs)
    _check_jobs(jobs, n_jobs)
    if n_jobs == 0:
        n_jobs = os.cpu_count() or 1

    runs_dir = Path(out_dir) / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    atomic.remove_stale_temps(runs_dir)
    plain, hashes = _key_hashes(jobs)
    label = f"{desc}: " if desc else ""
    todo, other_code = _to_do(jobs, runs_dir, hashes, resume, label)
    n_resumed = len(jobs) - len(todo)
    failures: dict[str, str] = {}
    start = time.perf_counter()

    from tqdm import tqdm

    bar = tqdm(
        total=len(jobs),
        initial=n_resumed,
        desc=desc or "jobs",
        unit="job",
        file=sys.stderr,
        disable=not (progress and sys.stderr.isatty()),
        leave=False,
    )
    executor = open_executor(n_jobs, len(todo), cluster)
    if not isinstance(executor, InlineExecutor):
        check_picklable(worker)
    with bar, executor:
        where, n_workers = executor.label, executor.n_workers
        _run_all(executor, worker, todo, runs_dir, plain, hashes, failures, bar)

    results: list[dict | None] = []
    for job in jobs:
        if job.key in failures:
            results.append(None)
            continue
        loaded = load_result(runs_dir, job.key, hashes[job.key], warn=True, arrays=arrays)
        if loaded is None:  # written moments ago: only an outside deletion gets here
            failures[job.key] = "result file missing after the job completed"
        results.append(loaded)

    elapsed = time.perf_counter() - start
    n_failed = len(failures)
    print(
        f"{label}{len(jobs)} jobs: {len(todo) - n_failed} run, {n_resumed} resumed, "
        f"{n_failed} failed in {elapsed:.1f} s on {where} ({runs_dir})",
        file=sys.stderr,
    )
    if failures:
        ordered = {j.key: failures[j.key] for j in jobs if j.key in failures}
        raise JobsFailed(ordered, results, runs_dir)
    ran = [j.key for j in todo]
    return JobsReport(results, ran, other_code, where, n_workers, elapsed)  # type: ignore[arg-type]


def _run_all(
    executor: Executor,
    worker: Callable[[Job], dict],
    todo: list[Job],
    runs_dir: Path,
    plain: dict[str, Any],
    hashes: dict[str, str],
    failures: dict[str, str],
    bar: Any,
) -> None:
    """Compute ``todo`` on ``executor`` and write each job's files as its outcome arrives."""
    calls = [(worker, job) for job in todo]
    for i, outcome, error in executor.run(compute, calls, [j.key for j in todo]):
        job = todo[i]
        if error is not None:  # the executor could not run it (a worker died, ...)
            if disk_full(error):
                raise error
            record_failure(runs_dir, job.key, hashes[job.key], Failure.of(error))
            failures[job.key] = one_line(error)
        else:
            message = store(runs_dir, outcome, hashes[job.key], plain[job.key])
            if message is not None:
                failures[job.key] = message
        bar.update(1)
        if not bar.disable:
            bar.set_postfix_str(executor.status(), refresh=False)
