"""Both processes on the loopback with real UDP sockets (``What must hold``): a reach over an
impaired link ends on target, killing the controller mid-move leaves the robot still within
1 s, and a burst of garbage datagrams changes nothing."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from needlebot.net.run import spawn_robot, stop_robot
from needlebot.net.wire import Command, Hello, PacketType, encode

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
TIP = "--tip-mm=26,-14,-43"


@pytest.fixture(autouse=True)
def cache(model_cache):
    return model_cache


def _needlebot(*argv: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "needlebot", *argv], env=env, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw,
    )  # fmt: skip


def test_reach_over_an_impaired_link_ends_on_target():
    proc = _needlebot(
        "reach", "--transport", "udp", TIP, "--delay-ms", "150", "--jitter-ms", "20",
        "--loss", "0.02", "--json",
    )  # fmt: skip
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["error_m"] <= 0.05e-3, res
    assert res["packets"]["impairment_lost"] > 0  # the loss was applied on the wire
    assert res["packets"]["malformed"] == 0
    for key in ("target_m", "tip_m", "settle_time_s", "clock_offset_estimate_ms"):
        assert key in res
    assert 0.0 <= res["late_steps_fraction"] < 1.0


def _speeds(robot_log: Path) -> tuple[np.ndarray, np.ndarray]:
    log = np.load(robot_log)
    t, blocks = log["monotonic_s"], log["blocks_m"]
    speed = np.linalg.norm(np.diff(blocks, axis=0), axis=1) / np.diff(t)
    return t[1:], speed


def test_killing_the_controller_leaves_the_robot_still(tmp_path):
    robot_log = tmp_path / "robot.npz"
    robot, (host, port) = spawn_robot(["--log", str(robot_log)], 120.0)
    ctrl = _needlebot(
        "controller", "--robot", f"{host}:{port}", "--controller", "pid", "--sines",
        "--duration-s", "30",
    )  # fmt: skip
    try:
        assert ctrl.stderr is not None
        line = ctrl.stderr.readline()
        assert "running" in line, line + ctrl.stderr.read()
        time.sleep(1.5)  # the lead-in, then a second of the sines
        os.kill(ctrl.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        ctrl.wait(timeout=10)
        time.sleep(1.5)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
        summary = stop_robot(robot)
    assert summary["watchdog_holds"] >= 1
    t, speed = _speeds(robot_log)
    assert speed[(t > t_kill - 1.0) & (t < t_kill)].max() > 1e-3  # moving before (> 1 mm/s)
    still = speed[t > t_kill + 1.0]
    assert len(still) > 10 and still.max() < 1e-5  # still (< 10 um/s) a second after


def _garbage(session_guess: int) -> list[bytes]:
    rng = np.random.default_rng(3)
    out = [rng.bytes(int(n)) for n in rng.integers(0, 300, 400)]
    valid = encode(PacketType.COMMAND, session_guess, 1, 0.0,
                   Command(np.full((2, 4), 5.0), 0.01, float("nan"), 0.0))  # fmt: skip
    for _ in range(60):
        flipped = bytearray(valid)
        flipped[int(rng.integers(0, len(valid)))] ^= 1 << int(rng.integers(0, 8))
        out.append(bytes(flipped))
    out += [valid[: int(n)] for n in rng.integers(0, len(valid) - 1, 40)]
    out += [valid] * 20  # well formed, but of no session of the robot's
    out += [encode(PacketType.HELLO, 99, 0, 0.0, Hello(np.zeros(4), 0.01))] * 10
    return out


def test_a_burst_of_garbage_changes_nothing():
    robot, (host, port) = spawn_robot([], 120.0)
    ctrl = _needlebot(
        "controller", "--robot", f"{host}:{port}", "--controller", "pid", TIP, "--json",
        "--duration-s", "3",
    )  # fmt: skip
    garbage = _garbage(12345)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert ctrl.stderr is not None
        assert "running" in ctrl.stderr.readline()
        time.sleep(0.3)  # into the move
        for data in garbage:
            sock.sendto(data, (host, port))
        out, err = ctrl.communicate(timeout=120)
    finally:
        sock.close()
        if ctrl.poll() is None:
            ctrl.kill()
        summary = stop_robot(robot)
    assert ctrl.returncode == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["error_m"] <= 0.05e-3, res
    dropped = summary["packets"]["dropped"]
    assert summary["packets"]["malformed"] >= 400 + 60 + 40 - 5  # a flipped bit may be benign
    assert dropped.get("foreign", 0) >= 30
    assert summary["sessions"] == 1
