"""A tiny robustness study end to end: seeds × plant mismatch (× link scenarios where the loop
has the link), results.json's summary, robustness.md and its figure, Table 1 as mean ± sd."""

import json
import textwrap

import numpy as np
import pytest

from needlebot.experiment.run import run_experiment
from needlebot.experiment.spec import load_experiment

TINY = textwrap.dedent(
    """
    name = "tiny-robust"
    seed = 0
    seeds = [0, 1, 2]
    delays_ms = [50]
    jobs = 1

    [identification]
    duration_s = 20.0
    compare_sine = false

    [loop]
    duration_s = 0.8

    [reference]
    kind = "paper-sines"
    hold_s = 0.2

    [mismatch]
    parameters = ["screw_friction_n", "carriage_mass_kg"]

    [[controllers]]
    label = "pid-paper"
    delay_known = true

    [[controllers]]
    label = "open-loop"
    delays_ms = [0]
    delay_known = true

    [video]
    enabled = false
    """
)


#: The contract's link in the loop; without it the scenario study cannot run.
def run(tmp_path, text):
    path = tmp_path / "exp.toml"
    path.write_text(text)
    out = tmp_path / "out"
    cfg = load_experiment(path)
    run_experiment(cfg, out, video=False, progress=False, log=lambda m: None)
    return out, json.loads((out / "results.json").read_text())


def test_the_report_reads_only_the_drawn_cases_arrays(tmp_path, monkeypatch):
    import needlebot.experiment.run as run_module

    read: list[str] = []

    def load_arrays(runs_dir, key):
        read.append(key)
        return real(runs_dir, key)

    real = run_module.load_arrays
    monkeypatch.setattr(run_module, "load_arrays", load_arrays)
    out, _ = run(tmp_path, TINY)
    # the paper figures draw the first seed's constant-delay runs: one per controller
    assert sorted(read) == ["open-loop_0ms_seed0", "pid-paper_50ms_seed0"]
    assert (out / "fig8_ya_trajectories.png").exists()


def test_seeds_and_mismatch_give_a_summary_with_spread(tmp_path):
    out, results = run(tmp_path, TINY)
    assert results["seeds"] == [0, 1, 2]
    rows = {(r["controller"], r["delay_ms"]): r for r in results["summary"]}
    assert set(rows) == {("pid-paper", 50.0), ("open-loop", 0.0)}
    for (label, _), row in rows.items():
        runs = [c for c in results["cases"] if c["controller"] == label]
        assert [c["seed"] for c in runs] == [0, 1, 2] and row["n"] == 3
        ya = np.array([c["ya_error_std_cm"] for c in runs])
        tip = np.array([c["tip_settling_error_mm"] for c in runs])
        assert row["ya_error_std_cm_median"] == pytest.approx(np.median(ya))
        assert row["ya_error_std_cm_max"] == pytest.approx(ya.max())
        assert row["ya_error_std_cm_sd"] == pytest.approx(np.std(ya, ddof=1))
        assert row["tip_settling_error_mm_p95"] == pytest.approx(np.percentile(tip, 95))
        assert row["ya_error_std_cm_sd"] > 0  # the seeds' plants and noise differ
        # each seed's mismatch factors are recorded with its runs, within +-30 %
        factors = [c["mismatch_screw_friction_n"] for c in runs]
        assert len(set(factors)) == 3 and all(0.7 <= f <= 1.3 for f in factors)
    table = (out / "table1.md").read_text()
    assert "## The paper's protocol" in table
    assert "| pid-paper-50 | 3 |" in table and " ± " in table.split("| pid-paper-50 | 3 |")[1]
    assert "Robustness over seeds" in (out / "robustness.md").read_text()
    assert (out / "robustness_ya_std.png").stat().st_size > 1000


@pytest.mark.slow
def test_scenarios_and_the_delay_unknown_mpc_run_over_the_link(tmp_path):
    text = TINY.replace(
        "[[controllers]]",
        '[[scenarios]]\nname = "jitter"\npreset = "jittery-250"\n\n'
        '[[controllers]]\nlabel = "mpc"\ndelays_ms = []\n\n'
        '[[controllers]]\nlabel = "mpc-live"\nname = "mpc"\ndelays_ms = []\n'
        "live_reference = true\n\n[[controllers]]",
        1,
    ).replace(
        'label = "open-loop"\ndelays_ms = [0]',
        'label = "open-loop"\ndelays_ms = [0]\nscenarios = []',
    )
    out, results = run(tmp_path, text)
    rows = {(r["controller"], r["scenario"]) for r in results["summary"]}
    assert {("mpc", "jitter"), ("mpc-live", "jitter"), ("pid-paper", "jitter")} <= rows
    assert all(r["n"] == 3 and r["failed"] == 0 for r in results["summary"])
    assert "## Over an uncertain link" in (out / "table1.md").read_text()


def test_a_scenario_only_study_reports_without_the_paper_figures(tmp_path):
    text = (
        TINY.replace("delays_ms = [50]", "delays_ms = []")
        .replace(
            "[[controllers]]",
            '[[scenarios]]\nname = "drift"\npreset = "drift-100-300"\n\n[[controllers]]',
            1,
        )
        .replace('label = "open-loop"\ndelays_ms = [0]', 'label = "open-loop"\ndelays_ms = []')
    )
    out, results = run(tmp_path, text)
    assert {(r["controller"], r["scenario"]) for r in results["summary"]} == {
        ("pid-paper", "drift"),
        ("open-loop", "drift"),
    }
    assert (out / "robustness_ya_std.png").exists() and not (
        out / "fig8_ya_trajectories.png"
    ).exists()


def test_a_run_with_a_hold_reports_table_1_over_the_sines_and_the_settling_error(tmp_path):
    from needlebot.experiment.assemble import hold_start, run_case
    from needlebot.experiment.spec import Case

    path = tmp_path / "exp.toml"
    path.write_text(TINY)
    cfg = load_experiment(path)
    result, log = run_case(cfg, Case("pid-paper", 50.0, seed=0), None)
    sines = log.t_s <= cfg.loop.duration_s - cfg.reference.hold_s + 1e-9
    assert sines.sum() == hold_start(cfg) + 1  # the sines' samples, the hold's first included
    err_cm = (log.reference_m[:, 1] - log.blocks_m[:, 1]) * 100
    assert result.metrics["ya_error_std_cm"] == pytest.approx(np.std(err_cm[sines], ddof=1))
    assert abs(result.metrics["ya_error_std_cm"] - np.std(err_cm, ddof=1)) > 1e-6
    tail = log.t_s >= cfg.loop.duration_s - cfg.reference.hold_s / 2 - 1e-9
    tip_err = np.linalg.norm(log.tip_m - cfg.geometry.forward(log.reference_m), axis=1)
    assert result.metrics["tip_settling_error_mm"] == pytest.approx(tip_err[tail].max() * 1e3)
    assert "tip_static_error_mm" not in result.metrics


def test_robustness_table_names_its_window_lead_in_and_the_learned_delay_start():
    from needlebot.experiment.robustness import robustness_markdown
    from needlebot.experiment.spec import ControllerSpec, ExperimentConfig, ReferenceSpec

    cfg = ExperimentConfig(
        name="t",
        controllers=(ControllerSpec(label="mpc", lead_in_s=0.5), ControllerSpec(label="pid")),
        seeds=(0, 1),
        reference=ReferenceSpec(kind="paper-sines", hold_s=1.0),
    )
    rows = [
        {"controller": c, "scenario": None, "delay_ms": 250.0, "n": 2, "failed": 0}
        | {f"ya_error_std_cm_{k}": 0.01 for k in ("median", "p95", "max")}
        | {"tip_settling_error_mm_p95": 0.1}
        for c in ("mpc", "pid")
    ]
    text = robustness_markdown(cfg, rows)
    assert f"over the {cfg.loop.duration_s - 1.0:g} s of sines only" in text
    assert "Settling tip error: the largest tip error from 0.5 to 1 s after the sines stop" in text
    assert "not a static error" in text and "static tip error" not in text.lower().replace(
        "not a static error", ""
    )
    assert "| mpc | constant 250 ms | 0.5 | learned, from 500 ms | 2 |" in text
    assert f"| pid | constant 250 ms | {cfg.loop.lead_in_s:g} | none | 2 |" in text
    assert "Lead-in: " in text and "0.5 s" in text
