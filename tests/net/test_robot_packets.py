"""The robot's handling of datagrams, in-process (no pacing): a session, commands into the
playout, duplicates, replays, foreign senders and sessions counted and dropped; a live session
never taken over; an EMERGENCY holds until a new session."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.net.robot import Robot, RobotParams
from needlebot.net.wire import Command, Hello, PacketType, encode

PEER = ("127.0.0.1", 40001)
OTHER = ("127.0.0.1", 40002)


@pytest.fixture()
def robot():
    r = Robot(RobotParams(port=0, realtime=False))
    yield r
    r.sock.close()


def _command(seq: int, session: int = 7, rows=None) -> bytes:
    rows = np.zeros((1, 4)) if rows is None else rows
    return encode(PacketType.COMMAND, session, seq, 0.0, Command(rows, 0.01, float("nan"), 0.0))


def test_session_commands_and_drops(robot):
    q0 = robot.plant.blocks_m()
    robot._handle(encode(PacketType.HELLO, 7, 0, 0.0, Hello(q0, 0.01)), PEER, 1.0)
    assert robot.peer == PEER and robot.sessions == 1
    robot._handle(_command(0, rows=np.ones((1, 4))), PEER, 1.01)
    assert robot.playout.in_force == (-1, -1)  # not yet asked
    np.testing.assert_array_equal(robot._command_at(1.011), np.ones(4))
    robot._handle(_command(0), PEER, 1.02)  # duplicate
    robot._handle(_command(1), OTHER, 1.02)  # right session, wrong sender
    robot._handle(_command(1, session=8), PEER, 1.02)  # wrong session
    robot._handle(b"garbage", PEER, 1.02)
    robot._handle(_command(2000), PEER, 1.03)
    robot._handle(_command(3), PEER, 1.03)  # replayed: far older than the newest
    assert dict(robot.guard.dropped) == {
        "duplicate": 1, "foreign": 2, "malformed_truncated": 1, "replayed": 1,
    }  # fmt: skip
    # another controller's HELLO does not take over the live session
    robot._handle(encode(PacketType.HELLO, 9, 0, 0.0, Hello(q0, 0.01)), OTHER, 1.04)
    assert robot.peer == PEER and robot.guard.dropped["foreign"] == 3


def test_watchdog_then_resume(robot):
    q0 = robot.plant.blocks_m()
    robot._handle(encode(PacketType.HELLO, 7, 0, 0.0, Hello(q0, 0.01)), PEER, 0.0)
    robot._handle(_command(0, rows=np.full((1, 4), 0.5)), PEER, 0.0)
    robot._command_at(0.1)
    assert robot.hold_kind == 0
    robot._command_at(0.7)  # 700 ms without a command (watchdog 500 ms)
    assert robot.hold_kind == 1 and robot.watchdog_holds == 1
    robot._handle(_command(1, rows=np.full((1, 4), 0.25)), PEER, 0.8)
    np.testing.assert_array_equal(robot._command_at(0.801), np.full(4, 0.25))
    assert robot.hold_kind == 0


def test_emergency_holds_until_a_new_session(robot):
    q0 = robot.plant.blocks_m()
    robot._handle(encode(PacketType.HELLO, 7, 0, 0.0, Hello(q0, 0.01)), PEER, 0.0)
    robot._handle(_command(0, rows=np.full((1, 4), 0.5)), PEER, 0.0)
    held = robot.plant.motor_angles_rad()
    robot._handle(encode(PacketType.EMERGENCY, 7, 0, 0.01), PEER, 0.01)
    robot._handle(_command(1, rows=np.full((1, 4), 0.9)), PEER, 0.02)
    np.testing.assert_array_equal(robot._command_at(0.03), held)
    assert robot.emergencies == 1
    robot._handle(encode(PacketType.HELLO, 8, 0, 0.0, Hello(q0, 0.01)), PEER, 0.1)
    assert robot.session == 8 and robot.hold_kind == 0
