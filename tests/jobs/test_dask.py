"""Cases on a real Dask cluster (the `dask_cluster` fixture: a scheduler and two workers on the
loopback). The results are those of the local pool byte for byte, a run resumes across the two,
and a worker killed mid-run has its case run again on the other one."""

from __future__ import annotations

import json
import textwrap
import threading
import time
from pathlib import Path

import pytest

from needlebot.core.errors import UserError
from needlebot.core.fingerprint import code_fingerprint
from needlebot.experiment.run import run_experiment
from needlebot.experiment.spec import load_experiment
from needlebot.jobs.executors import check_cluster
from tests.daskprocs import free_port, kill_dask

SMALL = textwrap.dedent(
    """
    name = "small-cluster"
    seed = 0
    seeds = [0, 1, 2, 3]
    delays_ms = [50]
    jobs = 2

    [loop]
    duration_s = 2.0

    [reference]
    kind = "paper-sines"
    hold_s = 0.5

    [mismatch]
    parameters = ["screw_friction_n", "carriage_mass_kg"]

    [[scenarios]]
    name = "jittery-250"
    preset = "jittery-250"

    [[controllers]]
    label = "pid-paper"
    delay_known = true
    scenarios = []

    [[controllers]]
    label = "pid"
    delays_ms = []

    [video]
    enabled = false
    """
)


#: A user's plug-in file, imported by this process only: the workers get it from the executor.
PLUGIN = textwrap.dedent(
    """
    import numpy as np

    from needlebot.controllers import register


    class DaskP:
        preview_steps = 1

        def __init__(self, context, kp=0.5):
            self.name, self.ctx, self.kp = "dask-p", context, kp

        def reset(self, measurement, u0_rad):
            pass

        def step(self, measurement, reference_m):
            r, y = reference_m[0], measurement.blocks_m
            u = (r + self.kp * (r - y)) / self.ctx.m_per_rad
            return np.clip(u, self.ctx.u_min_rad, self.ctx.u_max_rad)

        def stats(self):
            return {"kp": float(self.kp)}


    register("dask-p", lambda context, **settings: DaskP(context, **settings))
    """
)

PLUGIN_STUDY = textwrap.dedent(
    """
    name = "plugin-cluster"
    seed = 0
    seeds = [0, 1]
    delays_ms = [50]
    jobs = 1

    [loop]
    duration_s = 1.0

    [[controllers]]
    label = "dask-p"

    [video]
    enabled = false
    """
)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """(experiment file, the local pool's results.json bytes)."""
    folder = tmp_path_factory.mktemp("small")
    path = folder / "small.toml"
    path.write_text(SMALL)
    out = folder / "pool"
    run_experiment(load_experiment(path), out, video=False, progress=False, log=lambda m: None)
    return path, (out / "results.json").read_bytes()


def _run(path: Path, out: Path, cluster: str | None) -> bytes:
    cfg = load_experiment(path)
    run_experiment(cfg, out, video=False, progress=False, log=lambda m: None, cluster=cluster)
    return (out / "results.json").read_bytes()


def _summary(err: str) -> str:
    return next(line for line in err.splitlines() if " jobs: " in line)


@pytest.mark.slow
def test_cluster_results_equal_the_pools_and_resume_across_both(
    dask_cluster, small, tmp_path, capsys
) -> None:
    address, _ = dask_cluster
    path, pooled = small
    out = tmp_path / "out"
    assert _run(path, out, address) == pooled
    err = capsys.readouterr().err
    assert "8 run, 0 resumed" in _summary(err) and f"on Dask at {address}" in err
    timing = json.loads((out / "timing.json").read_text())
    assert timing["executor"] == f"Dask at {address}" and timing["workers"] == 2
    assert timing["simulated_s"] == pytest.approx(8 * 2.0)
    assert 0 < timing["efficiency"] < 1
    # the workers run this code (else refused), and the records say which: the command's
    records = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    assert len(records) == 8 and {r["code"] for r in records} == {code_fingerprint()}

    # a run cut short on the cluster (three cases lost) is finished by the local pool ...
    for key in ("pid_jittery-250_seed1", "pid-paper_50ms_seed0", "pid-paper_50ms_seed3"):
        (out / "runs" / f"{key}.json").unlink()
    assert _run(path, out, None) == pooled
    assert "5 resumed" in _summary(capsys.readouterr().err)
    # ... and a complete one is resumed whole by the cluster
    assert _run(path, out, address) == pooled
    err = capsys.readouterr().err
    assert "0 run, 8 resumed" in _summary(err) and "other code" not in err


@pytest.mark.slow
def test_a_plugin_controller_runs_on_the_workers(dask_cluster, tmp_path, monkeypatch) -> None:
    """A controller from a plug-in file this process imported runs on workers that never saw
    the file: the executor sends its source along."""
    from distributed import Client

    from needlebot.controllers import registry
    from needlebot.core import plugins

    address, _ = dask_cluster
    source = tmp_path / "nb_dask_plugin.py"
    source.write_text(PLUGIN)
    monkeypatch.setattr(plugins, "_LOADED", [])  # only this test's plug-in is handed on
    plugins.load_plugin(str(source))
    try:
        path = tmp_path / "plugin.toml"
        path.write_text(PLUGIN_STUDY)
        inline = _run(path, tmp_path / "inline", None)
        assert _run(path, tmp_path / "dask", address) == inline
        assert b'"kp": 0.5' in inline  # the plug-in's own stats: it ran
        with Client(address, timeout=30) as client:
            # a builtin, so that the call pickles by reference (this module is not on workers)
            where = "__import__('sys').modules['needlebot_plugin_nb_dask_plugin'].__file__"
            files = client.run(eval, where)
        # each worker imported its own copy of the source, not the file of this machine
        assert files and all("needlebot-plugins" in f and f != str(source) for f in files.values())
    finally:
        registry.unregister("dask-p")


@pytest.mark.slow
def test_a_worker_killed_mid_case_has_its_case_run_elsewhere(dask_cluster, small, tmp_path) -> None:
    """Runs last in this module: it leaves the cluster with one worker."""
    from distributed import Client

    address, workers = dask_cluster
    path, pooled = small
    out = tmp_path / "out"
    done: dict[str, object] = {}

    def run() -> None:
        try:
            done["bytes"] = _run(path, out, address)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            done["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    killed_key = None
    with Client(address, timeout=30) as client:
        deadline = time.monotonic() + 240
        while killed_key is None:
            assert time.monotonic() < deadline and thread.is_alive(), "no case started on w1"
            processing = client.processing()
            names = {
                addr: info["name"] for addr, info in client.scheduler_info(-1)["workers"].items()
            }
            busy = [keys for addr, keys in processing.items() if names.get(addr) == "w1"]
            if busy and busy[0] and (out / "runs").is_dir() and any((out / "runs").glob("*.json")):
                killed_key = busy[0][0]
                kill_dask(workers["w1"])  # the nanny and the worker, mid-case
            else:
                time.sleep(0.05)
    thread.join(timeout=300)
    assert not thread.is_alive() and "error" not in done, done.get("error")
    assert done["bytes"] == pooled
    case = str(killed_key).split("-", 1)[1].rsplit("-", 1)[0]  # needlebot-<case>-<token>
    assert (out / "runs" / f"{case}.json").exists()
    assert not list((out / "runs").glob("*.error.json"))


def test_cluster_option_is_checked() -> None:
    for good in (None, "local", "local:3", "tcp://10.0.0.5:8786", "tls://host:8786"):
        check_cluster(good)
    for bad, words in (
        ("localhost:8786", "scheduler address"),
        ("local:0", "1..256"),
        ("local:x", "local[:N]"),
        ("", "neither"),
    ):
        with pytest.raises(UserError, match=words.replace("[", r"\[").replace("]", r"\]")):
            check_cluster(bad)


def test_an_unreachable_scheduler_is_a_one_line_user_error(monkeypatch, tmp_path) -> None:
    from needlebot.jobs import cluster as dask_cluster
    from needlebot.jobs.runner import Job, run_jobs

    monkeypatch.setattr(dask_cluster, "CONNECT_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    with pytest.raises(UserError, match="cannot reach the Dask scheduler") as info:
        run_jobs([Job("a", 1)], _identity, tmp_path, cluster=address, progress=False)
    assert "\n" not in str(info.value)


def _identity(job) -> dict:
    return {"value": job.payload}
