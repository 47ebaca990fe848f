"""Studies on a real PostgreSQL server: two worker processes on one study; a killed worker's
trial is marked failed by the heartbeat."""

from __future__ import annotations

import signal
import time

import optuna
import pytest

from tests.tuning.conftest import TINY
from tests.tuning.helpers import finish, trials_of, tune_process


@pytest.mark.slow
def test_two_processes_share_one_study_on_postgresql(postgres_url, tiny_definition, tmp_path):
    args = [str(tiny_definition), "--storage", postgres_url, "--study", "shared"]
    # both processes start at once: one creates the study, the other loads it
    procs = [
        tune_process(*args, "--out", str(tmp_path / f"w{i}"), "--trials", "4") for i in range(2)
    ]
    results = [finish(p) for p in procs]
    trials = trials_of(postgres_url, "shared")
    assert len(trials) == 8 and sorted(t.number for t in trials) == list(range(8))
    assert all(t.state != optuna.trial.TrialState.FAIL for t in trials)
    assert len({t.user_attrs["worker"] for t in trials}) == 2
    assert results[0]["storage"] == postgres_url  # no password in it to hide
    assert max(r["n_trials"] for r in results) == 8


@pytest.mark.slow
def test_a_killed_workers_trial_is_marked_failed(postgres_url, tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text(TINY.format(duration_s=15.0, sampler="random"))  # a trial takes a while
    args = [str(path), "--storage", postgres_url, "--study", "killed"]
    proc = tune_process(*args, "--out", str(tmp_path / "a"), "--trials", "1")
    deadline = time.monotonic() + 60.0
    running: list = []
    while not running and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
        try:
            trials = trials_of(postgres_url, "killed")
        except KeyError:  # the study does not exist yet
            continue
        running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]
    assert running, "the worker never started a trial"
    # kill only once the worker's heartbeat thread has beaten for the trial: a trial killed
    # before its first beat has no heartbeat to go stale (Optuna leaves it running)
    while not _has_heartbeat(postgres_url, running[0]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _has_heartbeat(postgres_url, running[0]), "the worker never recorded a heartbeat"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    time.sleep(2.5)  # past the grace period: two missed heartbeats (heartbeat_s = 1)
    # the next worker on the study fails the stale trial before it runs its own
    summary = finish(tune_process(*args, "--out", str(tmp_path / "b"), "--trials", "1"))
    killed, new = trials_of(postgres_url, "killed")
    assert killed.number == running[0].number
    assert killed.state == optuna.trial.TrialState.FAIL
    assert new.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert summary["n_failed"] == 1 and summary["n_running"] == 0


def _has_heartbeat(url: str, trial: optuna.trial.FrozenTrial, study: str = "killed") -> bool:
    """Whether Optuna's heartbeat table has a beat for ``trial`` (read with SQL, as a second
    worker's storage would see it)."""
    import sqlalchemy

    engine = sqlalchemy.create_engine(url)
    try:
        with engine.connect() as conn:
            query = sqlalchemy.text(
                "SELECT count(*) FROM trial_heartbeats h JOIN trials t USING (trial_id) "
                "JOIN studies s USING (study_id) WHERE s.study_name = :s AND t.number = :n"
            )
            return bool(conn.execute(query, {"s": study, "n": trial.number}).scalar())
    finally:
        engine.dispose()
