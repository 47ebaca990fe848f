"""The OpenIGTLink server in front of the networked robot: a ``needlebot robot`` process on the
loopback driven over UDP, a whole scripted session over TCP, and EMERGENCY reaching the robot
process (its own count of emergency stops)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from needlebot.cli import main
from needlebot.core.errors import RunError
from needlebot.igtl import frames
from needlebot.igtl.client import IgtlClient
from needlebot.igtl.net_robot import HOLDING_EMERGENCY, make_net_robot
from needlebot.igtl.phases import Workphases
from needlebot.igtl.server import IgtlServer, ServerParams
from needlebot.igtl.session import run_session
from needlebot.net.run import spawn_robot, stop_robot
from tests.igtl.conftest import command

ROOT = Path(__file__).resolve().parents[2]


def _igtl_server(robot: tuple[str, int]) -> tuple[subprocess.Popen, int]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "needlebot", "igtl", "--port", "0", "--serve-s", "90"]
    cmd += ["--robot", f"{robot[0]}:{robot[1]}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline()  # "needlebot igtl: listening on HOST:PORT (...)"
    assert "listening on" in line, line
    return proc, int(line.split("listening on ")[1].split()[0].rsplit(":", 1)[1])


@pytest.mark.slow
def test_a_session_over_udp_ends_on_target_and_emergency_reaches_the_robot(
    robot_to_ras, target_ras
) -> None:
    robot, address = spawn_robot([], duration_s=120.0)
    server = None
    try:
        server, port = _igtl_server(address)
        report = run_session("127.0.0.1", port, robot_to_ras, target_ras, timeout_s=30.0)
        assert report.error_mm < 0.1, report.error_mm
        assert report.positions >= 20
        assert any("< STRING HAS_REACHED_TARGET 'TRUE'" in x for x in report.transcript)
        # the server may still be letting the session's client go: a client that comes at once
        # is refused BUSY (one client at a time), so the next one tries again
        deadline = time.monotonic() + 10.0
        while True:
            client = IgtlClient("127.0.0.1", port)
            try:
                reply = command(client, 8, "EMERGENCY")
                time.sleep(0.3)  # the next control instant sends it; the robot counts it
                break
            except RunError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
            finally:
                client.close()
        assert reply.string == "EMERGENCY"
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=10)
        summary = stop_robot(robot)
    assert summary["emergency_stops"] == 1, summary
    assert summary["sessions"] == 1  # one session drove the whole of it (no renewal)


@pytest.mark.slow
def test_emergency_holds_the_robot_within_a_period_and_start_up_releases_it() -> None:
    proc, address = spawn_robot([], duration_s=60.0)
    robot = make_net_robot(address, "pid")
    phases = Workphases(robot)
    server = IgtlServer(phases, ServerParams(port=0))
    try:
        robot.start()
        server.start()
        q_target = np.array([4e-3, -3e-3, 2e-3, -1e-3])
        robot.move_to(q_target, robot.geometry.forward(q_target))
        time.sleep(0.4)  # mid-move
        assert robot.moving()
        robot.emergency()
        sent = time.monotonic()
        while robot.robot_holding != HOLDING_EMERGENCY and time.monotonic() < sent + 1.0:
            robot.wait_next_sample(0.05)
        assert robot.robot_holding == HOLDING_EMERGENCY
        frozen = robot.latest().blocks_m
        time.sleep(0.3)
        # the motors held: the blocks stay where they were (no drift of the reference's move)
        assert np.max(np.abs(robot.latest().blocks_m - frozen)) < 0.05e-3
        assert np.max(np.abs(frozen - q_target)) > 1e-3  # stopped short of the move's end
        robot.release()
        deadline = time.monotonic() + 5.0
        while (robot.sessions < 2 or robot.robot_holding != 0) and time.monotonic() < deadline:
            robot.wait_next_sample(0.05)
        assert robot.sessions == 2 and robot.robot_holding == 0  # a new session drives it
        assert np.max(np.abs(robot.latest().blocks_m - frozen)) < 0.05e-3  # where it stood
    finally:
        server.close()
        robot.close()
        summary = stop_robot(proc)
    assert summary["emergency_stops"] == 1


@pytest.mark.slow
def test_the_tip_streamed_is_the_robots_reported_tip(robot_to_ras) -> None:
    proc, address = spawn_robot([], duration_s=30.0)
    robot = make_net_robot(address, "pid")
    try:
        robot.start()
        s = robot.latest()
        assert np.isfinite(s.tip_m).all()
        # the tip reported by the robot process is its physics tip at the reported blocks
        assert np.linalg.norm(s.tip_m - robot.geometry.forward(s.blocks_m)) < 1e-3
        ras = frames.apply(robot_to_ras, s.tip_m * 1e3)
        assert np.isfinite(ras).all()
    finally:
        robot.close()
        stop_robot(proc)


@pytest.mark.slow
def test_a_robot_process_that_dies_is_reported_failed() -> None:
    proc, address = spawn_robot([], duration_s=30.0)
    robot = make_net_robot(address, "pid")
    try:
        robot.start()
        assert robot.failure is None
        proc.kill()
        proc.wait(timeout=5)
        deadline = time.monotonic() + 3.0
        while robot.failure is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert robot.failure is not None and "no reading" in robot.failure
    finally:
        robot.close()


@pytest.mark.parametrize(
    "argv",
    [
        ["--robot", "127.0.0.1"],
        ["--robot", "127.0.0.1:0"],
        ["--robot", "127.0.0.1:1", "--link", "lan"],
    ],
)
def test_bad_robot_arguments_are_refused_in_one_line(argv, capsys) -> None:
    assert main(["igtl", "--port", "0", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("--robot" in err or "--link" in err), err
