"""The one process pool: worker processes that die with their parent.

Each worker imports the parent's plug-ins (:mod:`needlebot.core.plugins`), ignores Ctrl-C (the
parent reacts and stops the pool), removes its temporary files on SIGTERM, sets
``PR_SET_PDEATHSIG`` (Linux) and watches the parent's pid, so a killed parent leaves no worker
running or writing.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from needlebot.core import atomic, plugins

#: Seconds to wait for terminated worker processes after an interrupt.
_TERMINATE_WAIT_S = 5.0
#: Seconds between a worker's checks that its parent is still alive.
_PARENT_WATCH_S = 1.0
#: Linux prctl option: the signal a process gets when its parent dies.
_PR_SET_PDEATHSIG = 1


def _terminate_handler(signum: int, frame: Any) -> None:
    atomic.remove_pending_temps()
    os._exit(128 + signum)


def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(_PARENT_WATCH_S)
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            atomic.remove_pending_temps()
            os._exit(128 + signal.SIGTERM)
        except PermissionError:  # a pid reused by another user's process: the parent is gone
            atomic.remove_pending_temps()
            os._exit(128 + signal.SIGTERM)


def _set_parent_death_signal() -> None:
    """Ask Linux to send SIGTERM when the process that forked us dies (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def single_threaded_blas() -> Any:
    """Limit this process's BLAS (numpy's and scipy's OpenBLAS) to one thread; returns the
    limiter (its ``restore_original_limits()`` undoes it). N workers on N cores each spawning
    BLAS threads for their small matrices mostly wait on each other; the results are the same
    (one thread or several: the same bytes, checked on the shipped experiments)."""
    # scipy ships its own OpenBLAS, loaded with scipy.linalg: a limit set before that would not
    # reach it (the MPC's set-up, in scipy, then ran two spinning threads per worker)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def _init_child(
    parent_pid: int,
    plugin_names: Sequence[str] = (),
    initializer: Callable[..., Any] | None = None,
    initargs: tuple = (),
) -> None:
    # Ctrl-C reaches the whole process group: only the parent reacts (it terminates us), so
    # that no half-run job is reported as failed. On SIGTERM, remove our temporary files.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminate_handler)
    # With forkserver our OS parent is the fork server, which exits with the main process;
    # the watch thread covers the main process itself.
    _set_parent_death_signal()
    single_threaded_blas()
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    # the parent's plug-ins register controllers the jobs may name
    plugins.load_plugins(plugin_names)
    if initializer is not None:
        initializer(*initargs)


def _mp_context() -> multiprocessing.context.BaseContext:
    # fork is unsafe once MuJoCo/OpenGL or threads exist in the parent; forkserver forks from a
    # clean server process (fast), spawn is the portable fallback.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def shared_context() -> multiprocessing.context.BaseContext:
    """The context :class:`WorkerPool` starts its workers with: make the ``Value`` and
    ``Queue`` objects passed in its ``initargs`` from it."""
    return _mp_context()


class WorkerPool:
    """The one process pool: :class:`ProcessPoolExecutor` with workers that die with their
    parent, and a stop that ends running work at once (on Ctrl-C or SIGTERM).

    Use as a context manager; ``submit`` as the executor's. ``initializer(*initargs)`` runs in
    each worker after its own set-up; objects shared with the workers (a ``Value``, a
    ``Queue``) go through ``initargs`` and are made from :func:`shared_context`.
    """

    def __init__(
        self,
        n_workers: int,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
    ) -> None:
        self._before = set(multiprocessing.active_children())
        self._executor = ProcessPoolExecutor(
            max_workers=n_workers,
            mp_context=_mp_context(),
            initializer=_init_child,
            initargs=(os.getpid(), plugins.loaded(), initializer, initargs),
        )

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        return self._executor.submit(fn, *args)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self._executor.shutdown(wait=True)
        else:
            self.stop()

    def stop(self) -> None:
        """Cancel queued work, SIGTERM the running workers, wait for them (then SIGKILL)."""
        workers = [p for p in multiprocessing.active_children() if p not in self._before]
        self._executor.shutdown(wait=False, cancel_futures=True)
        for proc in workers:
            if proc.is_alive():
                proc.terminate()
        deadline = time.monotonic() + _TERMINATE_WAIT_S
        for proc in workers:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()


def check_picklable(fn: Callable[..., Any]) -> None:
    try:
        pickle.dumps(fn)
    except Exception as exc:
        raise ValueError(
            f"worker {fn!r} cannot be pickled for the worker processes; make it a "
            f"module-level function ({exc})"
        ) from exc


def pool_map(fn: Callable[[Any], Any], items: Sequence[Any], n_workers: int = 1) -> list[Any]:
    """``[fn(x) for x in items]`` in the worker pool (inline for one worker or one item)."""
    items = list(items)
    if n_workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    check_picklable(fn)
    with WorkerPool(min(n_workers, len(items))) as pool:
        futures = [pool.submit(fn, x) for x in items]
        return [f.result() for f in futures]
