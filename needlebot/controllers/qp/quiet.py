"""Silence a C library's own ``printf`` for the duration of one call.

OSQP 1.x prints "Polishing not needed - no active set detected at optimal point" from C on
every polished solve whose optimum has no active constraint, whatever its ``verbose`` setting
(the print is not guarded by it), so that setting cannot switch it off. The back ends that call
OSQP wrap the solve in :func:`c_stdout_silenced`.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

_LIBC = ctypes.CDLL(None)
_DEVNULL_FD: int | None = None


@contextlib.contextmanager
def c_stdout_silenced() -> Iterator[None]:
    """Point file descriptor 1 at ``os.devnull`` while the block runs (C's buffered output is
    flushed before the descriptor is restored, so nothing leaks out later)."""
    global _DEVNULL_FD
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no real stdout: nothing to protect
        yield
        return
    if _DEVNULL_FD is None:
        _DEVNULL_FD = os.open(os.devnull, os.O_WRONLY)
    os.dup2(_DEVNULL_FD, 1)
    try:
        yield
    finally:
        _LIBC.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
