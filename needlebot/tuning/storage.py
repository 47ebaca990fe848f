"""Where a study lives: by default a journal file in the output folder, else any RDB URL.

Optuna's journal file storage is safe for several processes on one machine (it appends to one
log under a file lock); Optuna advises against SQLite for parallel workers. An RDB URL (e.g.
``postgresql://user@host:5432/db``) lets workers on many machines share a study; it runs with a
heartbeat, so a trial whose worker was killed is marked failed instead of staying "running".
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
import optuna.storages.journal

from needlebot.core.errors import UserError
from needlebot.tuning.options import in_memory_sqlite

#: The default storage's file in the output folder.
JOURNAL_NAME = "study.journal"
#: Tries at opening an RDB whose tables other workers may be creating at the same moment.
_CREATE_ATTEMPTS = 5


@dataclass(frozen=True)
class StorageSpec:
    """How to open a study's storage (picklable, so worker processes open their own).

    Attributes:
        url: an SQLAlchemy RDB URL, or None for the journal file ``journal_path``.
        journal_path: the journal file (when ``url`` is None).
        heartbeat_s: RDB heartbeat interval (s); a trial is failed after two missed beats.
    """

    url: str | None
    journal_path: Path | None
    heartbeat_s: int = 10

    def display(self) -> str:
        """The storage for people and study.json: no password."""
        if self.url is None:
            return f"journal:{self.journal_path}"
        return display_url(self.url)


def storage_spec(url: str | None, out_dir: Path, heartbeat_s: int) -> StorageSpec:
    """The storage of a run: ``url`` (``--storage``) or the journal file in ``out_dir``."""
    if url is None:
        return StorageSpec(None, Path(out_dir) / JOURNAL_NAME, heartbeat_s)
    if "://" not in url:
        raise UserError(
            f"--storage {url!r} is not a database URL (e.g. postgresql://user@host:5432/db); "
            "leave --storage out for the journal file in --out"
        )
    if in_memory_sqlite(url):
        raise UserError(
            f"--storage {url!r} is an in-memory SQLite database, which neither the worker "
            "processes nor the summary after the trials can see; give a file, e.g. "
            "sqlite:///results/study.db, or leave --storage out for the journal file"
        )
    return StorageSpec(url, None, heartbeat_s)


def repair_journal(path: Path, warn: Callable[[str], None]) -> None:
    """Check the journal file ``path`` before a run, as Optuna's own reader would read it; a
    last line cut off by a killed writer (no newline at its end) is dropped, with a warning.

    Raises:
        UserError: a complete line that is not a journal record (garbage, random bytes); the
            message names the file and the line.
    """
    if not path.exists():
        return
    from optuna.storages.journal import JournalFileSymlinkLock

    lock = JournalFileSymlinkLock(str(path))
    lock.acquire()
    try:
        with open(path, "rb") as fh:
            data = fh.read()
        offset = 0
        for number, line in enumerate(data.splitlines(keepends=True), start=1):
            if not line.endswith(b"\n"):
                with open(path, "r+b") as fh:
                    fh.truncate(offset)
                    os.fsync(fh.fileno())
                warn(
                    f"warning: {path}: dropped its last line {number} ({len(line)} bytes, cut "
                    "off by an interrupted write); the study resumes without it"
                )
                return
            try:
                record = json.loads(line)
            except ValueError:  # JSONDecodeError and UnicodeDecodeError
                record = None
            if not isinstance(record, dict) or "op_code" not in record:
                raise UserError(
                    f"{path}: line {number} is not an Optuna journal record; the journal is "
                    "damaged: move it away to start a new study, or give another --out"
                )
            offset += len(line)
    finally:
        lock.release()


def display_url(url: str) -> str:
    """``url`` without its password (user, host, port and database kept)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return url.split("://", 1)[0] + "://<unparsable URL>"
    query = {k: v for k, v in parsed.query.items() if "password" not in k.lower()}
    # URL.set(password=None) keeps the password (None means "unchanged"); the URL is a
    # named tuple, so _replace drops it
    return parsed.set(query=query)._replace(password=None).render_as_string(hide_password=False)


def open_storage(spec: StorageSpec) -> optuna.storages.BaseStorage:
    """Open (and for an RDB, create the tables of) the storage.

    Raises:
        UserError: the database cannot be reached, its driver is missing, or the URL is bad.
    """
    if spec.url is None:
        assert spec.journal_path is not None
        spec.journal_path.parent.mkdir(parents=True, exist_ok=True)
        backend = optuna.storages.journal.JournalFileBackend(str(spec.journal_path))
        return optuna.storages.JournalStorage(backend)
    from sqlalchemy.exc import IntegrityError, ProgrammingError, SQLAlchemyError

    engine_kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if spec.url.startswith("postgresql"):
        engine_kwargs["connect_args"] = {"connect_timeout": 10}
    for attempt in range(_CREATE_ATTEMPTS):
        try:
            return optuna.storages.RDBStorage(
                spec.url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=spec.heartbeat_s,
                grace_period=2 * spec.heartbeat_s,
            )
        except (IntegrityError, ProgrammingError) as exc:
            # workers starting at once on a fresh database race to create Optuna's tables
            # (PostgreSQL: a duplicate pg_type key); the loser finds them made on a retry
            if attempt == _CREATE_ATTEMPTS - 1:
                raise UserError(f"--storage {spec.display()}: {_first_line(exc)}") from None
            time.sleep(0.2 * (attempt + 1))
        except (SQLAlchemyError, ImportError, ValueError) as exc:
            raise UserError(
                f"--storage {spec.display()}: cannot open the storage: {_first_line(exc)}"
            ) from None
    raise AssertionError("unreachable")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
