"""The server over TCP: the STATUS cases of the workphases, EMERGENCY, STOP, and bad clients."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest
from pyigtl import StringMessage, TransformMessage
from pyigtl.messages import CRC64

from needlebot.igtl.status import StatusCode
from needlebot.igtl.wire import HEADER_BYTES, MessageReader

from .conftest import command, status_after


def _calibrate(client, robot_to_ras, query: int = 3) -> None:
    for i, phase in enumerate(("START_UP", "CALIBRATION"), start=1):
        assert command(client, i, phase).string == phase
    start = client.mark()
    client.send(TransformMessage(robot_to_ras, device_name=f"CLB_{query:04d}"))
    assert status_after(client, "CALIBRATION", start).code == StatusCode.OK


def _target(client, target_ras, query: int = 5):
    start = client.mark()
    m = np.eye(4)
    m[:3, 3] = target_ras
    client.send(TransformMessage(m, device_name=f"TGT_{query:04d}"))
    return status_after(client, "TARGET", start)


def test_targeting_before_calibration_is_access_denied(served) -> None:
    client = served.client()
    try:
        command(client, 1, "START_UP")
        reply = command(client, 2, "TARGETING")
    finally:
        client.close()
    assert reply.message_type == "STATUS" and reply.code == StatusCode.ACCESS_DENIED
    assert "calibration" in reply.status_string and reply.error_name == "START_UP"
    assert served.phases.phase.value == "START_UP"


def test_a_forbidden_transition_is_refused(served) -> None:
    client = served.client()
    try:
        command(client, 1, "START_UP")
        reply = command(client, 2, "MOVE_TO_TARGET")
        start = client.mark()
        client.send(StringMessage("DANCE", device_name="CMD_0003"))
        unknown = status_after(client, "CURRENT_STATUS", start)
    finally:
        client.close()
    assert unknown.code == StatusCode.ILLEGAL_INSTRUCTION and "unknown workphase" in (
        unknown.status_string
    )
    assert reply.code == StatusCode.ILLEGAL_INSTRUCTION
    assert "not allowed from START_UP" in reply.status_string
    assert served.phases.phase.value == "START_UP"
    assert served.robot.moving() is False


def test_calibration_must_be_rigid(served, robot_to_ras) -> None:
    client = served.client()
    try:
        command(client, 1, "START_UP")
        command(client, 2, "CALIBRATION")
        start = client.mark()
        client.send(TransformMessage(robot_to_ras @ np.diag([1.1, 1, 1, 1]), device_name="CLB_3"))
        bad = status_after(client, "CALIBRATION", start)
    finally:
        client.close()
    assert bad.code == StatusCode.CONFIG_ERROR and "not orthonormal" in bad.status_string
    assert served.phases.calibration is None


def test_an_unreachable_target_is_a_configuration_error(served, robot_to_ras, target_ras) -> None:
    client = served.client()
    try:
        _calibrate(client, robot_to_ras)
        command(client, 4, "TARGETING")
        far = _target(client, target_ras + np.array([0.0, 0.0, 30.0]))  # 30 mm superior
        near = _target(client, target_ras, query=6)
        reachable = client.wait_for(lambda m: m.device_name == "REACHABLE_TARGET", 5.0)
    finally:
        client.close()
    assert far.code == StatusCode.CONFIG_ERROR and "unreachable" in far.status_string + "below"
    assert near.code == StatusCode.OK
    assert np.allclose(reachable.message.matrix[:3, 3], target_ras, atol=1e-3)


def _start_move(served, robot_to_ras, target_ras):
    client = served.client()
    _calibrate(client, robot_to_ras)
    command(client, 4, "TARGETING")
    assert _target(client, target_ras).code == StatusCode.OK
    assert command(client, 6, "MOVE_TO_TARGET").string == "MOVE_TO_TARGET"
    time.sleep(0.8)  # well into the move
    assert served.robot.moving()
    return client


def _per_period_motion_m(samples) -> np.ndarray:
    b = np.array([s.blocks_m for s in samples])
    return np.abs(np.diff(b, axis=0)).max(axis=1)


def test_emergency_stops_motion_within_one_control_period(served, robot_to_ras, target_ras):
    client = _start_move(served, robot_to_ras, target_ras)
    try:
        before = _per_period_motion_m(list(served.robot.history)[-3:]).min()
        reply = command(client, 7, "EMERGENCY")
        t_emergency = served.robot.emergency_sim_s
        time.sleep(0.3)
        after = [s for s in served.robot.history if s.sim_s >= t_emergency]
        refused = command(client, 8, "TARGETING")  # only START_UP leaves an emergency
    finally:
        client.close()
    assert reply.string == "EMERGENCY"
    motion = _per_period_motion_m(after)
    # the period the emergency falls in still brakes; from the next one on the blocks stand
    assert before > 50e-6
    assert motion[1] < 0.05 * before and motion[2:].max() < 0.02 * before
    assert refused.code == StatusCode.ILLEGAL_INSTRUCTION


def test_stop_decelerates_to_rest(served, robot_to_ras, target_ras) -> None:
    client = _start_move(served, robot_to_ras, target_ras)
    try:
        command(client, 7, "STOP")
        t_stop = served.robot.latest().sim_s
        deadline = time.monotonic() + 5.0
        while served.robot.moving() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
    finally:
        client.close()
    after = [s for s in served.robot.history if s.sim_s >= t_stop]
    motion = _per_period_motion_m(after)
    assert motion[0] > 20e-6  # not frozen: it brakes over several periods
    assert motion[5] > 0.2 * motion[0]
    assert motion[-5:].max() < 0.1 * motion[0]  # then rests
    tip = served.robot.latest().tip_m
    assert np.linalg.norm(tip - served.phases.target_tip_m) > 1e-3  # stopped short


def _raw(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=5.0)
    s.settimeout(5.0)
    return s


def _replies(sock: socket.socket, n: int) -> list:
    reader = MessageReader(sock)
    return [reader.read() for _ in range(n)]


def _serves_a_new_client(served) -> bool:
    client = served.client()
    try:
        return command(client, 1, "START_UP").string == "START_UP"
    finally:
        client.close()


def test_garbage_is_logged_answered_and_the_next_client_served(served, caplog) -> None:
    sock = _raw(served.port)
    try:
        sock.sendall(b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n" + b"x" * 64)
        (reply,) = _replies(sock, 1)
        assert reply.message_type == "STATUS" and "not an OpenIGTLink header" in reply.status_string
        assert sock.recv(1) == b""  # then closed
    finally:
        sock.close()
    assert "not an OpenIGTLink header" in caplog.text
    assert _serves_a_new_client(served)


def test_wrong_crc_and_unknown_type_are_answered_and_the_stream_goes_on(served) -> None:
    sock = _raw(served.port)
    try:
        data = bytearray(StringMessage("START_UP", device_name="CMD_0001").pack())
        data[50:58] = struct.pack(">Q", CRC64(bytes(data[HEADER_BYTES:])) ^ 1)
        body = b"\x01\x02\x03"
        unknown = struct.pack(">H12s20sIIQQ", 1, b"SENSOR", b"probe", 0, 0, len(body), CRC64(body))
        good = StringMessage("START_UP", device_name="CMD_0002").pack()
        sock.sendall(bytes(data) + unknown + body + good)
        crc, kind, ack, status = _replies(sock, 4)
    finally:
        sock.close()
    assert crc.code == StatusCode.CHECKSUM_ERROR and crc.device_name == "CMD_0001"
    assert kind.code == StatusCode.ILLEGAL_INSTRUCTION and "SENSOR" in kind.status_string
    assert ack.device_name == "ACK_0002" and status.code == StatusCode.OK
    assert served.server.bad_messages == 2


def test_a_huge_body_size_drops_the_client_not_the_server(served) -> None:
    sock = _raw(served.port)
    try:
        header = struct.pack(">H12s20sIIQQ", 1, b"IMAGE", b"ct", 0, 0, 1 << 40, 0)
        sock.sendall(header + b"\0" * 100)
        (reply,) = _replies(sock, 1)
        assert sock.recv(1) == b""  # closed: the body is not read
    finally:
        sock.close()
    assert reply.code == StatusCode.RESOURCE_ERROR and "limit" in reply.status_string
    assert _serves_a_new_client(served)


def test_a_disconnect_mid_move_brakes_and_holds(served, robot_to_ras, target_ras) -> None:
    client = _start_move(served, robot_to_ras, target_ras)
    client.sock.close()  # gone mid-move, no goodbye
    deadline = time.monotonic() + 5.0
    while (served.robot.moving() or served.server._busy.is_set()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert served.phases.phase.value == "STOP"
    # the braked reference is at rest: the blocks settle on it and stay
    held, settled = served.robot.latest().tip_m, False
    while not settled and time.monotonic() < deadline + 5.0:
        time.sleep(0.1)
        now = served.robot.latest().tip_m
        settled, held = bool(np.linalg.norm(now - held) < 1e-6), now
    assert settled
    assert np.linalg.norm(held - served.phases.target_tip_m) > 1e-3  # stopped short
    assert _serves_a_new_client(served)


def test_a_second_client_is_refused_busy(served) -> None:
    first = served.client()
    try:
        command(first, 1, "START_UP")
        second = _raw(served.port)
        try:
            (reply,) = _replies(second, 1)
            assert second.recv(1) == b""
        finally:
            second.close()
        assert command(first, 2, "PLANNING").string == "PLANNING"  # the first goes on
    finally:
        first.close()
    assert reply.code == StatusCode.BUSY
    assert served.server.clients_refused == 1


@pytest.mark.parametrize("phase", ["STOP", "EMERGENCY"])
def test_stop_and_emergency_are_allowed_from_anywhere(served, phase) -> None:
    client = served.client()
    try:
        assert command(client, 1, phase).string == phase
    finally:
        client.close()


def test_header_version_2_with_metadata_is_understood(served) -> None:
    # OpenIGTLink 3 senders (3D Slicer) use header version 2: extended header and metadata
    message = StringMessage("START_UP", device_name="CMD_0009")
    message.header_version = 2
    message.metadata = {"sender": "slicer"}
    sock = _raw(served.port)
    try:
        sock.sendall(message.pack())
        ack, status = _replies(sock, 2)
    finally:
        sock.close()
    assert (ack.device_name, ack.string) == ("ACK_0009", "START_UP")
    assert status.code == StatusCode.OK


def test_a_failing_loop_is_a_hardware_failure_and_the_motors_hold(served) -> None:
    client = served.client()
    try:
        command(client, 1, "START_UP")
        start = client.mark()

        def broken(measurement, reference_m):
            raise FloatingPointError("the controller broke")

        served.robot.switch.inner.step = broken  # a controller that fails mid-run
        failure = client.wait_for(
            lambda m: m.message_type == "STATUS" and m.code == StatusCode.HARDWARE_FAILURE,
            5.0,
            start,
        ).message
        refused = command(client, 2, "PLANNING")
    finally:
        client.close()
    assert "the controller broke" in failure.status_string
    assert served.robot.emergency_held
    assert refused.code == StatusCode.HARDWARE_FAILURE


def test_a_port_in_use_is_a_user_error(served) -> None:
    from needlebot.core.errors import UserError
    from needlebot.igtl.server import IgtlServer, ServerParams

    with pytest.raises(UserError, match=f"cannot listen on 127.0.0.1:{served.port}"):
        IgtlServer(served.phases, ServerParams(port=served.port))
