"""The CT error-budget study: its files, its summary, one small run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from needlebot.core import resources
from needlebot.core.tomllines import ConfigError
from needlebot.ct.study import StudyConfig, is_study_file, jobs_of, load_study, summarise

REPO = Path(__file__).resolve().parents[2]


def test_shipped_study_files_load_and_are_experiments():
    for name in ("ct_targeting", "ct_targeting_20", "ct_registration"):
        path = REPO / "experiments" / f"{name}.toml"
        assert is_study_file(path) and resources.file_kind(path) == "experiment"
        cfg = load_study(path)
        assert cfg.name == name
    cfg = load_study(REPO / "experiments" / "ct_targeting.toml")
    assert cfg.slice_mm == (0.6, 1.0, 3.0) and [s.name for s in cfg.scenarios] == [
        "none",
        "jittery-250",
    ]
    assert len(jobs_of(cfg)) == cfg.placements * len(cfg.slice_mm) * len(cfg.seeds)
    assert load_study(REPO / "experiments" / "ct_registration.toml").scenarios == ()


def test_a_bad_study_file_names_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nkind = "ct-targeting"\nslice_mm = [9.0]\n')
    with pytest.raises(ConfigError, match="slice_mm"):
        load_study(bad)


def test_summary_medians_and_p95():
    rows = []
    for i in range(20):
        rows.append(
            {
                "slice_mm": 1.0,
                "link": "none",
                "error_true_mm": float(i),
                "registration_mm": 1.0,
                "control_mm": 0.0,
                "imaging_mm": 2.0,
                "error_image_mm": float(i) + 1,
                "image_minus_true_mm": 1.0,
                "tre_actual_mm": 0.1,
                "tre_predicted_mm": 0.2,
                "fre_mm": 0.3,
            }
        )
    (entry,) = summarise(rows)
    assert entry["n"] == 20
    assert entry["error_true_mm"]["median"] == pytest.approx(9.5)
    assert entry["error_true_mm"]["p95"] == pytest.approx(18.05)
    assert entry["tre_predicted_mean_mm"] == pytest.approx(0.2)


@pytest.mark.slow
def test_a_small_study_runs_and_writes_its_report(tmp_path):
    from needlebot.ct.study import Scenario, run_study

    cfg = StudyConfig(
        name="tiny",
        kind="ct-targeting",
        placements=1,
        slice_mm=(3.0,),
        controller="pid",
        jobs=1,
        scenarios=(Scenario("none"),),
    )
    result = run_study(cfg, tmp_path)
    (row,) = result["rows"]
    assert row["error_true_mm"] < 0.6 and row["tre_actual_mm"] < 0.5
    assert json.loads((tmp_path / "results.json").read_text())["summary"][0]["n"] == 1
    assert "| 3 | none | 1 |" in (tmp_path / "ct_targeting.md").read_text()
    assert (tmp_path / "ct_targeting.png").stat().st_size > 1000
