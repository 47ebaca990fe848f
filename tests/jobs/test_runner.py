"""The job runner: order, parallel == inline, resume, failures, damaged files, workers that die
with their parent."""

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

from needlebot.core.config import stable_hash
from needlebot.jobs.runner import (
    ARRAYS_KEY,
    Job,
    JobsFailed,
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
    rng = np.random.default_rng([7, int(p.value)])
    return {
        "square": p.value**2,
        "noise": float(rng.normal()),
        "nan": float("nan"),
        "np_scalar": np.float64(p.value),
        ARRAYS_KEY: {"trace": np.arange(3) * p.value, "noise": rng.normal(size=4)},
    }


def seed_worker(job: Job) -> dict:
    return {"seed": int(job.payload)}


def sleep_worker(job: Job) -> dict:
    import time

    Path(job.payload).write_text(str(os.getpid()))
    time.sleep(60)
    return {}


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
    assert "stop.error.json" not in done  # an interrupt is not recorded as the job's failure
    for name in done:  # every file that exists is complete
        if name.endswith(".json"):
            json.loads((out / "runs" / name).read_text())
    assert no_temp_files(tmp_path)
    if n_jobs == 1:
        # in order: the jobs before the interrupt completed, the pending work was not started
        # (with two workers the job beside the interrupt may or may not have finished)
        assert "job-0.json" in done and "job-1.json" in done
        assert not (out / "runs/job-5.json").exists()


def test_damaged_stored_result_is_recomputed_with_a_warning(
    tmp_path: Path, calls: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    jobs = make_jobs(calls, n=3)
    run_jobs(jobs, square_worker, out, progress=False)
    npz = out / "runs/job-1.npz"
    npz.write_bytes(npz.read_bytes()[:40])  # truncated, as by a kill during a copy
    (out / "runs/job-2.json").write_text('{"key": "job-2", "res')
    capsys.readouterr()
    results = run_jobs(jobs, square_worker, out, progress=False)
    err = capsys.readouterr().err
    assert f"cannot read {npz}" in err and "job-2.json" in err
    assert calls_of(calls) == ["job-0", "job-1", "job-1", "job-2", "job-2"]
    assert [r["square"] for r in results] == [0.0, 1.0, 4.0]


def test_resume_key_is_the_key_data_not_the_payload(tmp_path: Path, calls: Path) -> None:
    out = tmp_path / "out"
    first = [Job("a", Payload(1.0, str(calls)), key_data={"value": 1.0})]
    run_jobs(first, square_worker, out, progress=False)
    # another payload field that does not determine the result: reused
    other = [Job("a", Payload(1.0, str(calls), fail=True), key_data={"value": 1.0})]
    assert run_jobs(other, square_worker, out, progress=False)[0]["square"] == 1.0
    assert calls_of(calls) == ["a"]
    record = json.loads((out / "runs/a.json").read_text())
    assert record["config"] == {"value": 1.0}
    assert record["config_hash"] == stable_hash({"value": 1.0})


def test_failure_message_is_one_line(tmp_path: Path, calls: Path) -> None:
    jobs = make_jobs(calls, n=6, fail=(0, 1, 2, 3, 4))
    with pytest.raises(JobsFailed) as info:
        run_jobs(jobs, square_worker, tmp_path, progress=False)
    text = str(info.value)
    assert "\n" not in text and "and 2 more" in text and text.startswith("5 of 6 jobs failed")


PARENT_SCRIPT = """
import sys, time
from pathlib import Path
sys.path.insert(0, {tests!r})
from needlebot.cli import _terminate_as_interrupt
import signal
from needlebot.jobs.runner import Job, run_jobs
from test_runner import sleep_worker
if __name__ == "__main__":
    signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    jobs = [Job(f"j{{i}}", str(Path({pids!r}) / f"{{i}}.pid")) for i in range(2)]
    try:
        run_jobs(jobs, sleep_worker, {out!r}, n_jobs=2, progress=False)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(130)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/status")
    return not (status.exists() and "State:\tZ" in status.read_text())


def _start_parent(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    import time

    pids = tmp_path / "pids"
    pids.mkdir()
    script = PARENT_SCRIPT.format(
        tests=str(Path(__file__).parent), pids=str(pids), out=str(tmp_path / "out")
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(list(pids.iterdir())) < 2:
        assert time.monotonic() < deadline, "workers did not start"
        time.sleep(0.1)
    time.sleep(0.2)
    return proc, [int(p.read_text()) for p in pids.iterdir()]


def _wait_gone(pids: list[int], timeout_s: float) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.1)
    return False


@pytest.mark.slow
def test_sigterm_stops_the_workers_like_ctrl_c(tmp_path: Path) -> None:
    import signal

    proc, workers = _start_parent(tmp_path)
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "interrupted" in stdout
    assert _wait_gone(workers, 10)


@pytest.mark.slow
def test_workers_do_not_outlive_a_killed_parent(tmp_path: Path) -> None:
    import signal

    proc, workers = _start_parent(tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert _wait_gone(workers, 15)


def test_bad_jobs_are_rejected(tmp_path: Path, calls: Path) -> None:
    with pytest.raises(ValueError, match="duplicate job keys: a"):
        run_jobs([Job("a", 1), Job("a", 2)], seed_worker, tmp_path, progress=False)
    with pytest.raises(ValueError, match="must match"):
        Job("../x", 1)
    with pytest.raises(ValueError, match="cannot be pickled"):
        run_jobs(make_jobs(calls), lambda job: {}, tmp_path, n_jobs=2, progress=False)


def test_a_worker_limits_every_blas_to_one_thread_scipy_included() -> None:
    # scipy's own OpenBLAS is loaded with scipy.linalg; in a fresh process (as a worker is) the
    # limit must reach it too, whenever the case imports scipy
    code = (
        "import numpy\n"
        "from needlebot.jobs.pool import single_threaded_blas\n"
        "single_threaded_blas()\n"
        "import scipy.linalg\n"
        "from threadpoolctl import threadpool_info\n"
        "print([i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    threads = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(threads) >= 1 and set(threads) == {1}, threads
