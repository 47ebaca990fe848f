"""An experiment's ``tune = true`` controller: an Optuna study on the experiment's own protocol,
deterministic, kept in the output folder and resumed from it."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from needlebot.core.config import ConfigError
from needlebot.core.errors import UserError
from needlebot.core.fingerprint import code_fingerprint
from needlebot.experiment.pretune import CODE_FILE, TUNING_DIR, TUNING_FILE
from needlebot.experiment.run import run_experiment
from needlebot.experiment.spec import load_experiment
from tests.tuning.helpers import journal, trials_of

EXPERIMENT = textwrap.dedent(
    """
    name = "tuned"
    seed = 2
    delays_ms = [0, 50]
    jobs = 1
    [loop]
    duration_s = 0.5
    lead_in_s = 0.0
    [[controllers]]
    label = "pid-tuned"
    name = "pid"
    tune = true
    tuning = {{ trials = {trials}, delays_ms = [0, 50], seed = 1 }}
    [video]
    enabled = false
    """
)


def _run(tmp_path: Path, out: Path, trials: int = 4, extra: str = "") -> tuple[dict, list[str]]:
    path = tmp_path / "e.toml"
    path.write_text(EXPERIMENT.format(trials=trials) + extra)
    lines: list[str] = []
    run_experiment(load_experiment(path), out, video=False, progress=False, log=lines.append)
    return json.loads((out / TUNING_FILE).read_text())["controllers"]["pid-tuned"], lines


@pytest.mark.slow
def test_the_study_is_deterministic_and_its_settings_are_used(tmp_path):
    a, log = _run(tmp_path, tmp_path / "a")
    b, _ = _run(tmp_path, tmp_path / "b")
    assert a["settings"] == b["settings"] and a["best_value"] == b["best_value"]
    assert a["study"]["n_trials"] == 4 and a["study"]["workers"] == 1
    assert a["study"]["objective"] == "mean of ya_error_std_cm over 2 cases (minimised)"
    assert (
        a["study"]["run"]["cases"]
        if "run" in a["study"]
        else a["study"]["cases"]
        == [
            "0ms_seed2",
            "50ms_seed2",
        ]
    )
    assert any(line.startswith("tuning pid-tuned: 4 Optuna trials") for line in log)
    trials = trials_of(
        journal(tmp_path / "a" / TUNING_DIR / "pid-tuned" / "study.journal"), "pid-tuned"
    )
    assert [t.params for t in trials] == [
        t.params
        for t in trials_of(
            journal(tmp_path / "b" / TUNING_DIR / "pid-tuned" / "study.journal"), "pid-tuned"
        )
    ]
    # a trial beat the defaults (seeded: always the same), so the best trial's settings are used
    assert a["best_value"] < a["baseline_value"] and a["source"] == "best trial"
    assert a["settings"] == a["study"]["best_params"] and set(a["settings"]) == {"kp", "ki"}
    # the cases ran with them: the best trial's per-case values are the runs' figures
    rows = json.loads((tmp_path / "a" / "results.json").read_text())["cases"]
    by_delay = {r["delay_ms"]: r["ya_error_std_cm"] for r in rows}
    best_cases = a["study"]["best_cases"]
    assert by_delay[0.0] == pytest.approx(best_cases["0ms_seed2"], rel=1e-12)
    assert by_delay[50.0] == pytest.approx(best_cases["50ms_seed2"], rel=1e-12)


@pytest.mark.slow
def test_a_rerun_resumes_the_study_in_the_output_folder(tmp_path):
    out = tmp_path / "out"
    first, _ = _run(tmp_path, out, trials=2)
    assert first["study"]["n_trials"] == 2
    again, _ = _run(tmp_path, out, trials=2)
    assert again["study"]["trials_this_run"] == 0 and again["settings"] == first["settings"]
    more, _ = _run(tmp_path, out, trials=4)  # an interrupted or extended study: the missing ones
    assert more["study"]["n_trials"] == 4 and more["study"]["trials_this_run"] == 2
    _, log = _run(tmp_path, out, trials=4, extra="[sensors]\nencoder_noise_m = 2e-6\n")
    assert any("the experiment changed" in line for line in log)
    stored = trials_of(journal(out / TUNING_DIR / "pid-tuned" / "study.journal"), "pid-tuned")
    assert len(stored) == 4  # the old study is gone, the new one has its own 4 trials


@pytest.mark.slow
def test_a_study_run_by_other_code_is_run_again(tmp_path):
    out = tmp_path / "out"
    first, _ = _run(tmp_path, out, trials=2)
    code = out / TUNING_DIR / "pid-tuned" / CODE_FILE
    assert json.loads(code.read_text()) == {"code": code_fingerprint()}
    code.write_text(json.dumps({"code": "0" * 64}))
    again, log = _run(tmp_path, out, trials=2)
    assert [line for line in log if "other code" in line] == [
        f"  the study in {out / TUNING_DIR / 'pid-tuned'} was run by other code (needlebot "
        "sources or numerical libraries differ): tuning again"
    ]
    assert again["study"]["trials_this_run"] == 2 and again["settings"] == first["settings"]
    assert json.loads(code.read_text()) == {"code": code_fingerprint()}


def _refused(tmp_path: Path, text: str) -> str:
    path = tmp_path / "e.toml"
    path.write_text(text)
    with pytest.raises((UserError, ConfigError)) as err:
        run_experiment(load_experiment(path), tmp_path / "o", video=False, progress=False)
    assert not (tmp_path / "o" / TUNING_FILE).exists()
    return str(err.value)


def test_bad_tuning_tables_are_refused(tmp_path):
    text = EXPERIMENT.format(trials=3)
    assert "a tuning table needs tune = true" in _refused(
        tmp_path, text.replace("tune = true\n", "")
    )
    fixed = text.replace('name = "pid"\n', 'name = "pid"\nsettings = { kp = 0.1 }\n')
    assert "settings.kp is tuned" in _refused(tmp_path, fixed)
    assert "controllers[0].tuning.trials = 0 is outside 1..10000" in _refused(
        tmp_path, EXPERIMENT.format(trials=0)
    )
    assert "controllers[0].tuning.delays_ms[0] = -5.0 is outside 0..1000 ms" in _refused(
        tmp_path, text.replace("delays_ms = [0, 50], seed", "delays_ms = [-5], seed")
    )


def test_the_tuning_protocol_is_its_delays_at_the_experiment_seed_on_the_nominal_plant(
    tmp_path: Path,
) -> None:
    """An experiment's run seeds, link scenarios and plant mismatch are not part of the study
    that tunes one of its controllers: each tuning delay is one case, at the experiment's
    seed."""
    from needlebot.tuning.protocol import experiment_protocol, protocol_cases

    text = EXPERIMENT.format(trials=2).replace(
        "delays_ms = [0, 50]\n", "delays_ms = [0, 50]\nseeds = [3, 4, 5]\n", 1
    )
    text += textwrap.dedent(
        """
        [mismatch]
        parameters = ["screw_friction_n"]
        [[scenarios]]
        name = "far"
        preset = "jittery-250"
        """
    )
    path = tmp_path / "e.toml"
    path.write_text(text)
    cfg = load_experiment(path)
    protocol = experiment_protocol(cfg, [0.0, 50.0], [cfg.seed])
    assert [c.key for c in protocol_cases(protocol)] == ["0ms_seed2", "50ms_seed2"]
    assert protocol.config.mismatch.parameters == () and protocol.config.scenarios == ()
