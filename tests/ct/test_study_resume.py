"""The CT study through the resumable runner: one file per job, resume, identical results."""

from __future__ import annotations

import json

import pytest

from needlebot.ct import study
from needlebot.ct.study import StudyConfig, run_study

#: Registration only, 3 mm slices, 2 mm pixels: a few seconds for the whole study.
TINY = StudyConfig(
    name="tiny-resume",
    kind="ct-targeting",
    placements=3,
    slice_mm=(3.0,),
    pixel_mm=2.0,
    controller="pid",
    jobs=1,
    scenarios=(),
)


@pytest.mark.slow
def test_an_interrupted_study_resumes_to_the_same_results(tmp_path, monkeypatch, capsys):
    whole = tmp_path / "whole"
    run_study(TINY, whole)
    assert "3 jobs: 3 run, 0 resumed, 0 failed" in capsys.readouterr().err
    assert sorted(p.name for p in (whole / "runs").glob("*.json")) == [
        "p0-s0-sl3.json",
        "p1-s0-sl3.json",
        "p2-s0-sl3.json",
    ]

    real = study.run_job
    calls = []

    def interrupted(job):
        calls.append(job.placement)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(job)

    part = tmp_path / "part"
    monkeypatch.setattr(study, "run_job", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_study(TINY, part)
    assert not (part / "results.json").exists()
    assert len(list((part / "runs").glob("p*-s*-sl*.json"))) == 2

    monkeypatch.setattr(study, "run_job", real)
    run_study(TINY, part)
    assert "3 jobs: 1 run, 2 resumed, 0 failed" in capsys.readouterr().err
    assert (part / "results.json").read_bytes() == (whole / "results.json").read_bytes()
    rows = json.loads((part / "results.json").read_text())["rows"]
    assert [r["placement"] for r in rows] == [0, 1, 2]
    assert all("ct_wall_s" not in r for r in rows)
    assert len(json.loads((part / "timing.json").read_text())["rows"]) == 3


def test_a_changed_study_input_is_computed_again(tmp_path, capsys):
    import dataclasses

    run_study(dataclasses.replace(TINY, placements=1), tmp_path)
    capsys.readouterr()
    run_study(dataclasses.replace(TINY, placements=1, pixel_mm=1.5), tmp_path)
    assert "1 jobs: 1 run, 0 resumed" in capsys.readouterr().err


@pytest.mark.slow
def test_a_failing_job_is_recorded_and_the_others_kept(tmp_path, monkeypatch):
    from needlebot.jobs.runner import JobsFailed

    real = study.run_job

    def second_fails(job):
        if job.placement == 1:
            raise ValueError("no markers found")
        return real(job)

    monkeypatch.setattr(study, "run_job", second_fails)
    with pytest.raises(JobsFailed, match="p1-s0-sl3: ValueError: no markers found"):
        run_study(TINY, tmp_path)
    assert (tmp_path / "runs" / "p1-s0-sl3.error.json").exists()
    assert (tmp_path / "runs" / "p0-s0-sl3.json").exists()
    assert (tmp_path / "runs" / "p2-s0-sl3.json").exists()


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    from needlebot.core.errors import UserError
    from needlebot.experiment.run import locked

    with locked(tmp_path), pytest.raises(UserError, match="in use by another needlebot run"):
        run_study(TINY, tmp_path)


def test_a_bad_cluster_is_refused_before_any_job(tmp_path):
    from needlebot.core.errors import UserError

    with pytest.raises(UserError):
        run_study(TINY, tmp_path, cluster="nowhere")
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_the_study_runs_on_a_local_dask_cluster_and_resumes_locally(tmp_path, capsys):
    import dataclasses

    one = dataclasses.replace(TINY, placements=2)
    run_study(one, tmp_path / "dask", cluster="local:1")
    run_study(one, tmp_path / "pool")
    assert (tmp_path / "dask" / "results.json").read_bytes() == (
        tmp_path / "pool" / "results.json"
    ).read_bytes()
    capsys.readouterr()
    run_study(one, tmp_path / "dask")
    assert "2 jobs: 0 run, 2 resumed" in capsys.readouterr().err
