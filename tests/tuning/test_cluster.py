"""``needlebot tune --cluster``: trials as tasks on a real Dask cluster (a `dask scheduler` and
two `dask worker` processes) sharing a study on a real PostgreSQL server, or on a LocalCluster
with the journal file; a remote cluster with a file storage is refused; Ctrl-C stops the
cluster's running trials, which are recorded failed."""

from __future__ import annotations

import os
import signal
import socket
import time

import optuna
import pytest

from needlebot.cli import main
from tests.tuning.conftest import TINY
from tests.tuning.helpers import journal, trials_of, tune_json, tune_process

State = optuna.trial.TrialState


@pytest.mark.slow
def test_trials_run_on_the_cluster_into_one_study_on_postgresql(
    dask_cluster, postgres_url, tiny_definition, tmp_path, capsys
):
    address, _ = dask_cluster
    out = tmp_path / "out"
    args = [str(tiny_definition), "--cluster", address, "--storage", postgres_url]
    args += ["--study", "on-cluster", "--out", str(out)]
    summary = tune_json(capsys, *args, "--trials", "4")
    trials = trials_of(postgres_url, "on-cluster")
    assert sorted(t.number for t in trials) == [0, 1, 2, 3]
    assert all(t.state in (State.COMPLETE, State.PRUNED) for t in trials)
    # the trials ran in the cluster's worker processes, not here (how the scheduler spreads
    # four short tasks over two workers depends on timing: one worker may take them all)
    ran_in = {t.user_attrs["worker"] for t in trials}
    assert f"{socket.gethostname()}:{os.getpid()}" not in ran_in and 1 <= len(ran_in) <= 2
    assert summary["n_trials"] == 4
    assert summary["ran_on"] == f"Dask at {address} (2 workers, 2 threads)"
    assert summary["best_value"] == min(t.value for t in trials if t.state == State.COMPLETE)
    assert "[[controllers]]" in (out / "best.toml").read_text()
    # a rerun resumes the same study
    assert tune_json(capsys, *args, "--trials", "2")["n_trials"] == 6


@pytest.mark.slow
def test_a_local_cluster_shares_the_journal_file(tiny_definition, tmp_path, capsys):
    out = tmp_path / "out"
    args = [str(tiny_definition), "--cluster", "local:2", "--out", str(out), "--trials", "3"]
    summary = tune_json(capsys, *args)
    assert summary["n_trials"] == 3
    assert summary["ran_on"] == "a Dask LocalCluster of 2 (2 workers, 2 threads)"
    trials = trials_of(journal(out / "study.journal"), "tiny")
    assert len(trials) == 3 and all(t.state != State.FAIL for t in trials)
    here = f"{socket.gethostname()}:{os.getpid()}"
    assert all(t.user_attrs["worker"] != here for t in trials)  # in the cluster's processes
    assert (out / "best.toml").exists()


@pytest.mark.parametrize(
    "extra, needle",
    [
        ([], "not the journal file in --out"),
        (["--storage", "sqlite:///study.db"], "'sqlite:///study.db'"),
        (["--storage", "postgresql://u@127.0.0.1:1/db", "--workers", "2"], "--workers 2"),
        (["--storage", "postgresql://u@127.0.0.1:1/db", "--cluster", "localhost"], "neither"),
    ],
)
def test_a_remote_cluster_needs_a_database_server(
    extra, needle, tiny_definition, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # were the check broken, its SQLite file would land here
    out = tmp_path / "out"
    argv = ["tune", str(tiny_definition), "--cluster", "tcp://127.0.0.1:1", "--out", str(out)]
    assert main([*argv, *extra, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()  # refused before anything ran or was written


@pytest.mark.slow
def test_ctrl_c_stops_the_clusters_running_trials(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group, the local workers too: they carry
    on, and the running trials stop at their next case, recorded failed."""
    path = tmp_path / "slow.toml"
    # ten cases a trial: a trial caught running is still far from its last case when the
    # signal comes, so it must stop at the next one (two short cases could both finish first)
    ten = "delays_ms = [" + ", ".join(str(25 * i) for i in range(10)) + "]"
    text = TINY.format(duration_s=30.0, sampler="random").replace("delays_ms = [0, 150]", ten)
    assert ten in text
    path.write_text(text)
    out = tmp_path / "out"
    args = [str(path), "--cluster", "local:2", "--out", str(out), "--trials", "8"]
    proc = tune_process(*args, new_session=True)
    deadline = time.monotonic() + 90.0
    running: list = []
    while len(running) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
        if (out / "study.journal").exists():
            trials = trials_of(journal(out / "study.journal"), "tiny")
            running = [t for t in trials if t.state == State.RUNNING]
    assert len(running) == 2, "the two workers never both ran a trial"
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip() == "needlebot tune: interrupted"  # no worker's traceback
    trials = {t.number: t for t in trials_of(journal(out / "study.journal"), "tiny")}
    assert all(trials[t.number].state == State.FAIL for t in running)
    assert not [t for t in trials.values() if t.state == State.RUNNING]
    assert len(trials) < 8  # the trials not started did not start
