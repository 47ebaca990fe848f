"""The workphase table and the frames, without a network (the real robot, stepped by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from pyigtl import PointMessage, StringMessage, TransformMessage

from needlebot.igtl import frames
from needlebot.igtl.calibration import example_robot_to_lps_mm
from needlebot.igtl.motion import Brake, MinJerk, MotionParams
from needlebot.igtl.phases import ALLOWED, Phase, Workphases
from needlebot.igtl.robot import make_robot
from needlebot.igtl.status import StatusCode


@pytest.fixture(scope="module")
def phases() -> Workphases:
    return Workphases(make_robot("pid"))


def _cmd(phases: Workphases, phase: str):
    return phases.handle(StringMessage(phase, device_name="CMD_1"))


def test_every_phase_may_stop_and_emergency_is_left_only_by_start_up() -> None:
    for phase, allowed in ALLOWED.items():
        assert Phase.EMERGENCY in allowed, phase
        assert Phase.STOP in allowed or phase is Phase.EMERGENCY, phase
    assert ALLOWED[Phase.EMERGENCY] == {Phase.START_UP, Phase.EMERGENCY}
    assert ALLOWED[None] == {Phase.START_UP, Phase.STOP, Phase.EMERGENCY}


def test_the_first_command_must_be_start_up(phases: Workphases) -> None:
    phases.phase = None
    (refusal,) = _cmd(phases, "PLANNING")
    assert refusal.code == StatusCode.ILLEGAL_INSTRUCTION and refusal.error_name == "UNDEFINED"
    ack, status = _cmd(phases, "START_UP")
    assert (ack.device_name, ack.string) == ("ACK_1", "START_UP")
    assert (status.device_name, status.code, status.error_name) == (
        "CURRENT_STATUS", StatusCode.OK, "START_UP",
    )  # fmt: skip


def test_a_point_target_and_messages_out_of_phase(phases: Workphases) -> None:
    phases.phase = None
    robot_to_ras = frames.lps_to_ras_matrix(example_robot_to_lps_mm())
    _cmd(phases, "START_UP")
    (early,) = phases.handle(TransformMessage(robot_to_ras, device_name="CLB_2"))
    assert early.code == StatusCode.ACCESS_DENIED  # a calibration only in CALIBRATION
    _cmd(phases, "CALIBRATION")
    phases.handle(TransformMessage(robot_to_ras, device_name="CLB_2"))
    _cmd(phases, "TARGETING")
    target = frames.apply(robot_to_ras, [1.0, -2.0, -49.0])
    status, reachable = phases.handle(PointMessage(positions=target, device_name="F-1"))
    assert status.code == StatusCode.OK
    assert np.allclose(reachable.matrix[:3, 3], target, atol=1e-4)
    assert np.allclose(phases.target_tip_m, [1e-3, -2e-3, -49e-3])
    (odd,) = phases.handle(StringMessage("hello", device_name="CHAT"))
    assert odd.code == StatusCode.ILLEGAL_INSTRUCTION


def test_lps_and_ras_differ_in_the_signs_of_x_and_y() -> None:
    lps = example_robot_to_lps_mm()
    ras = frames.lps_to_ras_matrix(lps)
    p = np.array([3.0, 2.0, -48.0])
    assert np.allclose(frames.apply(ras, p), frames.lps_to_ras_point(frames.apply(lps, p)))
    assert frames.rigid_problem(ras) is None
    assert "reflection" in frames.rigid_problem(np.diag([1.0, 1.0, -1.0, 1.0]))


def test_the_needle_pose_points_along_the_needle() -> None:
    ras = frames.lps_to_ras_matrix(example_robot_to_lps_mm())
    direction = np.array([0.1, -0.05, -1.0])
    pose = frames.needle_pose(ras, [0.001, 0.002, -0.048], direction)
    assert frames.rigid_problem(pose) is None
    assert np.allclose(pose[:3, 2], ras[:3, :3] @ (direction / np.linalg.norm(direction)))
    assert np.allclose(pose[:3, 3], frames.apply(ras, [1.0, 2.0, -48.0]))


def test_a_move_and_a_brake_are_smooth_and_end_at_rest() -> None:
    params = MotionParams(max_speed_m_s=0.01)
    q0, q1 = np.zeros(4), np.array([0.01, -0.005, 0.002, 0.0])
    move = MinJerk(q0, q1, 1.0, params)
    t = np.linspace(1.0, move.end_s, 2001)
    q = move.positions(t)
    assert np.allclose(q[0], q0) and np.allclose(q[-1], q1)
    speed = np.abs(np.diff(q, axis=0)).max(axis=1) / (t[1] - t[0])
    assert speed.max() == pytest.approx(0.01, rel=1e-3)
    v = move.velocity(1.0 + move.duration_s / 2)
    brake = Brake(q[1000], v, 0.0, params.stop_decel_m_s2)
    qb = brake.positions(np.array([0.0, brake.end_s, brake.end_s + 1.0]))
    assert np.allclose(qb[1], qb[2])  # at rest from its end on
    assert np.allclose(brake.velocity(brake.end_s), 0.0)
    # a constant deceleration covers half of v0 * T
    assert np.allclose(qb[1] - qb[0], 0.5 * v * brake.duration_s)
