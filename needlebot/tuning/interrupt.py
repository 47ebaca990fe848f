"""Ctrl-C and SIGTERM during a tune, taken at a safe point.

A KeyboardInterrupt raised wherever the signal lands can land inside Optuna's own bookkeeping of
a trial, where it is lost or masked by another error (an ``UnboundLocalError`` in
``optuna.study._optimize._run_trial``). While :func:`deferred_interrupts` is active in the main
thread, SIGINT and SIGTERM only record the request; :func:`checkpoint`, called between trials
and between a trial's cases, raises the KeyboardInterrupt there. A trial running on a Dask worker
(no signal reaches it) is stopped the same way through :func:`stop_when`.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

_REQUESTED = threading.Event()
#: Per thread: a predicate that also requests an interrupt (see :func:`stop_when`).
_LOCAL = threading.local()


@contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM set the request that :func:`checkpoint` raises
    (outside the main thread, where handlers cannot be set, nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def request(signum: int, frame: Any) -> None:
        _REQUESTED.set()

    _REQUESTED.clear()
    previous = {sig: signal.signal(sig, request) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
        checkpoint()  # a request that came after the last checkpoint
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _REQUESTED.clear()


@contextmanager
def stop_when(requested: Callable[[], bool]) -> Iterator[None]:
    """Within the block, :func:`checkpoint` in this thread also raises once ``requested()``
    is true (e.g. a Dask worker's trial asking whether the run was interrupted)."""
    previous = getattr(_LOCAL, "requested", None)
    _LOCAL.requested = requested
    try:
        yield
    finally:
        _LOCAL.requested = previous


def checkpoint() -> None:
    """Raise KeyboardInterrupt if an interrupt was requested.

    Raises:
        KeyboardInterrupt: SIGINT or SIGTERM came since :func:`deferred_interrupts` began, or
            the predicate of an enclosing :func:`stop_when` is true.
    """
    requested = getattr(_LOCAL, "requested", None)
    if _REQUESTED.is_set() or (requested is not None and requested()):
        raise KeyboardInterrupt
