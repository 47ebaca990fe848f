"""A whole session over TCP: the server with the robot in real time, the scripted client."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from pyigtl import OpenIGTLinkClient, StringMessage

from needlebot.cli import main
from needlebot.igtl import frames
from needlebot.igtl.session import run_session


def test_a_whole_session_ends_on_the_target(served, robot_to_ras, target_ras) -> None:
    report = run_session("127.0.0.1", served.port, robot_to_ras, target_ras, timeout_s=20.0)
    assert report.error_mm < 0.1
    # the reported final tip is the physics tip, mapped to the image
    truth = frames.apply(robot_to_ras, served.robot.latest().tip_m * 1e3)
    assert np.linalg.norm(frames.lps_to_ras_point(report.final_tip_lps_mm) - truth) < 0.01
    assert report.target_lps_mm == pytest.approx(frames.lps_to_ras_point(target_ras).tolist())
    # 20 Hz +- 10 % on an idle machine; loosely here, the machine is shared
    assert 14.0 < report.position_rate_hz < 26.0
    assert 0.0 <= report.position_latency_ms < 100.0
    assert report.positions >= 20  # a move of a few seconds at 20 Hz
    lines = report.transcript
    assert any("> STRING CMD_0001 'START_UP'" in x for x in lines)
    assert any("< STRING HAS_REACHED_TARGET 'TRUE'" in x for x in lines)
    assert any("< STATUS TARGET OK" in x for x in lines)


def test_a_stock_pyigtl_client_gets_its_ack(served) -> None:
    client = OpenIGTLinkClient("127.0.0.1", served.port)
    try:
        deadline = time.monotonic() + 5.0
        while not client.is_connected() and time.monotonic() < deadline:
            time.sleep(0.01)
        client.send_message(StringMessage("START_UP", device_name="CMD_0042"), wait=True)
        ack = client.wait_for_message("ACK_0042", timeout=5.0)
    finally:
        client.stop()
    assert ack is not None and ack.string == "START_UP"


@pytest.mark.slow
def test_the_commands_in_their_own_process(tmp_path, capsys) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    server = subprocess.Popen(
        [sys.executable, "-m", "needlebot", "igtl", "--port", "0", "--serve-s", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    try:
        line = server.stdout.readline()  # "needlebot igtl: listening on HOST:PORT (...)"
        port = line.split("listening on ")[1].split()[0].rsplit(":", 1)[1]
        assert main(["igtl-session", "--port", port, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
    finally:
        server.terminate()
        server.wait(timeout=10)
    assert out["error_mm"] < 0.1
    assert out["calibration"] == "example placement"
    assert set(out) >= {
        "final_tip_lps_mm", "target_lps_mm", "error_mm", "position_rate_hz",
        "position_latency_ms", "transcript",
    }  # fmt: skip
