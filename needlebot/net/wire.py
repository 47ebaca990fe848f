"""The wire format between the controller and robot processes (UDP datagrams, ``docs/net.md``).

Every datagram is a fixed header, a body of the packet's type, and a CRC-32 trailer, all
big-endian (network order), packed with :mod:`struct`:

header (28 bytes): magic ``b"NDLB"`` | version u8 | type u8 | reserved u16 (0) | session u32 |
seq u32 | sent_s f64 (the sender's clock) | body length u32

trailer (4 bytes): CRC-32 (:func:`zlib.crc32`) of the header and the body.

Times are seconds of the *sender's* clock, except where a field says otherwise. A datagram that
is too short, too long, of a foreign magic or version, of an unknown type, of a body length that
does not match its type, or with a wrong checksum raises :class:`WireError` (its ``kind`` says
which); receivers count and drop those, never crash.

Versions: a new packet type keeps :data:`VERSION` (a receiver that does not know the type
drops it as ``type``, and nothing else changes for it); a change to an existing header or body
bumps it. IMAGE (8) came so, in version 1.
"""

from __future__ import annotations

import math
import struct
import zlib
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from needlebot.core.errors import NeedlebotError

MAGIC = b"NDLB"
VERSION = 1
#: Largest datagram accepted (bytes): a plan of 120 rows fits.
MAX_DATAGRAM = 4096
#: Most plan rows in one command packet.
MAX_PLAN_ROWS = 120

_HEADER = struct.Struct("!4sBBHIIdI")
_CRC = struct.Struct("!I")
HEADER_BYTES = _HEADER.size
TRAILER_BYTES = _CRC.size


class PacketType(IntEnum):
    """What a datagram carries."""

    HELLO = 1  # controller -> robot: start a session, the plant at rest at q0
    COMMAND = 2  # controller -> robot: a plan of motor angles
    MEASUREMENT = 3  # robot -> controller: encoders, physics state, echoes, robot status
    SYNC_REQUEST = 4  # controller -> robot: NTP-style request (t1 = sent_s)
    SYNC_REPLY = 5  # robot -> controller: t1 echoed, t2 received, t3 = sent_s
    EMERGENCY = 6  # controller -> robot: stop at once
    BYE = 7  # controller -> robot: the session ends (the robot holds)
    IMAGE = 8  # robot -> controller: an imaging measurement of the tip, sent after its delay


#: The kinds the robot receives; the others travel to the controller only.
TO_ROBOT = frozenset(
    {PacketType.HELLO, PacketType.COMMAND, PacketType.SYNC_REQUEST, PacketType.EMERGENCY,
     PacketType.BYE}
)  # fmt: skip
#: The kinds the controller receives.
TO_CONTROLLER = frozenset(set(PacketType) - TO_ROBOT)


class WireError(NeedlebotError):
    """A datagram that is not a valid packet of this format. ``kind``: ``"truncated"``,
    ``"oversize"``, ``"magic"``, ``"version"``, ``"type"``, ``"length"``, ``"checksum"``,
    ``"value"``."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


class Header(NamedTuple):
    """The header's fields (``sent_s``: the sender's clock, s)."""

    type: PacketType
    session: int
    seq: int
    sent_s: float


class Hello(NamedTuple):
    """Start a session: the robot resets its plant at rest at ``q0_m`` (4,) m and streams its
    measurements every ``period_s`` to the sender."""

    q0_m: np.ndarray
    period_s: float


class Command(NamedTuple):
    """A plan of motor angles (``rows_rad`` (k, 4) rad, rows ``period_s`` apart).

    ``apply_robot_s``: when row 0 is meant to take effect, in the *robot's* clock by the
    controller's estimate (nan: on arrival, or at the robot's playout delay);
    ``offset_s``: the controller's estimate of robot clock - controller clock at ``sent_s``.
    """

    rows_rad: np.ndarray
    period_s: float
    apply_robot_s: float
    offset_s: float


class Measurement(NamedTuple):
    """The robot's reading and echoes (times in the robot's clock unless marked ``ctrl``).

    Attributes:
        encoders_m: (4,) encoder readings (m).
        blocks_m: (4,) true block positions (m), for the logs.
        tip_m: (3,) physics tip (m), for the logs and the reach report.
        cmd_seq, cmd_row: the command packet and row in force (-1: none).
        cmd_sent_ctrl_s: its sender timestamp (controller clock, as received; nan: none).
        cmd_applied_s: when that row took effect (nan: none).
        rx_seq: the command packet received last (-1: none).
        rx_sent_ctrl_s: its sender timestamp (controller clock, as received).
        rx_received_s: when it arrived.
        holding: 0 commands in force; the robot holds after the watchdog (1), an EMERGENCY (2) or
            the session's BYE (3).
        watchdog_holds: watchdog holds so far in the session.
        late_steps, steps: physics steps late by more than the lateness limit, and all steps.
    """

    encoders_m: np.ndarray
    blocks_m: np.ndarray
    tip_m: np.ndarray
    cmd_seq: int
    cmd_row: int
    cmd_sent_ctrl_s: float
    cmd_applied_s: float
    rx_seq: int
    rx_sent_ctrl_s: float
    rx_received_s: float
    holding: int
    watchdog_holds: int
    late_steps: int
    steps: int


class SyncReply(NamedTuple):
    """The robot's half of an NTP exchange: ``t1_ctrl_s`` (the request's sender time, echoed)
    and ``t2_s`` (its arrival, robot clock); t3 is the reply's header ``sent_s``."""

    t1_ctrl_s: float
    t2_s: float


class Image(NamedTuple):
    """An imaging measurement of the needle tip: ``tip_m`` (3,) m as the image shows it,
    captured at ``captured_s`` (robot clock); the header's ``sent_s`` is when it was sent."""

    captured_s: float
    tip_m: np.ndarray


Body = Hello | Command | Measurement | SyncReply | Image | None

_HELLO = struct.Struct("!4dd")
_COMMAND_HEAD = struct.Struct("!dddH")
_MEAS = struct.Struct("!4d4d3diiddiddBIII")
_SYNC = struct.Struct("!dd")
_IMAGE = struct.Struct("!d3d")


def encode(kind: PacketType, session: int, seq: int, sent_s: float, body: Body = None) -> bytes:
    """One datagram of ``kind`` with ``body`` (None for SYNC_REQUEST, EMERGENCY and BYE)."""
    payload = _encode_body(kind, body)
    head = _HEADER.pack(
        MAGIC, VERSION, int(kind), 0, session & 0xFFFFFFFF, seq & 0xFFFFFFFF, sent_s, len(payload)
    )
    data = head + payload
    return data + _CRC.pack(zlib.crc32(data))


def _encode_body(kind: PacketType, body: Body) -> bytes:
    if kind == PacketType.HELLO:
        assert isinstance(body, Hello)
        return _HELLO.pack(*np.asarray(body.q0_m, dtype=float), body.period_s)
    if kind == PacketType.COMMAND:
        assert isinstance(body, Command)
        rows = np.ascontiguousarray(body.rows_rad, dtype=">f8")
        if rows.ndim != 2 or rows.shape[1] != 4 or not 1 <= len(rows) <= MAX_PLAN_ROWS:
            raise WireError("value", f"a plan must be (k, 4) with 1..{MAX_PLAN_ROWS} rows")
        head = _COMMAND_HEAD.pack(body.period_s, body.apply_robot_s, body.offset_s, len(rows))
        return head + rows.tobytes()
    if kind == PacketType.MEASUREMENT:
        assert isinstance(body, Measurement)
        b = body
        return _MEAS.pack(
            *np.asarray(b.encoders_m, dtype=float),
            *np.asarray(b.blocks_m, dtype=float),
            *np.asarray(b.tip_m, dtype=float),
            b.cmd_seq, b.cmd_row, b.cmd_sent_ctrl_s, b.cmd_applied_s, b.rx_seq,
            b.rx_sent_ctrl_s, b.rx_received_s, b.holding, b.watchdog_holds, b.late_steps,
            b.steps,
        )  # fmt: skip
    if kind == PacketType.SYNC_REPLY:
        assert isinstance(body, SyncReply)
        return _SYNC.pack(body.t1_ctrl_s, body.t2_s)
    if kind == PacketType.IMAGE:
        assert isinstance(body, Image)
        return _IMAGE.pack(body.captured_s, *np.asarray(body.tip_m, dtype=float))
    return b""


def decode(data: bytes) -> tuple[Header, Body]:
    """The header and body of a datagram.

    Raises:
        WireError: the datagram is not a valid packet of this format (see the module docstring).
    """
    n = len(data)
    if n > MAX_DATAGRAM:
        raise WireError("oversize", f"datagram of {n} bytes is over {MAX_DATAGRAM}")
    if n < HEADER_BYTES + TRAILER_BYTES:
        raise WireError("truncated", f"datagram of {n} bytes is shorter than a header")
    magic, version, kind, _, session, seq, sent_s, length = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("magic", f"foreign datagram (magic {magic!r})")
    if version != VERSION:
        raise WireError("version", f"wire version {version} is not {VERSION}")
    if n != HEADER_BYTES + length + TRAILER_BYTES:
        raise WireError("truncated", f"body length {length} does not match {n} bytes")
    (crc,) = _CRC.unpack_from(data, n - TRAILER_BYTES)
    if zlib.crc32(memoryview(data)[: n - TRAILER_BYTES]) != crc:
        raise WireError("checksum", "checksum mismatch")
    try:
        ptype = PacketType(kind)
    except ValueError:
        raise WireError("type", f"unknown packet type {kind}") from None
    body = _decode_body(ptype, memoryview(data)[HEADER_BYTES : HEADER_BYTES + length])
    return Header(ptype, session, seq, sent_s), body


def _expect(size: int, got: int, kind: PacketType) -> None:
    if got != size:
        raise WireError("length", f"{kind.name} body of {got} bytes, expected {size}")


def _decode_body(kind: PacketType, body: memoryview) -> Body:
    if kind == PacketType.HELLO:
        _expect(_HELLO.size, len(body), kind)
        v = _HELLO.unpack(body)
        hello = Hello(np.array(v[:4]), v[4])
        if not (np.isfinite(hello.q0_m).all() and math.isfinite(v[4]) and v[4] > 0):
            raise WireError("value", "HELLO with a non-finite start or period")
        return hello
    if kind == PacketType.COMMAND:
        if len(body) < _COMMAND_HEAD.size:
            raise WireError("length", "COMMAND body shorter than its head")
        period, apply_s, offset, k = _COMMAND_HEAD.unpack_from(body)
        _expect(_COMMAND_HEAD.size + 32 * k, len(body), kind)
        if not 1 <= k <= MAX_PLAN_ROWS:
            raise WireError("value", f"COMMAND with {k} rows (1..{MAX_PLAN_ROWS})")
        rows = np.frombuffer(body, dtype=">f8", offset=_COMMAND_HEAD.size).astype(float)
        rows = rows.reshape(k, 4)
        if not (np.isfinite(rows).all() and math.isfinite(period) and period > 0):
            raise WireError("value", "COMMAND with non-finite rows or period")
        if not math.isfinite(offset):
            raise WireError("value", "COMMAND with a non-finite clock offset")
        return Command(rows, period, apply_s, offset)
    if kind == PacketType.MEASUREMENT:
        _expect(_MEAS.size, len(body), kind)
        v = _MEAS.unpack(body)
        return Measurement(np.array(v[0:4]), np.array(v[4:8]), np.array(v[8:11]), *v[11:])
    if kind == PacketType.SYNC_REPLY:
        _expect(_SYNC.size, len(body), kind)
        return SyncReply(*_SYNC.unpack(body))
    if kind == PacketType.IMAGE:
        _expect(_IMAGE.size, len(body), kind)
        v = _IMAGE.unpack(body)
        if not all(math.isfinite(x) for x in v):
            raise WireError("value", "IMAGE with a non-finite capture time or tip")
        return Image(v[0], np.array(v[1:4]))
    _expect(0, len(body), kind)
    return None
