"""Running ``needlebot tune`` in the tests: in-process and as separate processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import optuna

from needlebot.cli import main

REPO = Path(__file__).resolve().parents[2]


def tune_json(capsys, *args: str) -> dict:
    """``needlebot tune ... --json --quiet`` in this process; its JSON object."""
    assert main(["tune", *args, "--json", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


def tune_process(*args: str, new_session: bool = False) -> subprocess.Popen:
    """``needlebot tune ... --quiet --json`` as a separate process (``new_session``: in a
    process group of its own, as a terminal's foreground job is)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-m", "needlebot", "tune", *args, "--quiet", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
        start_new_session=new_session,
    )


def finish(proc: subprocess.Popen, timeout_s: float = 120.0) -> dict:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, err
    return json.loads(out)


def trials_of(storage: str | optuna.storages.BaseStorage, name: str) -> list:
    return optuna.load_study(study_name=name, storage=storage).trials


def journal(path: Path) -> optuna.storages.JournalStorage:
    return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
