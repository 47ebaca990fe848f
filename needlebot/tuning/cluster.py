"""A tune's trials on a Dask cluster (``needlebot tune --cluster``): one task per trial.

Each task loads the study from the shared storage, samples its settings there with a sampler of
its own (seeded from the run and the task's index, as a local worker's is), runs the trial's
cases and records the trial, just as a local worker does. The study stays one study in its
storage: the samplers see every finished trial whichever worker ran it, the Wilcoxon pruner
compares with the best one, and a rerun resumes it. One task per trial (rather than one
long-running Optuna loop per worker) lets Dask spread the trials over the workers there are,
including workers that join later, and run a killed worker's trial again elsewhere (the killed
trial itself is failed by the RDB heartbeat).

The connection, the workers' code-fingerprint check, the plug-ins and the one-thread BLAS are
those of :class:`needlebot.jobs.cluster.DaskExecutor`. Ctrl-C or SIGTERM sets a
``distributed.Event`` that every running trial checks between its cases
(:func:`needlebot.tuning.interrupt.stop_when`): it stops there and is recorded failed, trials
not started yet start none, and the KeyboardInterrupt goes on to the command line.
"""

from __future__ import annotations

import functools
import time
import uuid
from collections.abc import Callable
from typing import Any

import optuna

from needlebot.core.errors import RunError
from needlebot.tuning.interrupt import checkpoint, deferred_interrupts, stop_when
from needlebot.tuning.storage import StorageSpec, open_storage
from needlebot.tuning.study import Prepared, TrialEvent, run_one_trial, trial_setup

#: Seconds between checks for an interrupt while the trials run.
POLL_S = 0.2
#: Seconds an interrupted run waits for its running trials to stop at their next case.
STOP_WAIT_S = 60.0


def run_trials_on_cluster(
    prepared: Prepared,
    trials: int,
    cluster: str,
    workers: int,
    report: Callable[[TrialEvent], None],
) -> str:
    """Run ``trials`` new trials as Dask tasks on ``cluster`` (``local[:N]``: N defaults to
    ``workers``); ``report`` each finished one. Returns where they ran, e.g. ``"Dask at
    tcp://host:8786 (2 workers, 2 threads)"``.

    Raises:
        UserError: the scheduler cannot be reached, or a worker runs other code.
        RunError: a task failed (a worker could not open the storage, or crashed).
        KeyboardInterrupt: Ctrl-C or SIGTERM.

    On an error or an interrupt the running trials are stopped first.
    """
    from distributed import Event

    from needlebot.jobs.cluster import DaskExecutor
    from needlebot.jobs.executors import open_executor

    with open_executor(workers, trials, cluster) as executor:
        assert isinstance(executor, DaskExecutor)
        client = executor.client
        token = uuid.uuid4().hex[:8]
        stop = Event(f"needlebot-tune-stop-{token}", client=client)
        futures: list[Any] = []
        try:
            with deferred_interrupts():
                shared = client.scatter(prepared, broadcast=True)
                futures = [
                    client.submit(
                        cluster_trial,
                        shared,
                        i,
                        stop.name,
                        key=f"needlebot-trial-{prepared.first_trial + i}-{token}",
                        pure=False,
                    )
                    for i in range(trials)
                ]
                _collect(futures, report)
        except BaseException:  # an interrupt, or a failed task: stop the others' trials too
            stop.set()
            _stop_running(client, futures)
            raise
        return f"{executor.label} ({executor.status()})"


def _collect(futures: list[Any], report: Callable[[TrialEvent], None]) -> None:
    """Report each task's trial as it finishes, checking for an interrupt meanwhile."""
    from distributed import wait

    pending = set(futures)
    while pending:
        checkpoint()
        try:
            done, pending = wait(pending, timeout=POLL_S, return_when="FIRST_COMPLETED")
        except TimeoutError:
            continue
        for future in done:
            try:
                event = future.result()
            except Exception as exc:  # noqa: BLE001 - the task's error, in one line
                raise RunError(
                    f"a trial's task failed on the cluster ({type(exc).__name__}: {exc})"
                ) from None
            finally:
                future.release()
            if event is not None:
                report(event)


def _stop_running(client: Any, futures: list[Any]) -> None:
    """After an interrupt: wait (at most :data:`STOP_WAIT_S`; a second Ctrl-C stops waiting)
    for the trials to stop at their next case, then drop whatever is left."""
    from distributed import wait

    pending = {f for f in futures if not f.done()}
    deadline = time.monotonic() + STOP_WAIT_S
    try:
        with deferred_interrupts():
            while pending and time.monotonic() < deadline:
                checkpoint()
                try:
                    _done, pending = wait(pending, timeout=POLL_S, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    continue
    finally:
        if pending:
            client.cancel(list(pending))


def cluster_trial(prepared: Prepared, index: int, stop_name: str) -> TrialEvent | None:
    """One trial, as a Dask task on a worker: its event, or None when the run was interrupted
    (before the trial started, or between its cases: the trial is then recorded failed)."""
    from distributed import Event

    stop = Event(stop_name)

    def stopped() -> bool:
        try:
            return bool(stop.is_set())
        except Exception:  # noqa: BLE001 - the worker or the scheduler is closing: stop too
            return True

    events: list[TrialEvent] = []
    with stop_when(stopped):
        try:
            checkpoint()
            study, objective = trial_setup(prepared, index, _storage(prepared.storage))
            run_one_trial(study, objective, events.append)
        except KeyboardInterrupt:
            return None
    return events[0] if events else None


@functools.lru_cache(maxsize=4)
def _storage(spec: StorageSpec) -> optuna.storages.BaseStorage:
    """The storage of ``spec``, opened once per worker process (not once per trial)."""
    return open_storage(spec)
