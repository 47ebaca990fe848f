"""A job's computation and its files: what a worker returns (:func:`compute`, run wherever the
executor puts it) and how the runner's side writes and reads it back.

Each job's result is ``runs/<key>.json``::

    {"key": ..., "config_hash": stable_hash(key data), "code": code fingerprint,
     "config": key data, "elapsed_s": wall time of the worker call (s),
     "arrays": [names] | null, "result": {...}}

with the arrays the worker returned under :data:`ARRAYS_KEY` in ``<key>.npz`` (written first:
the ``.json`` marks a complete result). ``code`` is the
:func:`~needlebot.core.fingerprint.code_fingerprint` of the process that wrote the record (its
workers run the same code, see :mod:`.cluster`): a result of other code is not reused
(:func:`stored_state`). A failed job leaves ``<key>.error.json`` instead. Only the process that
runs the jobs writes these files, once per job, each through :mod:`~needlebot.core.atomic`: a
worker that dies mid-job (and whose job is run again elsewhere) never leaves a file behind.
"""

from __future__ import annotations

import contextlib
import enum
import json
import sys
import time
import traceback
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core import atomic
from needlebot.core.config import to_plain
from needlebot.core.fingerprint import code_fingerprint
from needlebot.core.outputs import disk_full

#: Reserved result key: a mapping name -> array saved as ``<key>.npz`` rather than in the JSON.
ARRAYS_KEY = "arrays"
#: Longest one-line error message kept (characters).
_MAX_MESSAGE = 300
#: Array names numpy's ``savez`` reserves for its own arguments.
_SAVEZ_RESERVED = frozenset({"file", "allow_pickle"})


@dataclass(frozen=True)
class Failure:
    """A job's exception, as text (an exception object may not survive pickling).

    Attributes:
        type: the exception's class name.
        message: its full message.
        traceback: the formatted traceback.
        one_line: ``"Type: first line"``, at most ``_MAX_MESSAGE`` characters.
    """

    type: str
    message: str
    traceback: str
    one_line: str

    @classmethod
    def of(cls, exc: BaseException) -> Failure:
        return cls(
            type(exc).__name__, str(exc), "".join(traceback.format_exception(exc)), one_line(exc)
        )


@dataclass(frozen=True)
class Outcome:
    """What a worker sends back for one job: its result (arrays apart) or its failure.

    Attributes:
        key: the job's key.
        result: the worker's dict without :data:`ARRAYS_KEY`, or None when it failed.
        arrays: name -> array, or None.
        elapsed_s: wall time of the worker call (s).
        failure: why it failed, or None.
    """

    key: str
    result: dict[str, Any] | None
    arrays: dict[str, np.ndarray] | None
    elapsed_s: float
    failure: Failure | None = None


def one_line(exc: BaseException) -> str:
    """``"Type: first line of the message"``, shortened to ``_MAX_MESSAGE`` characters."""
    text = str(exc).strip().splitlines()
    message = f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
    return message if len(message) <= _MAX_MESSAGE else message[: _MAX_MESSAGE - 3] + "..."


def compute(worker: Callable[[Any], Mapping[str, Any]], job: Any) -> Outcome:
    """Run ``worker(job)`` and check its dict (the worker side: writes nothing). A Python
    exception becomes the outcome's failure; an interrupt propagates."""
    start = time.perf_counter()
    try:
        result = worker(job)
        if not isinstance(result, Mapping):
            raise TypeError(f"worker returned {type(result).__name__}, expected a dict")
        result = dict(result)
        arrays = result.pop(ARRAYS_KEY, None)
        if arrays is not None:
            if not isinstance(arrays, Mapping):
                raise TypeError(f"result[{ARRAYS_KEY!r}] must be a dict of name -> array")
            bad = [n for n in arrays if not isinstance(n, str) or n in _SAVEZ_RESERVED]
            if bad:
                raise ValueError(f"invalid array names {bad!r}")
            arrays = {name: np.asarray(value) for name, value in arrays.items()}
        return Outcome(job.key, result, arrays, time.perf_counter() - start)
    except OSError as exc:
        if disk_full(exc):  # not the job's failure: the whole run stops, a rerun resumes
            raise
        return Outcome(job.key, None, None, time.perf_counter() - start, Failure.of(exc))
    except Exception as exc:  # noqa: BLE001 — a failing job must not lose the others
        return Outcome(job.key, None, None, time.perf_counter() - start, Failure.of(exc))


def result_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.json"


def arrays_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.npz"


def error_path(runs_dir: Path, key: str) -> Path:
    return Path(runs_dir) / f"{key}.error.json"


def _unlink(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        path.unlink()


def store(runs_dir: Path, outcome: Outcome, config_hash: str, key_data: Any) -> str | None:
    """Write a job's files from its outcome (the runner's side); its one-line failure or None.
    A result that cannot be written (say, an object array) is recorded as the job's failure.
    The record carries this process's code fingerprint."""
    if outcome.failure is not None:
        record_failure(runs_dir, outcome.key, config_hash, outcome.failure, outcome.elapsed_s)
        return outcome.failure.one_line
    key = outcome.key
    try:
        if outcome.arrays is not None:
            atomic.savez(arrays_path(runs_dir, key), **outcome.arrays)
        else:
            _unlink(arrays_path(runs_dir, key))
        record = {
            "key": key,
            "config_hash": config_hash,
            "code": code_fingerprint(),
            "config": to_plain(key_data),
            "elapsed_s": outcome.elapsed_s,
            "arrays": None if outcome.arrays is None else list(outcome.arrays),
            "result": outcome.result,
        }
        atomic.write_json(result_path(runs_dir, key), record)
    except OSError as exc:
        if disk_full(exc):  # not the job's failure: the whole run stops, a rerun resumes
            raise
        failure = Failure.of(exc)
        record_failure(runs_dir, key, config_hash, failure, outcome.elapsed_s)
        return failure.one_line
    except Exception as exc:  # noqa: BLE001 — e.g. a result JSON cannot hold
        failure = Failure.of(exc)
        record_failure(runs_dir, key, config_hash, failure, outcome.elapsed_s)
        return failure.one_line
    _unlink(error_path(runs_dir, key))
    return None


def record_failure(
    runs_dir: Path, key: str, config_hash: str, failure: Failure, elapsed_s: float = 0.0
) -> None:
    """Replace any stale result of ``key`` by ``<key>.error.json``."""
    _unlink(result_path(runs_dir, key))
    _unlink(arrays_path(runs_dir, key))
    atomic.write_json(
        error_path(runs_dir, key),
        {
            "key": key,
            "config_hash": config_hash,
            "code": code_fingerprint(),
            "type": failure.type,
            "message": failure.message,
            "traceback": failure.traceback,
            "elapsed_s": elapsed_s,
        },
    )


def _warn(path: Path, exc: BaseException) -> None:
    print(
        f"warning: cannot read {path} ({type(exc).__name__}: {exc}); computing it again",
        file=sys.stderr,
    )


class Stored(enum.Enum):
    """What a job's stored files hold for the job as it is now (:func:`stored_state`)."""

    #: a complete result of the same key data, computed by this code: reusable.
    REUSABLE = "reusable"
    #: a complete result of the same key data, computed by other code (or by a needlebot that
    #: did not record its code): to be computed again.
    OTHER_CODE = "other code"
    #: nothing usable: no file, a damaged one, or a result of other key data.
    ABSENT = "absent"


def _read_record(runs_dir: Path, key: str, warn: bool) -> dict | None:
    """The parsed ``<key>.json`` when it holds a result record, else None."""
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
    return record


def _read_arrays(
    runs_dir: Path, key: str, names: list[str], warn: bool, keep: bool
) -> dict[str, np.ndarray] | None:
    """The arrays ``names`` of ``<key>.npz`` (each read, so a damaged file shows; an empty dict
    unless ``keep``), or None when the file is missing or damaged."""
    npz_path = arrays_path(runs_dir, key)
    try:
        with np.load(npz_path, allow_pickle=False) as npz:
            stored = {}
            for name in names:
                array = npz[name]
                if keep:
                    stored[name] = array
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        if warn:
            _warn(npz_path, exc)
        return None
    return stored


def load_arrays(runs_dir: str | Path, key: str) -> dict[str, np.ndarray]:
    """The arrays stored with job ``key``'s result (name -> array; empty when it has none).

    Raises:
        OSError, ValueError, KeyError, zipfile.BadZipFile: the files are missing or damaged.
    """
    runs_dir = Path(runs_dir)
    record = json.loads(result_path(runs_dir, key).read_text(encoding="utf-8"))
    names = record.get("arrays") or []
    if not names:
        return {}
    with np.load(arrays_path(runs_dir, key), allow_pickle=False) as npz:
        return {name: npz[name] for name in names}


def stored_state(runs_dir: str | Path, key: str, config_hash: str) -> Stored:
    """Whether job ``key``'s stored result can be reused for key data hashing to
    ``config_hash`` by this code (a damaged file is named in a warning, and is ABSENT)."""
    runs_dir = Path(runs_dir)
    record = _read_record(runs_dir, key, True)
    if record is None or record.get("config_hash") != config_hash:
        return Stored.ABSENT
    if record.get("code") != code_fingerprint():
        return Stored.OTHER_CODE
    names = record.get("arrays")
    if names and _read_arrays(runs_dir, key, names, True, keep=False) is None:
        return Stored.ABSENT
    return Stored.REUSABLE


def load_result(
    runs_dir: str | Path,
    key: str,
    config_hash: str | None = None,
    *,
    warn: bool = False,
    arrays: bool = True,
) -> dict | None:
    """The stored result of job ``key`` (its arrays under :data:`ARRAYS_KEY` when ``arrays``),
    or None.

    None when there is no complete result file, it is unreadable (``warn``: a warning names the
    damaged file), its arrays are missing, or (when ``config_hash`` is given) it was computed
    for another payload. Without ``arrays`` the arrays are still read (and checked) one at a
    time, but not kept: memory for one job's result, not its logs.
    """
    runs_dir = Path(runs_dir)
    record = _read_record(runs_dir, key, warn)
    if record is None:
        return None
    if config_hash is not None and record.get("config_hash") != config_hash:
        return None
    result = dict(record["result"])
    names = record.get("arrays")
    if names:
        stored = _read_arrays(runs_dir, key, names, warn, keep=arrays)
        if stored is None:
            return None
        if arrays:
            result[ARRAYS_KEY] = stored
    return result
