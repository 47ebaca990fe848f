"""Shipped files by name, and what kind a TOML file is (experiment or tuning definition)."""

from __future__ import annotations

from pathlib import Path

import pytest

from needlebot.cli import main
from needlebot.core import resources
from needlebot.core.errors import UserError


def test_shipped_lists_separate_experiments_from_tuning_definitions() -> None:
    experiments = resources.shipped_experiments()
    tunings = resources.shipped_tunings()
    assert "paper_table1" in experiments and "step_reach" in experiments
    assert tunings == ["tune_mpc", "tune_pid"]
    assert not set(experiments) & set(tunings)


def test_the_kind_is_read_from_the_content_not_the_name(tmp_path: Path) -> None:
    tuning = tmp_path / "paper_like.toml"
    tuning.write_text('name = "x"\n[controller]\nname = "pid"\n')
    experiment = tmp_path / "tune_like.toml"
    experiment.write_text('name = "x"\n[[controllers]]\nlabel = "pid"\n')
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    assert resources.file_kind(tuning) == "tuning"
    assert resources.file_kind(experiment) == "experiment"
    assert resources.file_kind(broken) == "unknown"
    assert resources.experiment_file(experiment) == experiment
    assert resources.tuning_file(tuning) == tuning
    assert resources.experiment_file(broken) == broken  # its loader says what is wrong


def test_each_command_refuses_the_other_kind_in_one_line(capsys) -> None:
    assert main(["experiment", "tune_pid"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("tune_pid is a tuning definition: run needlebot tune tune_pid")
    assert len(err.splitlines()) == 1
    assert main(["tune", "paper_table1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "run needlebot experiment paper_table1" in err and len(err.splitlines()) == 1


def test_tuning_definitions_by_shipped_name() -> None:
    path = resources.tuning_file("tune_pid")
    assert path.name == "tune_pid.toml" and resources.tuning_file("tune_pid.toml") == path
    with pytest.raises(UserError) as err:
        resources.tuning_file("tune_pdi")
    assert "tune_pdi" in str(err.value) and "tune_mpc, tune_pid" in str(err.value)


def test_unknown_experiment_lists_only_experiments() -> None:
    with pytest.raises(UserError) as err:
        resources.experiment_file("nope")
    assert "paper_table1" in str(err.value) and "tune_pid" not in str(err.value)
