"""``needlebot reach``: the JSON report, the human summary, bad input (exit 2, one line on stderr,
no traceback), in-process and as a subprocess, and the --video MP4."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import imageio
import numpy as np
import pytest

from needlebot.cli import main
from needlebot.experiment.modelstore import CACHE_ENV
from needlebot.kinematics import Geometry

REQUIRED_KEYS = ("target_m", "tip_m", "error_m", "q_m", "settle_time_s", "controller", "delay_ms")
TOLERANCE_M = 0.05e-3
#: physics tip vs forward(q of the simulated carriages) at rest (the foundation issue's bound)
KINEMATICS_TOL_M = 0.01e-3


@pytest.fixture(autouse=True)
def cache(model_cache):
    return model_cache


def target_mm(seed: int) -> tuple[float, float, float]:
    """A tip target (mm) away from the axis: the tip of a random admissible q."""
    g = Geometry()
    q = np.random.default_rng(seed).uniform(-0.9, 0.9, 4) * g.q_max
    return tuple(float(v) for v in g.forward(q) * 1e3)


def tip_arg(tip_mm) -> str:
    return "--tip-mm=" + ",".join(f"{v:.4f}" for v in tip_mm)


def reach_json(capsys, *argv: str) -> dict:
    rc = main(["reach", *argv, "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    lines = out.out.strip().splitlines()
    assert len(lines) == 1, out.out  # one JSON object, nothing else on stdout
    return json.loads(lines[0])


@pytest.mark.parametrize(
    "controller,delay_ms,duration_s", [("mpc", 0, 1.5), ("mpc", 250, 2.0), ("pid", 0, 1.5)]
)
def test_json_report(capsys, controller, delay_ms, duration_s):
    tip = target_mm(seed=21)
    res = reach_json(
        capsys,
        tip_arg(tip),
        f"--controller={controller}",
        f"--delay-ms={delay_ms}",
        f"--duration-s={duration_s}",
    )
    for key in REQUIRED_KEYS:
        assert key in res, key
    assert res["controller"] == controller and res["delay_ms"] == delay_ms
    target = np.asarray(res["target_m"])
    np.testing.assert_allclose(target, np.round(tip, 4) * 1e-3, rtol=0, atol=1e-12)
    tip_m, q_m = np.asarray(res["tip_m"]), np.asarray(res["q_m"])
    assert tip_m.shape == (3,) and q_m.shape == (4,)
    # the tip is where we asked for it (the target as typed, not as the CLI reports it)
    assert np.abs(tip_m - np.asarray(tip) * 1e-3).max() < TOLERANCE_M
    assert res["error_m"] < TOLERANCE_M
    # the reported tip is the physics tip of the reported carriages
    assert np.linalg.norm(Geometry().forward(q_m) - tip_m) < KINEMATICS_TOL_M
    # the tip could not settle before the first command arrived
    assert delay_ms * 1e-3 < res["settle_time_s"] < duration_s
    assert res["stopped_early"] is None


def test_json_report_over_a_jittery_lossy_link(capsys):
    tip = target_mm(seed=23)
    res = reach_json(
        capsys, tip_arg(tip), "--delay-ms=300", "--jitter-ms=60", "--loss=0.05", "--duration-s=2.5"
    )
    link = res["link"]
    assert (link["delay_ms"], link["jitter"], link["jitter_ms"], link["loss"]) == (
        300.0,
        "uniform",
        60.0,
        0.05,
    )
    assert link["commands_sent"] == 251 and link["commands_lost"] < 0.2 * 251
    # learned from the link: the uplink's 99th percentile, rounded up to a period
    assert 340.0 <= res["delay_estimate_ms"] <= 360.0
    assert res["error_m"] < TOLERANCE_M


def test_human_summary(capsys):
    tip = target_mm(seed=22)
    rc = main(["reach", tip_arg(tip), "--controller=pid", "--duration-s=1.5"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "error" in out and "settled within 0.05 mm at" in out
    assert "with pid, delay 0 ms" in out


@pytest.mark.parametrize(
    "argv,words",
    [
        (["--tip-mm=10,-5,-40"], ["unreachable", "travel"]),
        (["--tip-mm=0,0,-60"], ["needle length"]),
        (["--tip-mm=nan,0,-40"], ["--tip-mm", "finite"]),
        (["--tip-mm=1,2"], ["--tip-mm", "3 coordinates", "got 2"]),
        (["--tip-mm=1,2,3,4"], ["--tip-mm", "3 coordinates", "got 4"]),
        (["--tip-mm=a,b,c"], ["--tip-mm", "numbers"]),
        (["--tip-mm=26,-14,-43", "--delay-ms=-5"], ["--delay-ms", "0..1000"]),
        (["--tip-mm=26,-14,-43", "--delay-ms=1001"], ["--delay-ms", "0..1000"]),
        (["--tip-mm=26,-14,-43", "--loss=2"], ["--loss", "0..1"]),
        (["--tip-mm=26,-14,-43", "--jitter-ms=x"], ["--jitter-ms", "number"]),
        (["--tip-mm=26,-14,-43", "--link=foo"], ["preset", "foo", "jittery-250"]),
        (["--tip-mm=26,-14,-43", "--controller=nope"], ["unknown controller 'nope'", "mpc"]),
        (["--tip-mm=26,-14,-43", "--duration-s=0"], ["--duration-s", "(0, 600]"]),
        (["--tip-mm=26,-14,-43", "--duration-s=1e12"], ["--duration-s", "600"]),
        (["--tip-mm=26,-14,-43", "--seed=-1"], ["--seed", "non-negative"]),
        (["--target-mm=26,-14,-43"], ["--target-mm needs --entry-mm"]),
        (["--tip-mm=26,-14,-43", "--entry-mm=0,0,20"], ["--entry-mm", "--target-mm"]),
        (["--target-mm=26,-14,-43", "--entry-mm=26,-14,-43"], ["horizontal"]),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, cache, argv, words):
    before = sorted(cache.rglob("*")) if cache.exists() else []
    rc = main(["reach", *argv, "--json"])
    out = capsys.readouterr()
    assert rc == 2
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    assert lines[0].startswith("needlebot reach: error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "Traceback" not in out.err and out.out == ""
    # refused before any identification or simulation
    assert (sorted(cache.rglob("*")) if cache.exists() else []) == before


def test_bad_target_in_a_subprocess(tmp_path):
    env = dict(os.environ, **{CACHE_ENV: str(tmp_path / "cache")})
    proc = subprocess.run(
        [sys.executable, "-m", "needlebot", "reach", "--tip-mm=10,-5,-40", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unreachable" in lines[0]
    assert proc.stdout == ""
    assert not (tmp_path / "cache").exists()


def test_entry_line_reach_puts_the_needle_on_the_line(capsys):
    entry_mm, target_mm_ = (5.0, -3.0, 20.0), (12.0, -6.0, -45.0)
    res = reach_json(
        capsys,
        "--entry-mm=" + ",".join(map(str, entry_mm)),
        "--target-mm=" + ",".join(map(str, target_mm_)),
        "--controller=pid",
        "--duration-s=1.5",
    )
    tip_m, q_m = np.asarray(res["tip_m"]), np.asarray(res["q_m"])
    e, g = np.asarray(entry_mm) * 1e-3, np.asarray(target_mm_) * 1e-3
    # the physics tip is on the entry -> target line
    u = (g - e) / np.linalg.norm(g - e)
    assert np.linalg.norm((tip_m - e) - np.dot(tip_m - e, u) * u) < TOLERANCE_M
    # the needle is the line through block a's pivot (z = d) and block b's (z = 0): the entry
    # point lies on it, off it by less than the reach tolerance
    d = Geometry().d
    pa, pb = np.array([q_m[0], q_m[1], d]), np.array([q_m[2], q_m[3], 0.0])
    direction = (pa - pb) / np.linalg.norm(pa - pb)
    off = (e - pb) - np.dot(e - pb, direction) * direction
    assert np.linalg.norm(off) < 5 * TOLERANCE_M
    assert res["entry_m"] == pytest.approx(list(e))


@pytest.mark.gl
def test_video_writes_an_mp4(capsys, tmp_path, gl_backend):
    path = tmp_path / "reach.mp4"
    res = reach_json(
        capsys,
        tip_arg(target_mm(seed=23)),
        "--controller=pid",
        "--duration-s=0.3",
        f"--video={path}",
    )
    assert res["video"] == str(path)
    assert path.exists() and path.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    with imageio.v2.get_reader(path, format="FFMPEG") as reader:
        frames = np.stack([f for f in reader])  # len(reader) is inf: iterate
    assert 5 <= len(frames) <= 15  # 0.3 s at the default 30 fps
    assert frames.ndim == 4 and frames.shape[-1] == 3
    # not blank: the robot and the caption make the frame vary
    assert frames[0].std() > 5
    assert not list(tmp_path.glob(".*partial*"))


def test_log_writes_every_signal(capsys, tmp_path):
    path = tmp_path / "run.npz"
    report = reach_json(
        capsys, tip_arg(target_mm(3)), "--controller=pid", "--duration-s=0.5", f"--log={path}"
    )
    assert report["log"] == str(path)
    with np.load(path) as z:
        assert z["t_s"].shape == (51,)
        for name in (
            "reference_m",
            "command_sent_rad",
            "command_applied_rad",
            "measured_m",
            "blocks_m",
        ):
            assert z[name].shape == (51, 4), name
        np.testing.assert_allclose(z["tip_m"][-1], report["tip_m"])
