"""The one atomic writer: every file needlebot writes goes through :func:`atomic_path`.

A file is written to a temporary sibling (same folder, same suffix, so libraries that pick a
format from the name still work) and moved over the target with ``os.replace``: readers see the
old file or the complete new one, never a truncated one, and a killed process leaves at most a
hidden ``.NAME.PID.*.tmpSUFFIX`` file, which :func:`remove_stale_temps` clears once its writer
(process PID) is gone: two processes may share a folder (tuning workers on one study).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from needlebot.core.config import to_plain

_UMASK = os.umask(0)
os.umask(_UMASK)

#: Temporary files of writes under way in this process (removed on interrupt).
PENDING_TEMPS: set[str] = set()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on a clean exit it replaces ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp" + path.suffix
    )
    os.close(fd)
    PENDING_TEMPS.add(tmp)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        PENDING_TEMPS.discard(tmp)


def _write(path: str | os.PathLike[str], write: Callable[[IO[Any]], object], mode: str) -> Path:
    target = Path(path)
    with atomic_path(target) as tmp:
        kwargs: dict[str, Any] = {} if "b" in mode else {"encoding": "utf-8"}
        with open(tmp, mode, **kwargs) as fh:
            write(fh)
    return target


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return _write(path, lambda fh: fh.write(text), "w")


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return _write(path, lambda fh: fh.write(data), "wb")


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON data: :func:`~needlebot.core.config.to_plain` (dataclasses, numpy,
    paths, enums to plain values) with non-finite floats as None."""
    return _finite(to_plain(obj))


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int | None = 2) -> Path:
    """Write ``obj`` as strict JSON atomically (see :func:`jsonable`); key order is kept, so
    equal inputs give byte-identical files."""
    text = json.dumps(jsonable(obj), indent=indent, allow_nan=False, ensure_ascii=False)
    return write_text(path, text + "\n")


def savez(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """Write numeric arrays as an uncompressed ``.npz`` atomically; object arrays are refused."""
    converted: dict[str, Any] = {}
    for name, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"array {name!r} has dtype object; only numeric or string arrays")
        converted[name] = arr
    return _write(path, lambda fh: np.savez(fh, **converted), "wb")


#: The writer's process id in a temporary file's name: ``.NAME.PID.RANDOM.tmpSUFFIX``.
_TEMP_PID = re.compile(r"\.(\d+)\.[A-Za-z0-9_]+\.tmp[^/]*$")
#: A temporary file older than this (s) is stale whoever wrote it (a reused process id).
STALE_TEMP_AGE_S = 3600.0


def _writer_alive(name: str) -> bool:
    """Whether the process that is writing temporary file ``name`` still runs."""
    m = _TEMP_PID.search(name)
    if m is None:
        return False  # a name without a writer: from an older version, stale
    pid = int(m.group(1))
    if pid == os.getpid():
        return False  # this process writes nothing before it clears its folders
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # alive, another user's
    return True


def remove_stale_temps(folder: str | os.PathLike[str]) -> int:
    """Delete leftover temporary files of interrupted writes under ``folder``; their count.
    A temporary file whose writer still runs (another process writing into the same folder)
    is kept unless older than ``STALE_TEMP_AGE_S``."""
    n = 0
    now = time.time()
    for p in Path(folder).rglob(".*.tmp*"):
        if not (p.is_file() and p.name.count(".tmp")):
            continue
        with contextlib.suppress(FileNotFoundError):
            if _writer_alive(p.name) and now - p.stat().st_mtime < STALE_TEMP_AGE_S:
                continue
            p.unlink()
            n += 1
    return n


def remove_pending_temps() -> None:
    """Delete this process's temporary files of writes still under way (signal handlers)."""
    for tmp in list(PENDING_TEMPS):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    PENDING_TEMPS.clear()


__all__ = [
    "atomic_path",
    "jsonable",
    "remove_pending_temps",
    "remove_stale_temps",
    "savez",
    "write_bytes",
    "write_json",
    "write_text",
]
