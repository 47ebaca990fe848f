"""A stored result carries the fingerprint of the code that computed it: resume reuses it under
the same code and recomputes, saying so in one line, a result of other code; results may leave
their arrays on disk, read one job at a time."""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path

import numpy as np
import pytest

from needlebot.core.fingerprint import code_fingerprint
from needlebot.jobs import records
from needlebot.jobs.records import ARRAYS_KEY, load_arrays
from needlebot.jobs.runner import Job, run_jobs_report

OTHER_CODE = "resume: {n} stored results were computed by other code"


def counting_worker(job: Job) -> dict:
    """Records each call as a file in the payload's folder; one array per job."""
    Path(job.payload, f"{job.key}.{uuid.uuid4().hex}").touch()
    return {"length": len(job.key), ARRAYS_KEY: {"trace": np.arange(4.0) * len(job.key)}}


@pytest.fixture()
def calls(tmp_path: Path) -> Path:
    path = tmp_path / "calls"
    path.mkdir()
    return path


def jobs_of(calls: Path, n: int = 3) -> list[Job]:
    return [Job(f"job-{'x' * i}", str(calls), key_data={"i": i}) for i in range(n)]


def called(calls: Path) -> list[str]:
    return sorted(name.split(".")[0] for name in os.listdir(calls))


def test_a_record_carries_this_codes_fingerprint_and_is_reused(tmp_path, calls, capsys):
    out = tmp_path / "out"
    run_jobs_report(jobs_of(calls), counting_worker, out, progress=False)
    record = json.loads((out / "runs/job-x.json").read_text())
    assert record["code"] == code_fingerprint() and len(record["code"]) == 64
    capsys.readouterr()
    again = run_jobs_report(jobs_of(calls), counting_worker, out, progress=False)
    assert called(calls) == ["job-", "job-x", "job-xx"]  # nothing computed again
    assert again.ran == [] and again.other_code == []
    assert "other code" not in capsys.readouterr().err


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_a_result_of_other_code_is_recomputed_and_said_in_one_line(tmp_path, calls, capsys, n_jobs):
    out = tmp_path / "out"
    run_jobs_report(jobs_of(calls), counting_worker, out, progress=False)
    path = out / "runs/job-x.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "code": "0" * 64}))
    older = out / "runs/job-xx.json"  # written by a needlebot that recorded no code
    record = json.loads(older.read_text())
    del record["code"]
    older.write_text(json.dumps(record))
    capsys.readouterr()
    report = run_jobs_report(
        jobs_of(calls), counting_worker, out, n_jobs=n_jobs, progress=False, desc="study"
    )
    assert called(calls) == ["job-", "job-x", "job-x", "job-xx", "job-xx"]
    assert report.other_code == ["job-x", "job-xx"] and report.ran == ["job-x", "job-xx"]
    lines = [line for line in capsys.readouterr().err.splitlines() if "other code" in line]
    assert lines == [
        "study: " + OTHER_CODE.format(n=2) + " (needlebot sources or numerical libraries "
        "differ): recomputing them"
    ]
    assert json.loads(path.read_text())["code"] == code_fingerprint()
    assert json.loads(older.read_text())["code"] == code_fingerprint()


def test_a_code_change_recomputes_every_stored_result(tmp_path, calls, capsys, monkeypatch):
    out = tmp_path / "out"
    run_jobs_report(jobs_of(calls), counting_worker, out, progress=False)
    monkeypatch.setattr(records, "code_fingerprint", lambda: "f" * 64)  # as after an edit
    capsys.readouterr()
    report = run_jobs_report(jobs_of(calls), counting_worker, out, progress=False)
    assert len(called(calls)) == 6 and len(report.other_code) == 3
    assert OTHER_CODE.format(n=3) in capsys.readouterr().err
    run_jobs_report(jobs_of(calls), counting_worker, out, resume=False, progress=False)
    assert "other code" not in capsys.readouterr().err  # nothing resumed, nothing to say


def test_results_without_arrays_leave_them_on_disk(tmp_path, calls):
    out = tmp_path / "out"
    jobs = jobs_of(calls) + [Job("bare", None)]
    report = run_jobs_report(jobs[:3], counting_worker, out, progress=False, arrays=False)
    assert all(ARRAYS_KEY not in r for r in report.results)
    assert [r["length"] for r in report.results] == [4, 5, 6]
    np.testing.assert_array_equal(load_arrays(out / "runs", "job-xx")["trace"], [0, 6, 12, 18])
    (out / "runs/bare.json").write_text(json.dumps({"key": "bare", "arrays": None, "result": {}}))
    assert load_arrays(out / "runs", "bare") == {}
    (out / "runs/job-x.npz").unlink()
    with pytest.raises(OSError):
        load_arrays(out / "runs", "job-x")
