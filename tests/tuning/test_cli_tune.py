"""``needlebot tune``: resume, determinism, pruning, shared studies, bad input."""

from __future__ import annotations

import os
import socket
import tomllib
from pathlib import Path

import optuna
import pytest

from needlebot.cli import main
from tests.tuning.conftest import TINY
from tests.tuning.helpers import finish, journal, trials_of, tune_json, tune_process


def test_resume_adds_trials_to_the_same_study(tiny_definition, tmp_path, capsys):
    out = tmp_path / "out"
    first = tune_json(capsys, str(tiny_definition), "--out", str(out), "--trials", "3")
    assert first["n_trials"] == 3
    second = tune_json(capsys, str(tiny_definition), "--out", str(out), "--trials", "2")
    assert second["study"] == first["study"] == "tiny"
    assert second["n_trials"] == 5
    numbers = [t.number for t in trials_of(journal(out / "study.journal"), "tiny")]
    assert numbers == [0, 1, 2, 3, 4]
    # the resumed run's sampler is seeded differently: it does not repeat the first samples
    params = [tuple(t.params.values()) for t in trials_of(journal(out / "study.journal"), "tiny")]
    assert len(set(params)) == 5
    assert second["baseline_value"] == first["baseline_value"]


def test_one_worker_with_a_seed_is_deterministic(tiny_definition, tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        tune_json(capsys, str(tiny_definition), "--out", str(tmp_path / name), "--trials", "5")
        trials = trials_of(journal(tmp_path / name / "study.journal"), "tiny")
        runs.append([(t.number, t.state, t.params, t.value) for t in trials])
    assert runs[0] == runs[1]
    assert len({tuple(p.values()) for _, _, p, _ in runs[0]}) == 5


def test_outputs_best_toml_study_json_and_plots(tiny_definition, tmp_path, capsys):
    out = tmp_path / "out"
    summary = tune_json(capsys, str(tiny_definition), "--out", str(out), "--trials", "4")
    for key in (
        "study",
        "storage",
        "n_trials",
        "n_complete",
        "n_pruned",
        "best_value",
        "best_params",
        "baseline_value",
        "objective",
    ):
        assert key in summary
    assert summary["objective"] == "mean of ya_error_std_cm over 2 cases (minimised)"
    assert summary["n_trials"] == summary["n_complete"] + summary["n_pruned"] == 4
    best = tomllib.loads((out / "best.toml").read_text())
    (block,) = best["controllers"]
    assert block["label"] == "pid-tiny" and block["name"] == "pid"
    assert block["settings"] == summary["best_params"]
    assert summary["best_value"] == min(
        t.value for t in trials_of(journal(out / "study.journal"), "tiny") if t.value is not None
    )
    assert (out / "optimization_history.png").stat().st_size > 0
    assert (out / "param_importances.png").stat().st_size > 0


def test_one_tuned_setting_skips_importances_gracefully(tmp_path, capsys):
    path = tmp_path / "one.toml"
    text = TINY.format(duration_s=0.5, sampler="random")
    path.write_text(text.replace("[space.ki]\nlow = 0.1\nhigh = 20.0\nlog = true\n", ""))
    summary = tune_json(capsys, str(path), "--out", str(tmp_path / "out"), "--trials", "2")
    assert summary["plots"]["importances"] is None
    assert "importances need" in summary["plots"]["notes"]
    assert not (tmp_path / "out" / "param_importances.png").exists()


PRUNE = """
name = "prune"
[protocol]
delays_ms = [0, 50, 100, 150, 200, 250]
[protocol.loop]
duration_s = 1.0
lead_in_s = 0.0
[controller]
name = "pid"
[space.kp]
low = 0.001
high = 5.0
log = true
[space.ki]
low = 0.01
high = 200.0
log = true
[search]
sampler = "random"
pruner = "{pruner}"
p_threshold = 0.3
seed = 3
"""


@pytest.mark.slow
@pytest.mark.parametrize("pruner", ["wilcoxon", "none"])
def test_the_wilcoxon_pruner_stops_poor_trials_early(pruner, tmp_path, capsys):
    path = tmp_path / "prune.toml"
    path.write_text(PRUNE.format(pruner=pruner))
    out = tmp_path / "out"
    summary = tune_json(capsys, str(path), "--out", str(out), "--trials", "12")
    trials = trials_of(journal(out / "study.journal"), "prune")
    pruned = [t for t in trials if t.state == optuna.trial.TrialState.PRUNED]
    if pruner == "none":
        assert summary["n_pruned"] == 0
        return
    assert summary["n_pruned"] == len(pruned) >= 1
    # a pruned trial ran fewer cases than the protocol has
    assert all(len(t.intermediate_values) < 6 for t in pruned)


@pytest.mark.slow
def test_two_processes_share_one_journal_study(tiny_definition, tmp_path):
    out = tmp_path / "out"
    # both processes start at once: one creates the study, the other loads it
    procs = [
        tune_process(str(tiny_definition), "--out", str(out), "--trials", "4") for _ in range(2)
    ]
    results = [finish(p) for p in procs]
    trials = trials_of(journal(out / "study.journal"), "tiny")
    assert len(trials) == 8 and sorted(t.number for t in trials) == list(range(8))
    assert len({t.user_attrs["worker"] for t in trials}) == 2
    assert max(r["n_trials"] for r in results) == 8


def test_workers_run_in_separate_processes(tmp_path, capsys):
    """Every worker runs its own first trial (the shared budget holds the rest), so two worker
    processes each write trials into the one study however fast the trials are."""
    path = tmp_path / "w.toml"
    path.write_text(TINY.format(duration_s=0.5, sampler="tpe"))
    out = tmp_path / "out"
    summary = tune_json(capsys, str(path), "--out", str(out), "--trials", "6", "--workers", "2")
    assert summary["n_trials"] + summary["n_failed"] == 6
    trials = trials_of(journal(out / "study.journal"), "tiny")
    assert sorted(t.number for t in trials) == list(range(6))
    workers = {t.user_attrs["worker"] for t in trials}
    assert len(workers) == 2
    assert f"{socket.gethostname()}:{os.getpid()}" in workers  # this process is worker 0


def test_more_workers_than_trials_start_one_per_trial(tmp_path, capsys):
    out = tmp_path / "out"
    path = tmp_path / "w.toml"
    path.write_text(TINY.format(duration_s=0.5, sampler="random"))
    summary = tune_json(capsys, str(path), "--out", str(out), "--trials", "2", "--workers", "3")
    trials = trials_of(journal(out / "study.journal"), "tiny")
    assert summary["n_trials"] + summary["n_failed"] == len(trials) == 2
    assert len({t.user_attrs["worker"] for t in trials}) == 2


def _bad(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


GOOD = TINY.format(duration_s=0.5, sampler="tpe")


@pytest.mark.parametrize(
    ("text", "extra", "needle"),
    [
        (GOOD.replace("low = 0.01\nhigh = 1.0", "low = 2.0\nhigh = 1.0"), [], "space.kp"),
        (GOOD.replace("[space.kp]", "[space.kq]"), [], "kq"),
        (GOOD.replace('sampler = "tpe"', 'sampler = "anneal"'), [], "search.sampler"),
        (GOOD.replace("log = true", "log = 1", 1), [], "space.kp.log"),
        (GOOD + '[objective]\nmetric = "ya_rms"\n', [], "objective.metric"),
        (GOOD, ["--storage", "postgresql://nobody@127.0.0.1:9/none"], "cannot open the storage"),
        (GOOD, ["--storage", "sqlite:///no/such/dir/x.db"], "cannot open the storage"),
        (GOOD, ["--workers", "0"], "--workers"),
        (GOOD.replace("[protocol]", "[protocol]\nvideo = 1"), [], "protocol.video"),
    ],
)
def test_bad_input_exits_2_with_one_line_before_any_trial(text, extra, needle, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["tune", str(_bad(tmp_path, text)), "--out", str(out), "--quiet", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


def test_a_changed_definition_does_not_resume_the_old_study(tiny_definition, tmp_path, capsys):
    out = tmp_path / "out"
    tune_json(capsys, str(tiny_definition), "--out", str(out), "--trials", "1")
    tiny_definition.write_text(tiny_definition.read_text().replace("high = 20.0", "high = 30.0"))
    assert main(["tune", str(tiny_definition), "--out", str(out), "--quiet"]) == 2
    assert "another definition" in capsys.readouterr().err
