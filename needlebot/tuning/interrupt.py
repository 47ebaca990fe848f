"""Ctrl-C and SIGTERM during a tune, taken at a safe point.

A KeyboardInterrupt raised wherever the signal lands can land inside Optuna's own bookkeeping of
a trial, where it is lost or masked by another error (an ``UnboundLocalError`` in
``optuna.study._optimize._run_trial``). While :func:`deferred_interrupts` is active in the main
thread, SIGINT and SIGTERM only record the request; :func:`checkpoint`, called between trials
and between a trial's cases, raises the KeyboardInterrupt there.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_REQUESTED = threading.Event()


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


def checkpoint() -> None:
    """Raise KeyboardInterrupt if an interrupt was requested.

    Raises:
        KeyboardInterrupt: SIGINT or SIGTERM came since :func:`deferred_interrupts` began.
    """
    if _REQUESTED.is_set():
        raise KeyboardInterrupt
