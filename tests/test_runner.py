"""The job runner: order, parallel == inline, resume, failures, atomic files, seeds."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from needlebot.config import stable_hash
from needlebot.runner import (
    ARRAYS_KEY,
    Job,
    JobsFailed,
    atomic_savez,
    atomic_write_json,
    atomic_write_text,
    derive_seed,
    load_result,
    run_jobs,
)


@dataclass(frozen=True)
class Payload:
    value: float
    calls_dir: str
    fail: bool = False
    interrupt: bool = False


def square_worker(job: Job) -> dict:
    """Records each call as a file (workers run in other processes), returns seeded numbers."""
    p: Payload = job.payload
    Path(p.calls_dir, f"{job.key}.{uuid.uuid4().hex}").touch()
    if p.interrupt:
        raise KeyboardInterrupt
    if p.fail:
        raise ValueError(f"bad value {p.value}\nsecond line")
    rng = np.random.default_rng(derive_seed(7, job.key))
    return {
        "square": p.value**2,
        "noise": float(rng.normal()),
        "nan": float("nan"),
        "np_scalar": np.float64(p.value),
        ARRAYS_KEY: {"trace": np.arange(3) * p.value, "noise": rng.normal(size=4)},
    }


def seed_worker(job: Job) -> dict:
    return {"seed": derive_seed(*job.payload)}


def make_jobs(calls: Path, n: int = 4, fail: tuple[int, ...] = ()) -> list[Job]:
    return [Job(f"job-{i}", Payload(float(i), str(calls), fail=i in fail)) for i in range(n)]


def calls_of(calls: Path) -> list[str]:
    return sorted(name.split(".")[0] for name in os.listdir(calls))


@pytest.fixture()
def calls(tmp_path: Path) -> Path:
    path = tmp_path / "calls"
    path.mkdir()
    return path


def no_temp_files(root: Path) -> bool:
    return not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def test_inline_results_in_order_with_arrays(tmp_path: Path, calls: Path) -> None:
    jobs = make_jobs(calls)
    results = run_jobs(jobs, square_worker, tmp_path / "out", progress=False)
    assert [r["square"] for r in results] == [0.0, 1.0, 4.0, 9.0]
    assert results[2]["nan"] is None  # NaN is stored (and returned) as null
    assert results[3]["np_scalar"] == 3.0
    np.testing.assert_array_equal(results[3][ARRAYS_KEY]["trace"], [0.0, 3.0, 6.0])
    record = json.loads((tmp_path / "out/runs/job-1.json").read_text())
    assert record["config_hash"] == stable_hash(jobs[1].payload)
    assert record["config"]["value"] == 1.0 and record["arrays"] == ["trace", "noise"]
    assert (tmp_path / "out/runs/job-1.npz").exists()
    assert no_temp_files(tmp_path)


def test_parallel_equals_inline(tmp_path: Path, calls: Path) -> None:
    jobs = make_jobs(calls, n=5)
    inline = run_jobs(jobs, square_worker, tmp_path / "a", n_jobs=1, progress=False)
    parallel = run_jobs(jobs, square_worker, tmp_path / "b", n_jobs=2, progress=False)
    assert [r["square"] for r in parallel] == [0.0, 1.0, 4.0, 9.0, 16.0]
    for a, b in zip(inline, parallel, strict=True):
        arrays_a, arrays_b = a.pop(ARRAYS_KEY), b.pop(ARRAYS_KEY)
        assert a == b
        for name in arrays_a:
            np.testing.assert_array_equal(arrays_a[name], arrays_b[name])
    assert no_temp_files(tmp_path)


def test_resume_skips_done_and_recomputes_changed(tmp_path: Path, calls: Path) -> None:
    out = tmp_path / "out"
    jobs = make_jobs(calls, n=3)
    first = run_jobs(jobs, square_worker, out, n_jobs=2, progress=False)
    assert calls_of(calls) == ["job-0", "job-1", "job-2"]

    again = run_jobs(jobs, square_worker, out, n_jobs=2, progress=False)
    assert calls_of(calls) == ["job-0", "job-1", "job-2"]  # nothing recomputed
    assert [r["noise"] for r in again] == [r["noise"] for r in first]

    changed = [jobs[0], Job("job-1", Payload(10.0, str(calls))), jobs[2]]
    (out / "runs/job-2.json").unlink()  # as if interrupted before job-2 finished
    results = run_jobs(changed, square_worker, out, n_jobs=2, progress=False)
    assert calls_of(calls) == ["job-0", "job-1", "job-1", "job-2", "job-2"]
    assert [r["square"] for r in results] == [0.0, 100.0, 4.0]

    run_jobs(changed, square_worker, out, resume=False, progress=False)
    assert len(calls_of(calls)) == 8


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_failing_job_is_recorded_and_others_complete(
    tmp_path: Path, calls: Path, n_jobs: int
) -> None:
    out = tmp_path / "out"
    jobs = make_jobs(calls, n=4, fail=(1, 2))
    with pytest.raises(JobsFailed) as info:
        run_jobs(jobs, square_worker, out, n_jobs=n_jobs, progress=False)
    err = info.value
    assert err.failures == {
        "job-1": "ValueError: bad value 1.0",
        "job-2": "ValueError: bad value 2.0",
    }
    assert "job-1: ValueError: bad value 1.0" in str(err)
    assert [r and r["square"] for r in err.results] == [0.0, None, None, 9.0]
    record = json.loads((out / "runs/job-1.error.json").read_text())
    assert record["type"] == "ValueError" and record["message"] == "bad value 1.0\nsecond line"
    assert "square_worker" in record["traceback"]
    assert not (out / "runs/job-1.json").exists() and (out / "runs/job-3.json").exists()

    fixed = [Job(j.key, Payload(j.payload.value, str(calls))) for j in jobs]
    results = run_jobs(fixed, square_worker, out, n_jobs=n_jobs, progress=False)
    assert [r["square"] for r in results] == [0.0, 1.0, 4.0, 9.0]
    assert not (out / "runs/job-1.error.json").exists()
    assert calls_of(calls).count("job-0") == 1


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_interrupt_keeps_completed_files_and_reraises(
    tmp_path: Path, calls: Path, n_jobs: int
) -> None:
    out = tmp_path / "out"
    jobs = make_jobs(calls, n=2) + [Job("stop", Payload(0.0, str(calls), interrupt=True))]
    jobs += make_jobs(calls, n=6)[2:]
    with pytest.raises(KeyboardInterrupt):
        run_jobs(jobs, square_worker, out, n_jobs=n_jobs, progress=False)
    done = sorted(p.name for p in (out / "runs").iterdir())
    assert "job-0.json" in done and "stop.error.json" not in done
    for name in done:  # every file that exists is complete
        if name.endswith(".json"):
            json.loads((out / "runs" / name).read_text())
    assert no_temp_files(tmp_path)
    if n_jobs == 1:
        assert not (out / "runs/job-5.json").exists()  # pending work was not started


def test_atomic_writers(tmp_path: Path) -> None:
    atomic_write_text(tmp_path / "sub/a.txt", "hello")
    atomic_write_json(
        tmp_path / "b.json", {"x": np.arange(2), "y": np.float32(0.5), "z": (float("inf"), 1)}
    )
    atomic_savez(tmp_path / "c.npz", q=np.eye(2))
    assert (tmp_path / "sub/a.txt").read_text() == "hello"
    assert json.loads((tmp_path / "b.json").read_text()) == {"x": [0, 1], "y": 0.5, "z": [None, 1]}
    with np.load(tmp_path / "c.npz") as npz:
        np.testing.assert_array_equal(npz["q"], np.eye(2))
    with pytest.raises(TypeError):
        atomic_write_json(tmp_path / "d.json", {"x": object()})
    assert not (tmp_path / "d.json").exists()
    assert no_temp_files(tmp_path)
    assert load_result(tmp_path, "missing") is None


def test_derive_seed_stable_across_processes_and_distinct(tmp_path: Path) -> None:
    labels = [
        (1, "mpc", 250),
        (1, "mpc", 50),
        (1, "pid", 250),
        (2, "mpc", 250),
        (1, "1"),
        (1, 1),
        (1,),
    ]
    seeds = [derive_seed(*args) for args in labels]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= s < 2**63 for s in seeds)
    jobs = [Job(f"s{i}", args) for i, args in enumerate(labels)]
    results = run_jobs(jobs, seed_worker, tmp_path, n_jobs=2, progress=False)
    assert [r["seed"] for r in results] == seeds
    # and in a fresh interpreter with a different hash seed
    code = "from needlebot.runner import derive_seed; print(derive_seed(1, 'mpc', 250))"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert int(out.stdout) == seeds[0]
    with pytest.raises(ValueError):
        derive_seed(-1, "a")
    with pytest.raises(ValueError):
        derive_seed(1, 1.5)  # type: ignore[arg-type]


def test_bad_jobs_are_rejected(tmp_path: Path, calls: Path) -> None:
    with pytest.raises(ValueError, match="duplicate job keys: a"):
        run_jobs([Job("a", 1), Job("a", 2)], seed_worker, tmp_path, progress=False)
    with pytest.raises(ValueError, match="must match"):
        Job("../x", 1)
    with pytest.raises(ValueError, match="cannot be pickled"):
        run_jobs(make_jobs(calls), lambda job: {}, tmp_path, n_jobs=2, progress=False)
