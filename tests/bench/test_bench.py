"""``needlebot bench``: the benchmark functions run (a few steps, a surrogate model) and return the
documented keys with finite positive figures. Speeds are not asserted (not a timed test)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from needlebot.bench import report as bench_report
from needlebot.bench import suite as bench
from needlebot.cli import main
from needlebot.identification.arx import ARXModel, PlantModel
from needlebot.plant import PlantParams

TS = 0.01


def surrogate_model() -> PlantModel:
    """A 2nd-order ARX per axis (poles 0.3, 0.1, nk = 1) with the plant's static gain, so that
    the tests need no identification run."""
    a = np.array([-0.4, 0.03])
    gain = PlantParams().m_per_rad
    ax = ARXModel(a=a, b=np.array([gain * (1 + a.sum())]), nk=1, ts_s=TS)
    return PlantModel(axes=(ax,) * 4, ts_s=TS)


TINY = bench.BenchParams(
    steps=25,
    naive_steps=12,
    warmup_steps=2,
    realtime_duration_s=0.1,
    realtime_repeats=1,
    qp_heavy_max_motor_speed_rad_s=50.0,
    backends=("daqp", "osqp", "qpsolvers:does-not-exist"),
    cli_start_runs=2,
)


@pytest.fixture(scope="module")
def result() -> dict:
    return bench.run_bench(TINY, model=surrogate_model(), log=lambda msg: None, render=False)


def _positive(x) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0


def test_documented_keys_finite_positive(result):
    for key in ("mpc_step_us", "naive_step_us", "realtime_factor", "machine"):
        assert key in result
    assert set(result["mpc_step_us"]) == {"daqp", "osqp"}
    for stats in [*result["mpc_step_us"].values(), result["naive_step_us"]]:
        assert set(stats) == {"median", "p99", "max"}
        assert all(_positive(v) for v in stats.values())
        assert stats["median"] <= stats["p99"] <= stats["max"]
    assert set(result["realtime_factor"]) == {"physics_only", "mpc", "pid"}
    assert all(_positive(v) for v in result["realtime_factor"].values())
    assert isinstance(result["machine"], str) and "cores" in result["machine"]
    heavy = result["mpc_step_us_qp_heavy"]
    assert set(heavy) == {"daqp", "osqp"}
    assert all(h["constrained_fraction"] > 0.5 for h in heavy.values())  # QPs solved there
    json.loads(json.dumps(result))  # one plain JSON object


def test_step_counts_and_bound_activity(result):
    d = result["mpc_details"]["daqp"]
    assert d["steps"] == TINY.steps
    assert result["naive_details"]["steps"] == TINY.naive_steps
    # the run starts away from the reference: the first moves hit the Δu bound
    assert 0 < d["first_move_at_du_bound_fraction"] <= 1
    assert 0 < d["constrained_fraction"] <= 1
    assert d["fallbacks"] == 0
    # both back ends solve the same QPs: the closed loops agree to solver tolerance
    assert result["mpc_details"]["osqp"]["max_command_diff_rad"] < 1e-4


def test_failing_backend_is_skipped_with_reason(result):
    assert "qpsolvers:does-not-exist" in result["skipped_backends"]
    assert "does-not-exist" in result["skipped_backends"]["qpsolvers:does-not-exist"]


def test_physics_only_is_measured_in_the_same_run(result):
    rt, details = result["realtime_factor"], result["realtime_details"]
    assert len(details["physics_only"]["factors"]) == TINY.realtime_repeats
    assert details["physics_only"]["factor"] == rt["physics_only"]
    assert details["mpc_vs_physics_only"] == pytest.approx(rt["mpc"] / rt["physics_only"])


def test_targets_judge_the_figures(result):
    t = result["targets"]
    assert set(t) == {
        "median_us",
        "p99_us",
        "speedup_vs_naive",
        "realtime_factor_mpc",
        "mpc_vs_physics_only_cpu",
        "render_fps",
        "cli_start_s",
    }
    for start_s, met in ((0.31, False), (0.29, True)):
        assert bench_report.targets(dict(result, cli_start_s=start_s))["cli_start_s"]["met"] is met
    assert t["render_fps"] == {"met": False, "value": None, "target": ">= 60"}  # not rendered
    for ratio, met in ((0.69, False), (0.71, True)):
        fake = dict(result, realtime_details={**result["realtime_details"]})
        fake["realtime_details"]["mpc_vs_physics_only_cpu"] = ratio
        assert bench_report.targets(fake)["mpc_vs_physics_only_cpu"]["met"] is met


def test_report_shows_the_measured_figures(result):
    text = bench.format_report(result)
    rt = result["realtime_details"]
    assert f"physics only {rt['physics_only']['factor']:.1f}x" in text
    assert f"({rt['mpc_vs_physics_only']:.2f} of the physics)" in text
    for backend, stats in result["mpc_step_us"].items():
        row = next(line for line in text.splitlines() if line.startswith(backend + " "))
        assert f"{stats['median']:.1f}" in row
    assert "render: not measured (--no-render)" in text


def test_summarise_us():
    s = bench.summarise_us(np.array([1e-6, 2e-6, 3e-6]))
    assert s["median"] == pytest.approx(2.0) and s["max"] == pytest.approx(3.0)
    with pytest.raises(bench.BenchError):
        bench.summarise_us(np.array([]))


def test_bad_parameters():
    with pytest.raises(bench.BenchError, match="steps"):
        bench.BenchParams(steps=1)
    with pytest.raises(bench.BenchError, match="start_offset_m"):
        bench.BenchParams(start_offset_m=(0.0, 0.0))


def test_cli_unknown_backend_exits_2(capsys):
    assert main(["bench", "--backends", "nope"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and len(err.strip().splitlines()) == 1


def test_physics_and_render_measurements():
    phys = bench.physics_speed(n_steps=2000)
    assert phys["steps_per_s"] > 0 and phys["steps_per_s_single"] > 0
    assert bench.kinematics_agreement(n_poses=3) < 1e-5  # the tip site sits on forward(q)
    rd = bench.render_fps(n_frames=2, width=160, height=120)
    if rd["fps"] is None:
        assert not os.environ.get("CI"), rd["skipped"]
        pytest.skip(rd["skipped"])
    assert rd["fps"] > 0 and rd["fps_mean"] > 0 and rd["width"] == 160 and rd["camera"] == "robot"


def test_render_fps_without_gl_is_null_with_the_reason(monkeypatch):
    import needlebot.render as render

    def no_gl(*args, **kwargs):
        raise render.GLBackendError("no GL back end works here")

    monkeypatch.setattr(render, "FrameRenderer", no_gl)
    rd = bench.render_fps(n_frames=2)
    assert rd["fps"] is None and "no GL back end works here" in rd["skipped"]


def test_the_realtime_rounds_run_on_one_cpu_and_the_affinity_comes_back(result):
    before = os.sched_getaffinity(0)
    with bench.pinned_to_one_cpu() as cpu:
        assert os.sched_getaffinity(0) == {cpu}
    assert os.sched_getaffinity(0) == before
    assert result["realtime_details"]["physics_only"]["pinned_cpu"] in before


def test_the_command_line_start_is_measured(result):
    cs = result["cli_start"]
    assert cs["runs"] == 2 and result["cli_start_s"] == cs["median_s"]
    assert 0 < cs["min_s"] <= cs["median_s"] <= cs["max_s"] < 30.0
    assert 0 < cs["cpu_median_s"]
    assert result["targets"]["cli_start_s"]["value"] == cs["median_s"]
    assert "command line start" in bench.format_report(result)
