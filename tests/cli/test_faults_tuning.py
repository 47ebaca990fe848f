"""Tuning faults: bounded counts, storages and study names refused up front, a damaged journal
repaired or named in one line, an interrupt without Optuna's traceback, and workers that die
with their parent (SIGKILL)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest

from needlebot.tuning.storage import repair_journal
from tests.cli.conftest import REPO, cli, files_under, one_line_error

TINY = """
name = "tiny"
trials = 2
[protocol]
delays_ms = [0]
[protocol.loop]
duration_s = {duration_s}
lead_in_s = 0.0
[controller]
name = "pid"
[space.kp]
low = 0.01
high = 1.0
log = true
[search]
sampler = "random"
seed = 3
"""


def _definition(tmp_path: Path, duration_s: float = 0.2) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(duration_s=duration_s))
    return path


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--workers", "10000"], ["--workers must be in 1.."]),
        (["--workers", "0"], ["--workers"]),
        (["--trials", "0"], ["--trials must be in 1..10000"]),
        (["--trials", "1000000000"], ["--trials"]),
        (["--storage", "sqlite://"], ["in-memory SQLite"]),
        (["--storage", "sqlite:///:memory:"], ["in-memory SQLite"]),
        (["--study", ""], ["--study names no study"]),
        (["--study", "a\nb"], ["--study must be one line", "'\\n'"]),
        (["--study", "x" * 600], ["--study is 600 characters long", "128"]),
    ],
    ids=[
        "workers-10000",
        "workers-0",
        "trials-0",
        "trials-1e9",
        "sqlite-mem",
        "sqlite-memory",
        "study-empty",
        "study-newline",
        "study-600",
    ],
)
def test_bad_options_fail_before_anything(extra, needles, tmp_path):
    out = tmp_path / "out"
    proc = cli(
        "tune", str(_definition(tmp_path)), "--out", str(out), "--quiet", *extra, cwd=tmp_path
    )
    one_line_error(proc, 2, *needles)
    assert not out.exists()


def _journal_with_a_study(path: Path) -> None:
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(study_name="tiny", storage=storage)
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=2)


def test_a_journal_cut_mid_line_is_repaired_with_a_warning(tmp_path):
    journal = tmp_path / "study.journal"
    _journal_with_a_study(journal)
    whole = journal.read_bytes()
    journal.write_bytes(whole + b'{"op_code": 4, "worker_id": "x", "trial_id"')  # a cut write
    warnings: list[str] = []
    repair_journal(journal, warnings.append)
    assert journal.read_bytes() == whole
    assert len(warnings) == 1 and "dropped its last line" in warnings[0]
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    assert len(optuna.load_study(study_name="tiny", storage=storage).trials) == 2


@pytest.mark.parametrize(
    "damage",
    [b"this is not json\n", bytes(range(256)) * 4 + b"\n", b"[1, 2, 3]\n"],
    ids=["garbage-line", "random-bytes", "not-a-record"],
)
def test_a_damaged_journal_is_one_line_naming_the_file(damage, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    journal = out / "study.journal"
    _journal_with_a_study(journal)
    journal.write_bytes(damage + journal.read_bytes())
    before = journal.read_bytes()
    proc = cli("tune", str(_definition(tmp_path)), "--out", str(out), "--quiet", cwd=tmp_path)
    one_line_error(proc, 2, str(journal), "line 1 is not an Optuna journal record")
    assert journal.read_bytes() == before  # left as it was for the user to look at
    assert "study.json" not in files_under(out)


def _start_tune(tmp_path: Path, *extra: str) -> subprocess.Popen:
    """A tune far longer than a test (10000 trials of 3 s): it ends by the test's signal, never
    by itself (50 trials once finished on a loaded machine before the signal came)."""
    definition = _definition(tmp_path, duration_s=3.0)
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "needlebot",
            "tune",
            str(definition),
            "--out",
            str(tmp_path / "out"),
            "--quiet",
            "--trials",
            "10000",
            *extra,
        ],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_trials(journal: Path, timeout_s: float = 120.0) -> None:
    """Until the journal holds a started trial (op code 4: create a trial)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if journal.exists() and any(
            json.loads(line).get("op_code") == 4
            for line in journal.read_text().splitlines()
            if line.strip()
        ):
            return
        time.sleep(0.2)
    raise AssertionError("no trial started")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_is_one_line_without_optunas_traceback(signum, tmp_path):
    proc = _start_tune(tmp_path)
    _wait_for_trials(tmp_path / "out" / "study.journal")
    time.sleep(0.5)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines()[-1] == "needlebot tune: interrupted"
    assert len(err.strip().splitlines()) == 1, err


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_sigkill_to_the_parent_of_two_workers_ends_the_worker(tmp_path):
    proc = _start_tune(tmp_path, "--workers", "2")
    journal = tmp_path / "out" / "study.journal"
    _wait_for_trials(journal)
    descendants = _children(proc.pid)
    descendants += [c for d in descendants for c in _children(d)]
    assert descendants, "no worker process"
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and any(_alive(p) for p in descendants):
        time.sleep(0.2)
    assert not [p for p in descendants if _alive(p)], "a worker outlived its parent"
    size = journal.stat().st_size
    time.sleep(2.0)
    assert journal.stat().st_size == size  # nothing writes trials any more
