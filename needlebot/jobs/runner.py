"""Run many independent jobs reproducibly: parallel processes, atomic result files, resume.

>>> jobs = [Job(f"mpc-{d}ms", RunConfig(delay_ms=d)) for d in (0, 50)]
>>> results = run_jobs(jobs, simulate_one, Path("out"), n_jobs=2)

Each job's result is written as ``out_dir/runs/<key>.json``::

    {"key": ..., "config_hash": stable_hash(key data), "config": key data,
     "elapsed_s": wall time of the worker call (s), "arrays": [names] | null, "result": {...}}

and the arrays the worker returns under :data:`ARRAYS_KEY` as ``<key>.npz``. The ``.json`` is
written last (after the ``.npz``), so its presence marks a complete result. A failed job leaves
``<key>.error.json`` instead. Every file goes through :mod:`~.core.atomic`, so an interrupted
run leaves only complete files. A stored file that cannot be read is recomputed with a warning
naming it.

Worker processes die with their parent: each sets ``PR_SET_PDEATHSIG`` (Linux) and watches the
parent's pid, so a killed parent leaves no worker writing.

JSON convention: non-finite floats (NaN, +-inf) are written as ``null``; numpy scalars and arrays
become numbers and lists; tuples lists; paths strings.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
import time
import traceback
import zipfile
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core import atomic
from needlebot.core.config import stable_hash, to_plain
from needlebot.core.errors import RunError
from needlebot.core.outputs import disk_full
from needlebot.jobs.pool import WorkerPool, check_picklable

#: Reserved result key: a mapping name -> array saved as ``<key>.npz`` rather than in the JSON.
ARRAYS_KEY = "arrays"
#: Folder under ``out_dir`` holding the per-job files.
RUNS_DIR = "runs"
#: Job keys: a letter or digit first (temporary files start with a dot), then ``[A-Za-z0-9._-]``.
_KEY_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")
#: Longest one-line error message kept in :class:`JobsFailed` (characters).
_MAX_MESSAGE = 300
#: Failed jobs named in the one-line :class:`JobsFailed` message.
_MAX_LISTED = 3
#: Array names numpy's ``savez`` reserves for its own arguments.
_SAVEZ_RESERVED = frozenset({"file", "allow_pickle"})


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


# --------------------------------------------------------------------------------------------
# Result files
# --------------------------------------------------------------------------------------------


def result_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.json"


def arrays_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.npz"


def error_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.error.json"


def _warn(path: Path, exc: BaseException) -> None:
    print(
        f"warning: cannot read {path} ({type(exc).__name__}: {exc}); computing it again",
        file=sys.stderr,
    )


def load_result(
    runs_dir: str | Path, key: str, config_hash: str | None = None, *, warn: bool = False
) -> dict | None:
    """The stored result of job ``key`` (arrays under :data:`ARRAYS_KEY`), or None.

    None when there is no complete result file, it is unreadable (``warn``: a warning names the
    damaged file), its arrays are missing, or (when ``config_hash`` is given) it was computed
    for another payload.
    """
    runs_dir = Path(runs_dir)
    path = result_path(runs_dir, key)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(record, dict) or not isinstance(record.get("result"), dict):
            raise ValueError("not a result record")
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        if warn:
            _warn(path, exc)
        return None
    if config_hash is not None and record.get("config_hash") != config_hash:
        return None
    result = dict(record["result"])
    names = record.get("arrays")
    if names:
        npz_path = arrays_path(runs_dir, key)
        try:
            with np.load(npz_path, allow_pickle=False) as npz:
                stored = {name: npz[name] for name in names}
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            if warn:
                _warn(npz_path, exc)
            return None
        result[ARRAYS_KEY] = stored
    return result


def _unlink(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        path.unlink()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    message = f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
    return message if len(message) <= _MAX_MESSAGE else message[: _MAX_MESSAGE - 3] + "..."


def _execute(
    worker: Callable[[Any], dict], job: Job, runs_dir: Path, config_hash: str
) -> tuple[str, str | None]:
    """Run one job and write its files; returns ("ok", None) or ("error", one-line message)."""
    start = time.perf_counter()
    try:
        result = worker(job)
        if not isinstance(result, Mapping):
            raise TypeError(f"worker returned {type(result).__name__}, expected a dict")
        result = dict(result)
        arrays = result.pop(ARRAYS_KEY, None)
        names = None
        if arrays is not None:
            if not isinstance(arrays, Mapping):
                raise TypeError(f"result[{ARRAYS_KEY!r}] must be a dict of name -> array")
            bad = [n for n in arrays if not isinstance(n, str) or n in _SAVEZ_RESERVED]
            if bad:
                raise ValueError(f"invalid array names {bad!r}")
            names = list(arrays)
            atomic.savez(arrays_path(runs_dir, job.key), **arrays)
        else:
            _unlink(arrays_path(runs_dir, job.key))
        record = {
            "key": job.key,
            "config_hash": config_hash,
            "config": job.plain_key_data(),
            "elapsed_s": time.perf_counter() - start,
            "arrays": names,
            "result": result,
        }
        atomic.write_json(result_path(runs_dir, job.key), record)
        _unlink(error_path(runs_dir, job.key))
        return "ok", None
    except OSError as exc:
        if disk_full(exc):  # not the job's failure: the whole run stops, a rerun resumes
            raise
        _record_failure(runs_dir, job.key, config_hash, exc, time.perf_counter() - start)
        return "error", _one_line(exc)
    except Exception as exc:  # noqa: BLE001 — a failing job must not lose the others
        _record_failure(runs_dir, job.key, config_hash, exc, time.perf_counter() - start)
        return "error", _one_line(exc)


def _record_failure(
    runs_dir: Path, key: str, config_hash: str, exc: BaseException, elapsed_s: float = 0.0
) -> None:
    """Replace any stale result of ``key`` by ``<key>.error.json``."""
    _unlink(result_path(runs_dir, key))
    _unlink(arrays_path(runs_dir, key))
    atomic.write_json(
        error_path(runs_dir, key),
        {
            "key": key,
            "config_hash": config_hash,
            "type": type(exc).__name__,
            "message": str(exc),
            "traceback": "".join(traceback.format_exception(exc)),
            "elapsed_s": elapsed_s,
        },
    )


# --------------------------------------------------------------------------------------------
# The runner
# --------------------------------------------------------------------------------------------


def run_jobs(
    jobs: Sequence[Job],
    worker: Callable[[Job], dict],
    out_dir: str | Path,
    *,
    n_jobs: int = 1,
    resume: bool = True,
    progress: bool = True,
    desc: str = "",
) -> list[dict]:
    """Run ``worker(job)`` for every job, writing each result to ``out_dir/runs/``.

    Args:
        jobs: the jobs; keys must be unique.
        worker: a module-level function (it is pickled to the worker processes) taking a
            :class:`Job` and returning a JSON-able dict, optionally with numpy arrays under
            :data:`ARRAYS_KEY`.
        out_dir: output folder (created).
        n_jobs: worker processes; 1 runs inline in this process, 0 uses every CPU.
        resume: skip jobs whose result file exists for the same key data.
        progress: show a progress bar on stderr (only when stderr is a terminal). A one-line
            summary (run / resumed / failed counts, wall time) is printed to stderr always.
        desc: label for the progress bar and the summary line.

    Returns:
        One dict per job, in job order, as stored (read back from the files, so fresh and
        resumed results are identical; NaN comes back as None).

    Raises:
        JobsFailed: some jobs raised (after all other results were written).
        KeyboardInterrupt: pending jobs were cancelled and running ones stopped; completed
            files stay.
    """
    jobs = list(jobs)
    n_jobs = _check_jobs(jobs, n_jobs)
    runs_dir = Path(out_dir) / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    atomic.remove_stale_temps(runs_dir)
    hashes = _key_hashes(jobs)
    todo = [
        j for j in jobs if not (resume and load_result(runs_dir, j.key, hashes[j.key], warn=True))
    ]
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
    try:
        if n_jobs == 1 or len(todo) <= 1:
            for job in todo:
                status, message = _execute(worker, job, runs_dir, hashes[job.key])
                if status == "error":
                    failures[job.key] = message or ""
                bar.update(1)
        elif todo:
            _run_pool(todo, worker, runs_dir, hashes, min(n_jobs, len(todo)), failures, bar)
    finally:
        bar.close()
    results = _read_results(jobs, runs_dir, hashes, failures)
    elapsed = time.perf_counter() - start
    n_failed = len(failures)
    label = f"{desc}: " if desc else ""
    print(
        f"{label}{len(jobs)} jobs: {len(todo) - n_failed} run, {n_resumed} resumed, "
        f"{n_failed} failed in {elapsed:.1f} s ({runs_dir})",
        file=sys.stderr,
    )
    if failures:
        ordered = {j.key: failures[j.key] for j in jobs if j.key in failures}
        raise JobsFailed(ordered, results, runs_dir)
    return results  # type: ignore[return-value]


def _check_jobs(jobs: list[Job], n_jobs: int) -> int:
    """Refuse non-Jobs, shared keys and a bad ``n_jobs``; the workers to use (0: every CPU)."""
    for job in jobs:
        if not isinstance(job, Job):
            raise ValueError(f"jobs must be Job instances, got {type(job).__name__}")
    seen: set[str] = set()
    duplicates = sorted({j.key for j in jobs if j.key in seen or seen.add(j.key)})  # type: ignore[func-returns-value]
    if duplicates:
        raise ValueError(f"duplicate job keys: {', '.join(duplicates)}")
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 0:
        raise ValueError(f"n_jobs must be an integer >= 0 (0 = all CPUs), got {n_jobs!r}")
    if n_jobs == 0:
        n_jobs = os.cpu_count() or 1
    return n_jobs


def _key_hashes(jobs: list[Job]) -> dict[str, str]:
    """Job key -> hash of its key data (what a stored result must match to be resumed)."""
    hashes: dict[str, str] = {}
    for job in jobs:
        try:
            hashes[job.key] = stable_hash(job.plain_key_data())
        except TypeError as exc:
            raise ValueError(f"job {job.key!r}: key data must be plain config data: {exc}") from exc
    return hashes


def _read_results(
    jobs: list[Job], runs_dir: Path, hashes: dict[str, str], failures: dict[str, str]
) -> list[dict | None]:
    """Every job's stored result in job order (None: failed; a missing file joins ``failures``)."""
    results: list[dict | None] = []
    for job in jobs:
        if job.key in failures:
            results.append(None)
            continue
        loaded = load_result(runs_dir, job.key, hashes[job.key], warn=True)
        if loaded is None:  # written moments ago: only an outside deletion gets here
            failures[job.key] = "result file missing after the job completed"
        results.append(loaded)
    return results


def _run_pool(
    todo: list[Job],
    worker: Callable[[Job], dict],
    runs_dir: Path,
    hashes: dict[str, str],
    n_workers: int,
    failures: dict[str, str],
    bar: Any,
) -> None:
    check_picklable(worker)
    with WorkerPool(n_workers) as pool:
        futures: dict[Future, Job] = {}
        for job in todo:
            futures[pool.submit(_execute, worker, job, runs_dir, hashes[job.key])] = job
        for future in as_completed(futures):
            job = futures[future]
            try:
                status, message = future.result()
            except BrokenProcessPool as exc:
                # a worker process died (segfault, out of memory, killed): not a Python error
                status, message = "error", f"worker process died abruptly ({exc})"
                _record_failure(runs_dir, job.key, hashes[job.key], exc)
            except OSError as exc:
                if disk_full(exc):
                    raise
                status, message = "error", _one_line(exc)
                _record_failure(runs_dir, job.key, hashes[job.key], exc)
            except Exception as exc:  # noqa: BLE001 — e.g. the payload could not be pickled
                status, message = "error", _one_line(exc)
                _record_failure(runs_dir, job.key, hashes[job.key], exc)
            if status == "error":
                failures[job.key] = message or ""
            bar.update(1)
