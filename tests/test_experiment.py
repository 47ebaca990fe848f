"""Experiments: a small variant of the paper's Table 1 end to end, determinism, resume, errors."""

import json
import textwrap

import pytest

from needlebot.cli import main
from needlebot.config import ConfigError
from needlebot.experiment import cases, load_experiment, run_experiment

TINY = textwrap.dedent(
    """
    name = "tiny"
    seed = 3
    delays_ms = [0, 50]
    jobs = 1

    [sensors]
    encoder_noise_m = 5e-6

    [identification]
    duration_s = 20.0
    compare_sine = false

    [loop]
    duration_s = 1.0
    lead_in_s = 0.1

    [[controllers]]
    label = "mpc-paper"

    [[controllers]]
    label = "mpc-delay-aware"
    name = "mpc"

    [[controllers]]
    label = "pid-paper"

    [[controllers]]
    label = "open-loop"
    delays_ms = [0]

    [[controllers]]
    label = "mpc-delay-aware-cold"
    name = "mpc"
    lead_in_s = 0.0
    delays_ms = [50]
    supplementary = true

    [video]
    enabled = false
    """
)


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("exp") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def tiny_run(tiny_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    cfg = load_experiment(tiny_file)
    return cfg, out, run_experiment(cfg, out, video=False, progress=False, log=lambda m: None)


def test_cases_are_controllers_times_delays(tiny_file):
    cfg = load_experiment(tiny_file)
    keys = [c.key for c in cases(cfg)]
    assert keys == [
        "mpc-paper_0ms",
        "mpc-paper_50ms",
        "mpc-delay-aware_0ms",
        "mpc-delay-aware_50ms",
        "pid-paper_0ms",
        "pid-paper_50ms",
        "open-loop_0ms",
        "mpc-delay-aware-cold_50ms",
    ]


def test_small_table1_runs_end_to_end(tiny_run):
    cfg, out, outcome = tiny_run
    results = json.loads((out / "results.json").read_text())
    rows = {(r["controller"], r["delay_ms"]): r for r in results["cases"]}
    assert len(rows) == 7
    assert {r["controller"] for r in results["cases"]} <= {
        "mpc-paper",
        "mpc-delay-aware",
        "pid-paper",
        "pid-tuned",
        "open-loop",
    }
    (cold,) = results["supplementary_cases"]
    # without the lead-in the first 50 ms of motion cannot be influenced: a larger error
    assert cold["ya_error_std_cm"] > 2 * rows[("mpc-delay-aware", 50)]["ya_error_std_cm"]
    for r in rows.values():
        assert r["error"] is None
        assert r["samples"] == 101
        assert r["ya_error_std_cm"] >= 0
        assert r["ya_error_var_cm2"] == pytest.approx(r["ya_error_std_cm"] ** 2)
        for key in ("x_a_rms_mm", "y_b_max_mm", "tip_rms_mm", "tip_max_mm"):
            assert key in r
        assert not any("time" in k for k in r)  # wall-clock figures live in timing.json
    # the delay hurts the paper's MPC and the delay-aware MPC (with its lead-in) beats it
    assert (
        rows[("mpc-paper", 50)]["ya_error_std_cm"] > 3 * rows[("mpc-paper", 0)]["ya_error_std_cm"]
    )
    assert (
        rows[("mpc-delay-aware", 50)]["ya_error_std_cm"]
        < rows[("mpc-paper", 50)]["ya_error_std_cm"] / 3
    )
    table = (out / "table1.md").read_text()
    assert "Y1-MPC-50" in table and "mpc-delay-aware-50" in table
    for name in (
        "results.csv",
        "timing.json",
        "fig8_ya_trajectories.png",
        "fig9_tip_z.png",
        "fig10_ya_error.png",
        "identification/model.json",
        "identification/fig6_parameter_convergence.png",
        "identification/fig7_validation.png",
    ):
        assert (out / name).exists(), name
    timing = json.loads((out / "timing.json").read_text())
    assert set(timing["wall_time_s"]) >= {"identification_s", "runs_s", "total_s"}


def test_rerun_with_the_same_seed_gives_identical_results(tiny_run, tmp_path):
    cfg, out, _ = tiny_run
    run_experiment(cfg, tmp_path, video=False, progress=False, resume=False, log=lambda m: None)
    assert (tmp_path / "results.json").read_bytes() == (out / "results.json").read_bytes()


def test_resume_reuses_complete_results(tiny_run):
    cfg, out, _ = tiny_run
    runs = sorted((out / "runs").glob("*.json"))
    before = {p: p.stat().st_mtime_ns for p in runs}
    messages = []
    run_experiment(cfg, out, video=False, progress=False, log=messages.append)
    assert {p: p.stat().st_mtime_ns for p in runs} == before
    assert any("reusing the model" in m for m in messages)


def test_unknown_key_names_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace("duration_s = 1.0", "duration_s = 1.0\nleed_in_s = 2"))
    with pytest.raises(ConfigError, match=r"bad.toml:\d+: unknown key 'loop.leed_in_s'.*lead_in_s"):
        load_experiment(path)


def test_wrong_type_names_key_and_line(tmp_path):
    path = tmp_path / "bad.toml"
    text = TINY.replace("delays_ms = [0, 50]", 'delays_ms = [0, "fifty"]')
    path.write_text(text)
    line = text.splitlines().index('delays_ms = [0, "fifty"]') + 1
    with pytest.raises(ConfigError, match=rf"bad.toml:{line}: 'delays_ms\[1\]' must be"):
        load_experiment(path)


def test_experiment_command_reports_bad_files_on_one_line(tmp_path, capsys):
    assert main(["experiment", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and len(err.strip().splitlines()) == 1
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'x'\n[[controllers]\n")
    assert main(["experiment", str(bad)]) == 2
    assert "broken.toml" in capsys.readouterr().err


def test_unknown_controller_fails_before_running(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(TINY.replace('label = "pid-paper"', 'label = "pid-papr"'))
    cfg = load_experiment(path)
    with pytest.raises(ValueError, match="pid-papr"):
        run_experiment(cfg, tmp_path / "out", video=False, progress=False, log=lambda m: None)


def test_step_experiment_writes_its_table(tmp_path):
    path = tmp_path / "steps.toml"
    path.write_text(
        textwrap.dedent(
            """
        name = "steps"
        delays_ms = [0]
        jobs = 1
        [loop]
        duration_s = 1.0
        [reference]
        kind = "tip-steps"
        targets_mm = [[10.0, 0.0, -50.0], [26.8, -14.6, -43.5]]
        [[controllers]]
        label = "pid"
        [video]
        enabled = false
        """
        )
    )
    cfg = load_experiment(path)
    run_experiment(cfg, tmp_path / "out", video=False, progress=False, log=lambda m: None)
    rows = json.loads((tmp_path / "out" / "results.json").read_text())["cases"]
    assert [r["target_mm"] for r in rows] == [[10.0, 0.0, -50.0], [26.8, -14.6, -43.5]]
    for r in rows:
        assert r["static_tip_error_mm"] < 0.05 and r["settle_time_s"] < 1.0
    table = (tmp_path / "out" / "step_reach.md").read_text()
    assert "| pid | 0 | 2 of 2 |" in table
