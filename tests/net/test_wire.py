"""The wire format: every packet type round-trips; malformed, truncated, foreign and corrupted
datagrams raise WireError with their kind; the guard counts duplicates and replays."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest

from needlebot.net.guard import WINDOW, PacketGuard
from needlebot.net.wire import (
    HEADER_BYTES,
    MAX_DATAGRAM,
    TO_CONTROLLER,
    TO_ROBOT,
    Command,
    Hello,
    Image,
    Measurement,
    PacketType,
    SyncReply,
    WireError,
    decode,
    encode,
)


def _measurement() -> Measurement:
    return Measurement(
        np.arange(4.0), np.arange(4.0) + 1, np.arange(3.0) + 2, 7, 3, 1.25, 1.5, 9, 1.75, 2.0,
        1, 2, 3, 4,
    )  # fmt: skip


def test_every_type_round_trips():
    plan = np.linspace(-1, 1, 40).reshape(10, 4)
    cases = [
        (PacketType.HELLO, Hello(np.array([1e-3, -2e-3, 3e-3, 0.0]), 0.01)),
        (PacketType.COMMAND, Command(plan, 0.01, 12.5, -0.05)),
        (PacketType.COMMAND, Command(plan[:1], 0.01, math.nan, 0.0)),
        (PacketType.MEASUREMENT, _measurement()),
        (PacketType.SYNC_REPLY, SyncReply(1.0, 2.0)),
        (PacketType.IMAGE, Image(0.25, np.array([1e-3, -2e-3, -0.05]))),
        (PacketType.SYNC_REQUEST, None),
        (PacketType.EMERGENCY, None),
        (PacketType.BYE, None),
    ]
    for kind, body in cases:
        header, got = decode(encode(kind, 0xDEADBEEF, 42, 123.456, body))
        assert (header.type, header.session, header.seq, header.sent_s) == (
            kind, 0xDEADBEEF, 42, 123.456,
        )  # fmt: skip
        if body is None:
            assert got is None
            continue
        for a, b in zip(body, got, strict=True):
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            elif isinstance(a, float) and math.isnan(a):
                assert math.isnan(b)
            else:
                assert a == b


def _kind(data: bytes) -> str:
    with pytest.raises(WireError) as info:
        decode(data)
    return info.value.kind


def _recrc(data: bytes) -> bytes:
    body = data[:-4]
    return body + struct.pack("!I", zlib.crc32(body))


def test_malformed_datagrams_are_refused_by_kind():
    good = encode(PacketType.COMMAND, 1, 2, 3.0, Command(np.zeros((3, 4)), 0.01, 1.0, 0.0))
    assert _kind(b"") == "truncated"
    assert _kind(good[: HEADER_BYTES + 2]) == "truncated"
    assert _kind(good[:-1]) == "truncated"
    assert _kind(good + b"\0") == "truncated"
    assert _kind(b"XXXX" + good[4:]) == "magic"
    assert _kind(_recrc(good[:4] + bytes([9]) + good[5:])) == "version"
    assert _kind(_recrc(good[:5] + bytes([200]) + good[6:])) == "type"
    flipped = bytearray(good)
    flipped[HEADER_BYTES + 5] ^= 0x10
    assert _kind(bytes(flipped)) == "checksum"
    assert _kind(b"\0" * (MAX_DATAGRAM + 1)) == "oversize"
    # a plan whose row count disagrees with the body's length
    bad_rows = bytearray(good)
    struct.pack_into("!H", bad_rows, HEADER_BYTES + 24, 5)
    assert _kind(_recrc(bytes(bad_rows))) == "length"
    nan_plan = encode(PacketType.COMMAND, 1, 2, 3.0, Command(np.full((1, 4), np.nan), 0.01, 1, 0))
    assert _kind(nan_plan) == "value"


def test_malformed_images_are_refused_by_kind():
    image = encode(PacketType.IMAGE, 1, 2, 3.0, Image(1.0, np.zeros(3)))
    assert _kind(encode(PacketType.IMAGE, 1, 2, 3.0, Image(1.0, np.array([0, np.nan, 0])))) == (
        "value"
    )
    assert _kind(encode(PacketType.IMAGE, 1, 2, 3.0, Image(np.inf, np.zeros(3)))) == "value"
    # a valid datagram of another type relabelled IMAGE: a body of the wrong size
    assert _kind(_recrc(image[:5] + bytes([PacketType.BYE]) + image[6:])) == "length"
    sync = encode(PacketType.SYNC_REPLY, 1, 2, 3.0, SyncReply(1.0, 2.0))
    assert _kind(_recrc(sync[:5] + bytes([PacketType.IMAGE]) + sync[6:])) == "length"
    # a measurement body one byte short, checksummed as if right
    meas = encode(PacketType.MEASUREMENT, 1, 2, 3.0, _measurement())
    short = meas[: HEADER_BYTES - 4] + struct.pack("!I", len(meas) - HEADER_BYTES - 5)
    short += meas[HEADER_BYTES:-5]
    assert _kind(_recrc(short + b"\0\0\0\0")) == "length"


def test_random_bytes_never_decode():
    rng = np.random.default_rng(0)
    for n in rng.integers(0, 600, 300):
        with pytest.raises(WireError):
            decode(rng.bytes(int(n)))


def test_guard_counts_duplicates_and_replays():
    guard = PacketGuard()
    data = encode(PacketType.COMMAND, 5, 0, 0.0, Command(np.zeros((1, 4)), 0.01, 0.0, 0.0))
    header, _ = decode(data)
    assert guard.accept(header)
    assert not guard.accept(header)
    assert guard.accept(header._replace(seq=WINDOW + 10))
    assert guard.accept(header._replace(seq=WINDOW))  # reordered, within the window: kept
    assert not guard.accept(header._replace(seq=5))  # never seen, but older than the window
    assert guard.dropped == {"duplicate": 1, "replayed": 1}
    # another type keeps its own sequence
    assert guard.accept(header._replace(type=PacketType.SYNC_REQUEST, seq=0))


def test_guard_opens_and_admits_only_the_sessions_packets_of_its_direction():
    """What both processes do with a datagram before they use it (``PacketGuard.open`` and
    ``admit``): malformed, foreign session, foreign sender, a kind of the other direction."""
    peer, other = ("127.0.0.1", 1), ("127.0.0.1", 2)
    guard = PacketGuard()
    assert guard.open(b"NDLB") is None
    sync = guard.open(encode(PacketType.SYNC_REPLY, 5, 0, 0.0, SyncReply(1.0, 2.0)))
    assert sync is not None
    header = sync[0]
    assert not guard.admit(header, peer, 5, None, TO_CONTROLLER)  # no session yet
    assert not guard.admit(header, peer, 6, peer, TO_CONTROLLER)
    assert not guard.admit(header, other, 5, peer, TO_CONTROLLER)
    assert not guard.admit(header, peer, 5, peer, TO_ROBOT)  # the robot's own kind coming back
    assert guard.admit(header, peer, 5, peer, TO_CONTROLLER)
    assert not guard.admit(header, peer, 5, peer, TO_CONTROLLER)  # and only once
    assert guard.counts() == {
        "received": 2,
        "malformed": 1,
        "dropped": {"malformed_truncated": 1, "foreign": 4, "duplicate": 1},
    }
    assert TO_ROBOT.isdisjoint(TO_CONTROLLER) and TO_ROBOT | TO_CONTROLLER == set(PacketType)
