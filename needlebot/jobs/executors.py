"""Where a runner's jobs compute: inline, in the one local process pool, or on a Dask cluster.

An executor runs ``fn(*args)`` for each of a list of calls and yields each call's index with its
value or its error, in the order they complete. It only computes: the runner writes the files
(so whichever executor ran a job, its files are written once, by the runner's process).

``cluster`` (the ``--cluster`` option) names where: None (the local pool of ``n_workers``
processes), ``"local"`` or ``"local:N"`` (a Dask LocalCluster of N single-threaded worker
processes, default ``n_workers``), or a scheduler address such as ``tcp://host:8786`` (an
existing Dask cluster, see :mod:`.cluster`).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from needlebot.core.errors import UserError
from needlebot.jobs.pool import WorkerPool, single_threaded_blas

#: One completed call: (its index in the calls, its value, None) or (index, None, the error).
Completion = tuple[int, Any, BaseException | None]
#: Most local Dask workers ``local:N`` may ask for.
MAX_LOCAL_WORKERS = 256
_ADDRESS = re.compile(r"[a-z][a-z0-9+.-]*://\S+\Z")
_LOCAL = re.compile(r"local(?::(\d+))?\Z")


class Executor(Protocol):
    """What the runner needs of an executor (a context manager)."""

    #: How the runs are spread, for the summary line (e.g. ``"2 local processes"``).
    label: str

    @property
    def n_workers(self) -> int:
        """Calls that can run at once (processes, or the cluster's worker threads)."""
        ...

    def run(
        self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], names: Sequence[str]
    ) -> Iterator[Completion]:
        """``fn(*calls[i])`` for every i, as each completes (``names``: one per call)."""
        ...

    def status(self) -> str:
        """A few words on the executor now, for the progress bar (e.g. ``"2 workers"``)."""
        ...

    def __enter__(self) -> Executor: ...

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None: ...


class InlineExecutor:
    """Every call in this process, one after the other (its BLAS on one thread meanwhile, as
    in the pool's workers)."""

    label = "this process"
    n_workers = 1

    def run(
        self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], names: Sequence[str]
    ) -> Iterator[Completion]:
        limiter = single_threaded_blas()
        try:
            for i, args in enumerate(calls):
                yield i, fn(*args), None
        finally:
            limiter.restore_original_limits()

    def status(self) -> str:
        return "inline"

    def __enter__(self) -> InlineExecutor:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        pass


class PoolExecutor:
    """The one local process pool (:class:`~needlebot.jobs.pool.WorkerPool`)."""

    def __init__(self, n_workers: int) -> None:
        self._n = n_workers
        self._pool: WorkerPool | None = None
        self.label = f"{n_workers} local processes"

    @property
    def n_workers(self) -> int:
        return self._n

    def run(
        self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], names: Sequence[str]
    ) -> Iterator[Completion]:
        assert self._pool is not None, "use the executor as a context manager"
        futures: dict[Future, int] = {self._pool.submit(fn, *a): i for i, a in enumerate(calls)}
        for future in as_completed(futures):
            i = futures.pop(future)  # a done future holds its value: dropped once handed on
            try:
                yield i, future.result(), None
            except BrokenProcessPool as exc:
                # a worker process died (segfault, out of memory, killed): not a Python error
                yield i, None, RuntimeError(f"worker process died abruptly ({exc})")
            except Exception as exc:  # noqa: BLE001 — e.g. the payload could not be pickled
                yield i, None, exc

    def status(self) -> str:
        return f"{self._n} processes"

    def __enter__(self) -> PoolExecutor:
        self._pool = WorkerPool(self._n).__enter__()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if self._pool is not None:
            self._pool.__exit__(exc_type, exc, tb)
            self._pool = None


def check_cluster(cluster: str | None) -> None:
    """Refuse a ``--cluster`` value that is neither ``local[:N]`` nor a scheduler address."""
    if cluster is None or _ADDRESS.match(cluster):
        return
    m = _LOCAL.match(cluster)
    if m is None:
        raise UserError(
            f"--cluster {cluster!r} is neither a scheduler address (e.g. tcp://host:8786) "
            "nor local[:N]"
        )
    if m.group(1) is not None and not 1 <= int(m.group(1)) <= MAX_LOCAL_WORKERS:
        raise UserError(
            f"--cluster {cluster}: N = {m.group(1)} local workers must be in 1..{MAX_LOCAL_WORKERS}"
        )


def open_executor(n_workers: int, n_calls: int, cluster: str | None) -> Executor:
    """The executor for ``n_calls`` calls: Dask when ``cluster`` is given, else the local pool
    of ``n_workers`` processes (at most one per call), else inline (one worker or one call).
    Use it as a context manager."""
    check_cluster(cluster)
    if cluster is not None:
        from needlebot.jobs.cluster import DaskExecutor

        m = _LOCAL.match(cluster)
        if m is not None:
            return DaskExecutor(None, int(m.group(1) or n_workers))
        return DaskExecutor(cluster, None)
    if n_workers <= 1 or n_calls <= 1:
        return InlineExecutor()
    return PoolExecutor(min(n_workers, n_calls))
