"""Jobs on a Dask distributed cluster: an existing one (``tcp://host:8786``) or a LocalCluster.

Every worker must run the same needlebot and the same numerical libraries as this process (a
case's result depends on them): on connecting, each worker's
:func:`~needlebot.core.fingerprint.code_fingerprint` is compared with ours and a worker that
differs, or cannot import needlebot, is refused with a one-line error. Each call is a separate
task with a unique key (never deduplicated, never cached by the scheduler); a worker that dies
mid-task has its task run again on another worker by the scheduler (up to its
``allowed-failures``, then the job fails with ``KilledWorker``). Results come back to this
process, which writes the files. This process's plug-ins (:mod:`needlebot.core.plugins`) are
imported on every worker, a file plug-in from its source sent along (a remote worker need not
have the file); a module plug-in must be installed there.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from needlebot.core.errors import RunError, UserError
from needlebot.core.fingerprint import LIBRARIES, code_fingerprint

#: One completed call, as :data:`needlebot.jobs.executors.Completion`.
Completion = tuple[int, Any, BaseException | None]
#: Seconds to wait for the scheduler to answer, and for a first worker to join it.
CONNECT_TIMEOUT_S = 20.0
WORKER_WAIT_S = 60.0


def _blas_plugin() -> Any:
    """A worker plugin limiting each worker's BLAS to one thread (the nanny's environment
    already asks for it; a worker started without a nanny gets it from here)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class SingleThreadedBLAS(WorkerPlugin):
        def setup(self, worker: Any) -> None:
            from needlebot.jobs.pool import single_threaded_blas

            self._limiter = single_threaded_blas()

    return SingleThreadedBLAS()


def _sigint_plugin() -> Any:
    """A worker plugin making a LocalCluster's worker processes ignore SIGINT: a Ctrl-C in the
    terminal reaches the whole process group, and this process stops the work."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreSigint(WorkerPlugin):
        def setup(self, worker: Any) -> None:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreSigint()


def _plugin_importer(names: Sequence[str]) -> Any:
    """A worker plugin importing the plug-ins ``names`` (as :func:`needlebot.core.plugins.loaded`
    gives them) on every worker, now and on any that joins later."""
    from distributed.diagnostics.plugin import WorkerPlugin

    from needlebot.core import plugins

    sources = [(name, Path(name).read_text() if plugins.is_path(name) else None) for name in names]

    class NeedlebotPlugins(WorkerPlugin):
        def setup(self, worker: Any) -> None:
            from needlebot.core import plugins

            folder = Path(worker.local_directory) / "needlebot-plugins"
            for name, source in sources:
                if source is None:
                    plugins.load_plugin(name)
                    continue
                folder.mkdir(exist_ok=True)
                path = folder / Path(name).name
                path.write_text(source)
                plugins.load_plugin(str(path))

    return NeedlebotPlugins()


class DaskExecutor:
    """Calls as Dask tasks on an existing scheduler (``address``) or on a LocalCluster of
    ``n_local`` single-threaded worker processes (``address`` None)."""

    def __init__(self, address: str | None, n_local: int | None) -> None:
        self._address = address
        self._n_local = n_local
        self._client: Any = None
        self._cluster: Any = None
        self._pending: dict[str, Any] = {}
        self.label = f"Dask at {address}" if address else f"a Dask LocalCluster of {n_local}"

    def __enter__(self) -> DaskExecutor:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - a dependency of the package
            raise UserError(f"--cluster needs the 'distributed' package ({exc})") from None
        try:
            if self._address is None:
                self._cluster = LocalCluster(
                    n_workers=self._n_local,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    # its HTTP routes (health, metrics) on any free port: not 8787, where
                    # another cluster's would make it warn
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                )
                self._client = Client(self._cluster)
            else:
                self._client = Client(self._address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            self.__exit__(None, None, None)
            raise UserError(
                f"--cluster {self._address or 'local'}: cannot reach the Dask scheduler "
                f"({type(exc).__name__}: {exc})"
            ) from None
        try:
            self._client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            self.__exit__(None, None, None)
            raise RunError(
                f"--cluster {self._address}: no Dask worker joined within {WORKER_WAIT_S:g} s "
                "(start some with `dask worker ADDRESS --nthreads 1`)"
            ) from None
        try:
            self._check_workers()
            self._client.register_plugin(_blas_plugin(), name="needlebot-blas")
            if self._cluster is not None:
                self._client.register_plugin(_sigint_plugin(), name="needlebot-sigint")
            self._import_plugins()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def _check_workers(self) -> None:
        ours = code_fingerprint()
        theirs = self._client.run(code_fingerprint, on_error="return")
        for worker, value in theirs.items():
            if isinstance(value, BaseException):
                raise UserError(
                    f"Dask worker {worker} cannot run needlebot ({type(value).__name__}: "
                    f"{value}); install this needlebot on every worker"
                )
            if value != ours:
                raise UserError(
                    f"Dask worker {worker} runs another needlebot or other numerical "
                    f"libraries than this machine ({', '.join(LIBRARIES)}): its results "
                    "would differ; install the same versions on every worker"
                )

    def _import_plugins(self) -> None:
        from needlebot.core import plugins

        names = plugins.loaded()
        if not names:
            return
        try:
            self._client.register_plugin(_plugin_importer(names), name="needlebot-plugins")
        except Exception as exc:  # noqa: BLE001 - the worker's error, in one line
            raise UserError(
                f"a Dask worker could not import the plug-ins {', '.join(names)} "
                f"({type(exc).__name__}: {exc}); a module plug-in must be installed on every "
                "worker"
            ) from None

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if self._client is not None:
            if self._pending:  # interrupted: drop the queued and running tasks
                self._client.cancel(list(self._pending.values()))
            self._pending = {}
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    @property
    def client(self) -> Any:
        """The connected ``distributed.Client`` (inside the ``with`` block), for callers that
        submit their own tasks (a tune's trials)."""
        if self._client is None:
            raise RuntimeError("use the DaskExecutor as a context manager")
        return self._client

    @property
    def n_workers(self) -> int:
        """The cluster's worker threads now."""
        return max(1, sum(self._client.nthreads().values()))

    def status(self) -> str:
        workers = self._client.nthreads()
        return f"{len(workers)} workers, {sum(workers.values())} threads"

    def run(
        self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], names: Sequence[str]
    ) -> Iterator[Completion]:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        index: dict[str, int] = {}
        futures = []
        for i, (args, name) in enumerate(zip(calls, names, strict=True)):
            future = self._client.submit(fn, *args, key=f"needlebot-{name}-{token}", pure=False)
            index[future.key] = i
            futures.append(future)
        self._pending = {f.key: f for f in futures}
        for future in as_completed(futures):
            i = index[future.key]
            try:
                yield i, future.result(), None
            except Exception as exc:  # noqa: BLE001 — KilledWorker, or an unpicklable payload
                yield i, None, exc
            finally:
                del self._pending[future.key]
                future.release()
