"""The confirmation IMAGE after HAS_REACHED_TARGET: the server's path, and the CT scan of the
needle (with needlebot.ct, when installed)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pyigtl import ImageMessage

from needlebot.core.errors import RunError
from needlebot.igtl import frames
from needlebot.igtl.phases import Workphases
from needlebot.igtl.robot import make_robot
from needlebot.igtl.server import IgtlServer, ServerParams
from needlebot.igtl.session import run_session

#: A robot-frame tip close to home (mm): a short move.
NEAR_TIP_MM = np.array([0.5, 0.3, -49.9])


def _serve(confirmation):
    robot = make_robot("pid")
    server = IgtlServer(Workphases(robot), ServerParams(port=0), confirmation=confirmation)
    robot.start()
    server.start()
    return robot, server


def test_the_server_sends_the_confirmation_after_reaching(robot_to_ras) -> None:
    target_ras = frames.apply(robot_to_ras, NEAR_TIP_MM)
    calls = []

    def confirmation() -> ImageMessage:
        calls.append(robot.latest().tip_m)
        voxels = np.arange(24, dtype=np.int16).reshape(2, 3, 4)
        return ImageMessage(voxels, ijk_to_world_matrix=np.eye(4), device_name="CONFIRMATION")

    robot, server = _serve(confirmation)
    try:
        report = run_session("127.0.0.1", server.address[1], robot_to_ras, target_ras, 20.0, 10.0)
    finally:
        server.close()
        robot.close()
    assert len(calls) == 1  # once, after HAS_REACHED_TARGET, with the robot on the target
    assert np.linalg.norm(frames.apply(robot_to_ras, calls[0] * 1e3) - target_ras) < 0.1
    assert report.confirmation["shape_kji"] == [2, 3, 4]
    reached = next(i for i, x in enumerate(report.transcript) if "HAS_REACHED_TARGET" in x)
    assert "IMAGE CONFIRMATION" in report.transcript[reached + 1]


def test_a_failed_scan_is_a_status(robot_to_ras) -> None:
    target_ras = frames.apply(robot_to_ras, NEAR_TIP_MM)

    def confirmation() -> ImageMessage:
        raise ValueError("no scanner")

    robot, server = _serve(confirmation)
    try:
        with pytest.raises(RunError, match="no scanner"):
            run_session("127.0.0.1", server.address[1], robot_to_ras, target_ras, 20.0, 10.0)
    finally:
        server.close()
        robot.close()


@pytest.mark.slow
def test_the_ct_confirmation_shows_the_needle_on_the_target(tmp_path) -> None:
    phantom = pytest.importorskip("needlebot.ct.phantom")
    from needlebot.igtl.confirmation import ConfirmationScan

    params = phantom.PhantomParams()
    scene = phantom.random_scene(0, params, None, None)
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps(scene.truth(params)))
    scan = ConfirmationScan(truth)
    robot_to_ras = frames.lps_to_ras_matrix(scene.robot_to_lps_mm)  # a perfect registration
    target_ras = frames.lps_to_ras_point(scene.lesion_lps_mm)
    robot, server = _serve(lambda: scan.message(robot.latest().blocks_m, robot.latest().tip_m))
    try:
        report = run_session("127.0.0.1", server.address[1], robot_to_ras, target_ras, 30.0, 30.0)
    finally:
        server.close()
        robot.close()
    assert report.error_mm < 0.1
    c = report.confirmation
    assert c["frame"] == "lps"
    assert c["error_mm"] < 0.5  # the needle found in the scan: control + imaging error
