"""Run many independent jobs reproducibly: parallel processes, atomic result files, resume.

>>> jobs = [Job(f"mpc-{d}ms", RunConfig(delay_ms=d, seed=derive_seed(1, "mpc", d))) for d in ...]
>>> results = run_jobs(jobs, simulate_one, Path("out"), n_jobs=2)

Each job's result is written as ``out_dir/runs/<key>.json``::

    {"key": ..., "config_hash": stable_hash(payload), "config": to_plain(payload),
     "elapsed_s": wall time of the worker call (s), "arrays": [names] | null, "result": {...}}

and the arrays the worker returns under :data:`ARRAYS_KEY` as ``<key>.npz``. The ``.json`` is
written last (after the ``.npz``), so its presence marks a complete result. A failed job leaves
``<key>.error.json`` instead. Every file goes through a temporary file in the same folder and
``os.replace``, so an interrupted run leaves only complete files.

JSON convention: non-finite floats (NaN, +-inf) are written as ``null``; numpy scalars and arrays
become numbers and lists; tuples lists; paths strings.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import pickle
import re
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.config import stable_hash, to_plain

#: Reserved result key: a mapping name -> array saved as ``<key>.npz`` rather than in the JSON.
ARRAYS_KEY = "arrays"
#: Folder under ``out_dir`` holding the per-job files.
RUNS_DIR = "runs"
#: Job keys: a letter or digit first (temporary files start with a dot), then ``[A-Za-z0-9._-]``.
_KEY_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")
#: Longest one-line error message kept in :class:`JobsFailed` (characters).
_MAX_MESSAGE = 300
#: Seconds to wait for terminated worker processes after an interrupt.
_TERMINATE_WAIT_S = 5.0
#: Array names numpy's ``savez`` reserves for its own arguments.
_SAVEZ_RESERVED = frozenset({"file", "allow_pickle"})

_UMASK = os.umask(0)
os.umask(_UMASK)

#: Temporary files being written by this process (removed if the process is terminated).
_PENDING_TEMPS: set[str] = set()


@dataclass(frozen=True)
class Job:
    """One independent unit of work.

    Attributes:
        key: unique name, used for the file names (``[A-Za-z0-9][A-Za-z0-9._-]*``, not ending in
            ``.error``).
        payload: the worker's input; picklable, and convertible by
            :func:`needlebot.config.to_plain` (dataclasses, dicts, lists, numbers, strings), whose
            :func:`needlebot.config.stable_hash` decides whether a stored result is still valid.
    """

    key: str
    payload: Any

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not _KEY_RE.match(self.key):
            raise ValueError(
                f"job key {self.key!r} must match [A-Za-z0-9][A-Za-z0-9._-]* (it names files)"
            )
        if self.key.endswith(".error"):
            raise ValueError(f"job key {self.key!r} must not end in '.error'")


class JobsFailed(RuntimeError):
    """Some jobs raised; every other job's result was written.

    Attributes:
        failures: job key -> one-line ``"Type: message"``, in job order.
        results: per job, in job order, its result dict or None if it failed.
    """

    def __init__(self, failures: dict[str, str], results: list[dict | None], runs_dir: Path):
        self.failures = failures
        self.results = results
        lines = [
            f"{len(failures)} of {len(results)} jobs failed "
            f"(tracebacks in {runs_dir}/<key>.error.json):"
        ]
        lines += [f"  {key}: {message}" for key, message in failures.items()]
        super().__init__("\n".join(lines))


# --------------------------------------------------------------------------------------------
# Seeds
# --------------------------------------------------------------------------------------------


def derive_seed(base_seed: int, *labels: str | int) -> int:
    """A deterministic seed in [0, 2**63) for the job named by ``labels`` under ``base_seed``.

    Uses numpy's ``SeedSequence`` over the base seed and a SHA-256 of the labels (never Python's
    salted ``hash``), so it is the same in every process and run; different labels (or label
    types: ``1`` vs ``"1"``) give independent seeds. For legacy 32-bit APIs use ``% 2**32``.
    """
    if isinstance(base_seed, bool) or not isinstance(base_seed, (int, np.integer)) or base_seed < 0:
        raise ValueError(f"base_seed must be a non-negative integer, got {base_seed!r}")
    parts = []
    for label in labels:
        if isinstance(label, str):
            parts.append("s" + label)
        elif isinstance(label, (int, np.integer)) and not isinstance(label, bool):
            parts.append("i" + str(int(label)))
        else:
            raise ValueError(f"seed labels must be str or int, got {label!r}")
    digest = hashlib.sha256("\x1f".join(parts).encode("utf-8")).digest()
    words = np.frombuffer(digest, dtype="<u4").tolist()
    state = np.random.SeedSequence([int(base_seed), len(labels), *words]).generate_state(
        1, dtype=np.uint64
    )
    return int(state[0]) >> 1


# --------------------------------------------------------------------------------------------
# Atomic writers
# --------------------------------------------------------------------------------------------


def _atomic_write(path: Path, write: Callable[[Any], None], mode: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    _PENDING_TEMPS.add(tmp)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if "b" not in mode else {})) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    finally:
        _PENDING_TEMPS.discard(tmp)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically: readers see the old file or the new one."""
    _atomic_write(Path(path), lambda fh: fh.write(text), "w")


def jsonable(obj: Any) -> Any:
    """``to_plain(obj)`` with non-finite floats (NaN, +-inf) replaced by None."""
    return _finite(to_plain(obj))


def _finite(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return v


def atomic_write_json(path: str | Path, obj: Any, *, indent: int | None = 2) -> None:
    """Write ``obj`` as strict JSON atomically (NaN/inf -> null; numpy -> numbers/lists).

    Key order is kept, so equal inputs give byte-identical files.
    """
    text = json.dumps(jsonable(obj), indent=indent, allow_nan=False, ensure_ascii=False)
    atomic_write_text(path, text + "\n")


def atomic_savez(path: str | Path, **arrays: Any) -> None:
    """Write arrays as an (uncompressed) ``.npz`` atomically; object arrays are rejected."""
    converted = {}
    for name, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise ValueError(f"array {name!r} has dtype object; only numeric/string arrays")
        converted[name] = arr
    _atomic_write(Path(path), lambda fh: np.savez(fh, **converted), "wb")


# --------------------------------------------------------------------------------------------
# Result files
# --------------------------------------------------------------------------------------------


def result_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.json"


def arrays_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.npz"


def error_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.error.json"


def load_result(runs_dir: str | Path, key: str, config_hash: str | None = None) -> dict | None:
    """The stored result of job ``key`` (arrays under :data:`ARRAYS_KEY`), or None.

    None when there is no complete result file, it is unreadable, its arrays are missing, or
    (when ``config_hash`` is given) it was computed for another payload.
    """
    runs_dir = Path(runs_dir)
    try:
        record = json.loads(result_path(runs_dir, key).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not isinstance(record.get("result"), dict):
        return None
    if config_hash is not None and record.get("config_hash") != config_hash:
        return None
    result = dict(record["result"])
    names = record.get("arrays")
    if names:
        try:
            with np.load(arrays_path(runs_dir, key), allow_pickle=False) as npz:
                stored = {name: npz[name] for name in names}
        except (OSError, KeyError, ValueError):
            return None
        result[ARRAYS_KEY] = stored
    return result


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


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
            atomic_savez(arrays_path(runs_dir, job.key), **arrays)
        else:
            _unlink(arrays_path(runs_dir, job.key))
        record = {
            "key": job.key,
            "config_hash": config_hash,
            "config": to_plain(job.payload),
            "elapsed_s": time.perf_counter() - start,
            "arrays": names,
            "result": result,
        }
        atomic_write_json(result_path(runs_dir, job.key), record)
        _unlink(error_path(runs_dir, job.key))
        return "ok", None
    except Exception as exc:  # noqa: BLE001 — a failing job must not lose the others
        _record_failure(runs_dir, job.key, config_hash, exc, time.perf_counter() - start)
        return "error", _one_line(exc)


def _record_failure(
    runs_dir: Path, key: str, config_hash: str, exc: BaseException, elapsed_s: float = 0.0
) -> None:
    """Replace any stale result of ``key`` by ``<key>.error.json``."""
    _unlink(result_path(runs_dir, key))
    _unlink(arrays_path(runs_dir, key))
    atomic_write_json(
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


def _terminate_handler(signum: int, frame: Any) -> None:
    for tmp in list(_PENDING_TEMPS):
        try:
            os.unlink(tmp)
        except OSError:
            pass
    os._exit(128 + signum)


def _init_child() -> None:
    # Ctrl-C reaches the whole process group: only the parent reacts (it terminates us), so
    # that no half-run job is reported as failed. On SIGTERM, remove our temporary files.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminate_handler)


def _mp_context() -> multiprocessing.context.BaseContext:
    # fork is unsafe once MuJoCo/OpenGL or threads exist in the parent; forkserver forks from a
    # clean server process (fast), spawn is the portable fallback.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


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
        resume: skip jobs whose result file exists for the same payload hash.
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
    for job in jobs:
        if not isinstance(job, Job):
            raise ValueError(f"jobs must be Job instances, got {type(job).__name__}")
    seen: set[str] = set()
    duplicates = sorted({j.key for j in jobs if j.key in seen or seen.add(j.key)})
    if duplicates:
        raise ValueError(f"duplicate job keys: {', '.join(duplicates)}")
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 0:
        raise ValueError(f"n_jobs must be an integer >= 0 (0 = all CPUs), got {n_jobs!r}")
    if n_jobs == 0:
        n_jobs = os.cpu_count() or 1

    runs_dir = Path(out_dir) / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    hashes = {}
    for job in jobs:
        try:
            hashes[job.key] = stable_hash(job.payload)
        except TypeError as exc:
            raise ValueError(f"job {job.key!r}: payload must be plain config data: {exc}") from exc

    todo = [j for j in jobs if not (resume and load_result(runs_dir, j.key, hashes[j.key]))]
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

    results: list[dict | None] = []
    for job in jobs:
        if job.key in failures:
            results.append(None)
            continue
        loaded = load_result(runs_dir, job.key, hashes[job.key])
        if loaded is None:  # written moments ago: only an outside deletion gets here
            failures[job.key] = "result file missing after the job completed"
        results.append(loaded)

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


def _run_pool(
    todo: list[Job],
    worker: Callable[[Job], dict],
    runs_dir: Path,
    hashes: dict[str, str],
    n_workers: int,
    failures: dict[str, str],
    bar: Any,
) -> None:
    try:
        pickle.dumps(worker)
    except Exception as exc:
        raise ValueError(
            f"worker {worker!r} cannot be pickled for the worker processes; make it a "
            f"module-level function ({exc})"
        ) from exc
    executor = ProcessPoolExecutor(
        max_workers=n_workers, mp_context=_mp_context(), initializer=_init_child
    )
    futures: dict[Future, Job] = {}
    try:
        for job in todo:
            futures[executor.submit(_execute, worker, job, runs_dir, hashes[job.key])] = job
        for future in as_completed(futures):
            job = futures[future]
            try:
                status, message = future.result()
            except BrokenProcessPool as exc:
                # a worker process died (segfault, out of memory, killed): not a Python error
                status, message = "error", f"worker process died abruptly ({exc})"
                _record_failure(runs_dir, job.key, hashes[job.key], exc)
            except Exception as exc:  # noqa: BLE001 — e.g. the payload could not be pickled
                status, message = "error", _one_line(exc)
                _record_failure(runs_dir, job.key, hashes[job.key], exc)
            if status == "error":
                failures[job.key] = message or ""
            bar.update(1)
    except BaseException:
        _terminate_workers(executor)
        raise
    executor.shutdown(wait=True)


def _terminate_workers(executor: ProcessPoolExecutor) -> None:
    """Stop the pool now: cancel queued jobs, SIGTERM running workers, wait for them."""
    # ProcessPoolExecutor has no public way to stop running calls before Python 3.14. Queued
    # futures are cancelled by shutdown() (cancelling them here instead trips a CPython 3.11
    # bug: the manager thread later sets an exception on the cancelled futures).
    processes = list((getattr(executor, "_processes", None) or {}).values())
    manager = getattr(executor, "_executor_manager_thread", None)
    executor.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + _TERMINATE_WAIT_S
    for proc in processes:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
    if manager is not None:
        manager.join(max(0.0, deadline - time.monotonic()))
