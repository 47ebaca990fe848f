"""A tuning run's command-line choices and their checks (standard library only, so that the
command line refuses a bad count, storage or study name before importing Optuna)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_TRIALS

#: Longest study name (characters); Optuna's RDB column holds 512, a journal any.
MAX_STUDY_NAME = 128


@dataclass(frozen=True)
class TuneOptions:
    """A run's command-line choices.

    Attributes:
        out_dir: output folder (the default storage's journal lives there).
        trials: new trials to add (None: the definition's ``trials``).
        workers: local worker processes (>= 1).
        storage_url: an RDB URL, or None for the journal file in ``out_dir``.
        study_name: the study's name (None: the definition's ``name``).
        progress: show a progress bar on stderr.
        up_to: ``trials`` is the study's total of finished trials to reach (a rerun after an
            interruption runs only the missing ones), not the number of trials to add.
        cluster: run the trials on Dask: a scheduler address (``tcp://host:8786``) or
            ``local[:N]`` (a LocalCluster of N workers, default ``workers``); None: locally.
    """

    out_dir: Path
    trials: int | None = None
    workers: int = 1
    storage_url: str | None = None
    study_name: str | None = None
    progress: bool = True
    up_to: bool = False
    cluster: str | None = None


#: Most local worker processes per CPU (a trial keeps one CPU busy; more only share it).
WORKERS_PER_CPU = 4


def max_workers() -> int:
    """Most local worker processes: :data:`WORKERS_PER_CPU` per CPU of this machine."""
    return WORKERS_PER_CPU * max(1, os.cpu_count() or 1)


def check_options(opts: TuneOptions) -> None:
    """Fail on a bad count, storage or study name before anything runs."""
    if opts.trials is not None and not 1 <= opts.trials <= MAX_TRIALS:
        raise UserError(f"--trials must be in 1..{MAX_TRIALS}, got {opts.trials}")
    if not 1 <= opts.workers <= max_workers():
        raise UserError(
            f"--workers must be in 1..{max_workers()} ({WORKERS_PER_CPU} per CPU of this "
            f"machine), got {opts.workers}"
        )
    if opts.study_name is not None:
        check_study_name(opts.study_name)
    if opts.storage_url is not None and in_memory_sqlite(opts.storage_url):
        raise UserError(
            f"--storage {opts.storage_url!r} is an in-memory SQLite database, which neither the "
            "worker processes nor the summary after the trials can see; give a file, e.g. "
            "sqlite:///results/study.db, or leave --storage out for the journal file"
        )
    if opts.cluster is not None:
        check_cluster_storage(opts.cluster, opts.storage_url, opts.workers)


#: SQLAlchemy dialects of database servers (what workers on other machines can reach).
SERVER_DIALECTS = ("postgresql", "postgres", "mysql", "mariadb", "oracle", "mssql")


def check_cluster_storage(cluster: str, storage_url: str | None, workers: int) -> None:
    """A scheduler address needs a database server all its workers reach (a journal or SQLite
    file in --out is valid for ``local`` only), and takes no ``--workers``.

    Raises:
        UserError: a bad ``--cluster``, a file storage for a remote cluster, or ``--workers``.
    """
    from needlebot.jobs.executors import check_cluster

    check_cluster(cluster)
    if cluster == "local" or cluster.startswith("local:"):
        return
    dialect = (storage_url or "").partition("://")[0].split("+", 1)[0].lower()
    if storage_url is None or "://" not in storage_url or dialect not in SERVER_DIALECTS:
        where = "the journal file in --out" if storage_url is None else repr(storage_url)
        raise UserError(
            f"--cluster {cluster} needs --storage on a database server every worker reaches "
            f"(postgresql://user@host:5432/db or mysql://...), not {where}; a file storage "
            "is valid for --cluster local only"
        )
    if workers != 1:
        raise UserError(
            f"--workers {workers} counts local processes; with --cluster {cluster} the "
            "cluster's workers run the trials (leave --workers out)"
        )


def in_memory_sqlite(url: str) -> bool:
    """Whether ``url`` is an SQLite database in memory (no file: each process has its own)."""
    scheme, _, rest = url.partition("://")
    if not scheme.lower().startswith("sqlite"):
        return False
    database = rest.split("?", 1)[0].lstrip("/")
    return database in ("", ":memory:") or "mode=memory" in rest


def check_study_name(name: str) -> None:
    """A study name: 1..MAX_STUDY_NAME printable characters on one line.

    Raises:
        UserError: empty, too long, or with a control character (e.g. a newline).
    """
    if not name.strip():
        raise UserError("--study names no study (empty)")
    if len(name) > MAX_STUDY_NAME:
        raise UserError(f"--study is {len(name)} characters long; at most {MAX_STUDY_NAME}")
    bad = next((c for c in name if not c.isprintable()), None)
    if bad is not None:
        raise UserError(f"--study must be one line of printable characters, got {bad!r} in it")
