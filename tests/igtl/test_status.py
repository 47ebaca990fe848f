"""The STATUS message byte for byte against the OpenIGTLink specification: the 58-byte header
(version, type, device name, timestamp, body size, CRC-64 ECMA-182 of the body) and the body
(uint16 code, int64 sub-code, char[20] error name, the NUL-terminated status string)."""

from __future__ import annotations

import struct

import pytest
from pyigtl.messages import CRC64

from needlebot.igtl.status import STATUS_HEADER_BYTES, StatusCode, StatusMessage
from needlebot.igtl.wire import HEADER_BYTES, ProtocolError, decode, parse_header

ECMA_182 = 0x42F0E1EBA9EA3693


def crc64_ecma182(data: bytes) -> int:
    """Bitwise CRC-64/ECMA-182 (MSB first, init 0, no final xor), written from the standard."""
    crc = 0
    for byte in data:
        crc ^= byte << 56
        for _ in range(8):
            crc = ((crc << 1) ^ ECMA_182) if crc & (1 << 63) else (crc << 1)
            crc &= (1 << 64) - 1
    return crc


def test_crc64_is_ecma182() -> None:
    # the catalogued check value of CRC-64/ECMA-182 over "123456789"
    assert crc64_ecma182(b"123456789") == 0x6C40DF5F0B497347
    assert CRC64(b"123456789") == 0x6C40DF5F0B497347


def test_status_packs_byte_for_byte() -> None:
    msg = StatusMessage(
        StatusCode.CONFIG_ERROR, -3, "TARGET", "unreachable", timestamp=1700000000.5,
        device_name="TARGET",
    )  # fmt: skip
    packed = msg.pack()
    body = (
        struct.pack(">H", 10)
        + struct.pack(">q", -3)
        + b"TARGET" + b"\0" * 14
        + b"unreachable\0"
    )  # fmt: skip
    header = (
        struct.pack(">H", 1)
        + b"STATUS" + b"\0" * 6
        + b"TARGET" + b"\0" * 14
        + struct.pack(">II", 1700000000, 0x80000000)  # seconds, then 2^-32 fractions: 0.5 s
        + struct.pack(">Q", len(body))
        + struct.pack(">Q", crc64_ecma182(body))
    )  # fmt: skip
    assert len(header) == HEADER_BYTES == 58
    assert len(body) == STATUS_HEADER_BYTES + len("unreachable") + 1
    assert packed == header + body


def test_status_round_trip_through_the_framing() -> None:
    msg = StatusMessage(StatusCode.ACCESS_DENIED, 7, "E" * 20, "no calibration", device_name="T")
    data = msg.pack()
    fields = parse_header(data[:HEADER_BYTES], 1 << 20)
    back = decode(fields, data[HEADER_BYTES:])
    assert isinstance(back, StatusMessage)
    assert (back.code, back.subcode, back.error_name, back.status_string) == (
        5, 7, "E" * 20, "no calibration",
    )  # fmt: skip
    assert back.code_name == "ACCESS_DENIED"


def test_status_refuses_a_long_error_name_and_a_short_body() -> None:
    with pytest.raises(ValueError, match="20"):
        StatusMessage(StatusCode.OK, 0, "X" * 21)
    data = StatusMessage(StatusCode.OK, 0, "OK", "").pack()
    body = data[HEADER_BYTES:][:20]  # cut into the fixed part
    header = bytearray(data[:HEADER_BYTES])
    header[42:50] = struct.pack(">Q", len(body))
    header[50:58] = struct.pack(">Q", CRC64(body))
    with pytest.raises(ProtocolError, match="malformed") as err:
        decode(parse_header(bytes(header), 1 << 20), body)
    assert not err.value.fatal
