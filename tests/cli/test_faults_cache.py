"""The model cache: a cache folder that cannot be written (a file in the way, a read-only
filesystem) is skipped with a warning on stderr; a stored model that parses but cannot be used
(an unstable pole, an absurd gain) is identified again like a truncated one."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from needlebot.core.fingerprint import code_fingerprint
from needlebot.experiment.modelstore import (
    CACHE_ENV,
    MODEL_FILE,
    SUMMARY_FILE,
    ModelInputs,
    cache_dir,
    cached_model,
    load_stored,
    model_problem,
)
from needlebot.identification.pipeline import IdentificationParams
from needlebot.plant import PlantParams
from tests.cli.conftest import cli, files_under
from tests.conftest import surrogate_plant_model

M_PER_RAD = PlantParams().m_per_rad
#: A short identification (the shortest ``identify --duration`` takes), so the tests are quick.
QUICK = ModelInputs(identification=dataclasses.replace(IdentificationParams(), duration_s=5.0))


def _store(folder: Path, model_dict: dict, key: str = "k", code: str | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / MODEL_FILE).write_text(json.dumps(model_dict))
    record = {"key": key, "code": code or code_fingerprint(), "summary": {}}
    (folder / SUMMARY_FILE).write_text(json.dumps(record))


def _tampered(change) -> dict:
    data = surrogate_plant_model().to_dict()
    change(data["axes"]["x_a"])
    return data


def test_a_good_stored_model_is_reused(tmp_path, capsys):
    _store(tmp_path, surrogate_plant_model().to_dict())
    assert load_stored(tmp_path, "k", print, M_PER_RAD) is not None
    assert capsys.readouterr().err == ""


def test_a_model_identified_by_other_code_is_identified_again(tmp_path):
    _store(tmp_path, surrogate_plant_model().to_dict(), code="0" * 64)
    said: list[str] = []
    assert load_stored(tmp_path, "k", said.append, M_PER_RAD) is None
    assert said == [
        f"identification: the model stored in {tmp_path} was identified by other code "
        "(needlebot sources or numerical libraries differ): identifying again"
    ]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda ax: ax.__setitem__("a", [-5.0] + ax["a"][1:]), "unstable pole"),
        (lambda ax: ax.__setitem__("b", [1e300]), "static gain"),
    ],
    ids=["unstable-pole", "absurd-b"],
)
def test_an_unusable_stored_model_is_identified_again(change, needle, tmp_path, capsys):
    _store(tmp_path, _tampered(change))
    assert load_stored(tmp_path, "k", print, M_PER_RAD) is None
    captured = capsys.readouterr()
    assert captured.out == ""  # warnings go to stderr
    assert needle in captured.err and str(tmp_path / MODEL_FILE) in captured.err
    assert "identifying again" in captured.err


def test_a_truncated_stored_model_is_identified_again(tmp_path, capsys):
    _store(tmp_path, {})
    (tmp_path / MODEL_FILE).write_text('{"axes": [')
    assert load_stored(tmp_path, "k", print, M_PER_RAD) is None
    assert "identifying again" in capsys.readouterr().err


def test_model_problem_accepts_the_identified_kind_of_model():
    assert model_problem(surrogate_plant_model(), M_PER_RAD) is None


@pytest.mark.slow
def test_a_cache_that_is_a_file_is_skipped_with_a_warning(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "cache-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(CACHE_ENV, str(blocker))
    model = cached_model(QUICK, log=lambda msg: None)
    assert len(model.axes) == 4
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and "identifying without a cache" in captured.err
    assert blocker.read_text() == "not a folder"


@pytest.mark.slow
def test_a_read_only_cache_is_skipped_with_a_warning(readonly_dir, monkeypatch, capsys):
    monkeypatch.setenv(CACHE_ENV, str(readonly_dir))
    model = cached_model(QUICK, log=lambda msg: None)
    assert len(model.axes) == 4
    assert "read-only" in capsys.readouterr().err
    assert files_under(readonly_dir) == []


@pytest.mark.slow
def test_a_read_only_cache_holding_the_model_is_still_read(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    model = cached_model(QUICK, log=lambda msg: None)
    folder = cache_dir(QUICK.key())
    for path in (folder, *folder.iterdir()):
        path.chmod(0o555 if path.is_dir() else 0o444)
    capsys.readouterr()
    again = cached_model(QUICK, log=lambda msg: None)
    assert again.to_dict() == model.to_dict()
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_reach_with_a_cache_that_is_a_file_runs_and_warns_on_stderr(tmp_path):
    blocker = tmp_path / "cache-file"
    blocker.write_text("x")
    proc = cli(
        "reach",
        "--tip-mm=2,0,-50",
        "--duration-s",
        "0.1",
        "--json",
        cwd=tmp_path,
        env={CACHE_ENV: str(blocker)},
        timeout_s=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert [line for line in proc.stderr.splitlines() if "warning" in line] == [
        line for line in proc.stderr.splitlines() if "identifying without a cache" in line
    ]
    assert json.loads(proc.stdout)["controller"] == "mpc"
