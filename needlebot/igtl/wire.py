"""OpenIGTLink framing over a TCP socket, with the checks a server needs against bad clients.

A message is the 58-byte header (version, type, device name, timestamp, body size, CRC-64 of
the body) and its body. :class:`MessageReader` reads one message at a time and refuses, with a
:class:`ProtocolError`, a header that is not OpenIGTLink (garbage: the stream cannot be followed
any further), a body larger than the limit (not read: the connection must end), a wrong CRC or
an unknown type (the body is read, so the stream stays in step and the next message is fine).
"""

from __future__ import annotations

import re
import socket
import struct
import threading
import time

from pyigtl import (
    ImageMessage,
    MessageBase,
    PointMessage,
    PositionMessage,
    StringMessage,
    TransformMessage,
)
from pyigtl.messages import CRC64

from needlebot.igtl.status import StatusCode, StatusMessage

#: Header size (bytes), fixed by the protocol.
HEADER_BYTES = 58
#: Largest body accepted by default (bytes): far above any command, target or calibration.
MAX_BODY_BYTES = 1 << 20
#: How long a started message may stall before the peer is given up (s).
STALL_TIMEOUT_S = 5.0
_HEADER = struct.Struct(">H12s20sIIQQ")
#: A type name: upper-case letters, digits and underscores (``TRANSFORM``, ``GET_STATUS``).
_TYPE_NAME = re.compile(rb"[A-Z][A-Z0-9_]{0,11}")
_PRINTABLE = re.compile(rb"[\x20-\x7e]*")

#: The message types understood, by type name.
MESSAGE_TYPES: dict[str, type[MessageBase]] = {
    "STRING": StringMessage,
    "TRANSFORM": TransformMessage,
    "POINT": PointMessage,
    "POSITION": PositionMessage,
    "IMAGE": ImageMessage,
    "STATUS": StatusMessage,
}


class ProtocolError(Exception):
    """A message that breaks the protocol.

    Attributes:
        code: the STATUS code to answer with.
        fatal: the stream cannot be followed any further (garbage header, huge body).
        device_name: the offending message's device name, when its header was sound.
    """

    def __init__(self, text: str, code: StatusCode, fatal: bool, device_name: str = "") -> None:
        super().__init__(text)
        self.code = code
        self.fatal = fatal
        self.device_name = device_name


class PeerClosed(Exception):
    """The peer closed the connection (``mid_message``: in the middle of a message)."""

    def __init__(self, mid_message: bool) -> None:
        super().__init__("the peer closed the connection" + (" mid-message" if mid_message else ""))
        self.mid_message = mid_message


def _field(raw: bytes, what: str) -> str:
    """A NUL-padded ASCII field; garbage after the first NUL or unprintable bytes refused."""
    text, _, pad = raw.partition(b"\0")
    if pad.strip(b"\0") or not _PRINTABLE.fullmatch(text):
        raise ProtocolError(
            f"not an OpenIGTLink header: the {what} field is not NUL-padded ASCII ({raw!r})",
            StatusCode.ILLEGAL_INSTRUCTION,
            fatal=True,
        )
    return text.decode("ascii")


def parse_header(header: bytes, max_body_bytes: int) -> dict:
    """The fields of a 58-byte header as pyigtl's ``unpack`` wants them, plus ``crc``.

    Raises:
        ProtocolError: a version other than 1 or 2, a type or device name that is not ASCII, or
            a body larger than ``max_body_bytes`` (all fatal).
    """
    version, type_raw, name_raw, sec, frac, size, crc = _HEADER.unpack(header)
    if version not in (1, 2):
        raise ProtocolError(
            f"not an OpenIGTLink header: version {version} (expected 1 or 2)",
            StatusCode.UNKNOWN_VERSION,
            fatal=True,
        )
    type_name = _field(type_raw, "type")
    if not _TYPE_NAME.fullmatch(type_name.encode("ascii")):
        raise ProtocolError(
            f"not an OpenIGTLink header: type {type_name!r} is not a type name",
            StatusCode.ILLEGAL_INSTRUCTION,
            fatal=True,
        )
    device = _field(name_raw, "device name")
    if size > max_body_bytes:
        raise ProtocolError(
            f"{type_name} {device!r} announces a {size}-byte body, beyond the "
            f"{max_body_bytes}-byte limit",
            StatusCode.RESOURCE_ERROR,
            fatal=True,
            device_name=device,
        )
    stamp = MessageBase.parse_header(header)["timestamp"]
    return {
        "header_version": version,
        "message_type": type_name,
        "device_name": device,
        "timestamp": stamp,
        "body_size": size,
        "crc": crc,
    }


def decode(fields: dict, body: bytes) -> MessageBase:
    """The message of a parsed header and its body.

    Raises:
        ProtocolError (not fatal): a wrong CRC, an unknown type, or a body its type cannot
            unpack.
    """
    device, type_name = fields["device_name"], fields["message_type"]
    if CRC64(body) != fields["crc"]:
        raise ProtocolError(
            f"{type_name} {device!r}: wrong CRC-64 (header {fields['crc']:#018x}, body "
            f"{CRC64(body):#018x})",
            StatusCode.CHECKSUM_ERROR,
            fatal=False,
            device_name=device,
        )
    cls = MESSAGE_TYPES.get(type_name)
    if cls is None:
        raise ProtocolError(
            f"unknown message type {type_name!r} (device {device!r}); understood: "
            + ", ".join(sorted(MESSAGE_TYPES)),
            StatusCode.ILLEGAL_INSTRUCTION,
            fatal=False,
            device_name=device,
        )
    message = cls()
    try:
        message.unpack(fields, body)
    except Exception as exc:  # noqa: BLE001 - any unpacking failure is the sender's fault
        raise ProtocolError(
            f"{type_name} {device!r}: malformed {len(body)}-byte body ({type(exc).__name__}: "
            f"{exc})",
            StatusCode.ILLEGAL_INSTRUCTION,
            fatal=False,
            device_name=device,
        ) from None
    return message


class MessageReader:
    """Reads whole messages from a connected socket (its timeout is used as a poll interval).

    ``read()`` returns the next message, or None when nothing has started arriving within one
    poll interval (so the caller can check a stop flag).
    """

    def __init__(
        self,
        sock: socket.socket,
        max_body_bytes: int = MAX_BODY_BYTES,
        stall_timeout_s: float = STALL_TIMEOUT_S,
    ) -> None:
        self.sock = sock
        self.max_body_bytes = max_body_bytes
        self.stall_timeout_s = stall_timeout_s
        self._buffer = bytearray()

    def _fill(self, n: int, started: bool) -> bool:
        """Make the buffer hold at least ``n`` bytes; False when idle (nothing started)."""
        last = time.monotonic()
        while len(self._buffer) < n:
            try:
                chunk = self.sock.recv(max(n - len(self._buffer), 65536))
            except (TimeoutError, BlockingIOError):
                if not started and not self._buffer:
                    return False
                if time.monotonic() - last > self.stall_timeout_s:
                    raise ProtocolError(
                        f"a message stalled for {self.stall_timeout_s:g} s after "
                        f"{len(self._buffer)} bytes",
                        StatusCode.TIME_OUT,
                        fatal=True,
                    ) from None
                continue
            if not chunk:
                raise PeerClosed(mid_message=started or bool(self._buffer))
            self._buffer += chunk
            last = time.monotonic()
        return True

    def read(self) -> MessageBase | None:
        if not self._fill(HEADER_BYTES, started=False):
            return None
        header = bytes(self._buffer[:HEADER_BYTES])
        fields = parse_header(header, self.max_body_bytes)
        total = HEADER_BYTES + fields["body_size"]
        self._fill(total, started=True)
        body = bytes(self._buffer[HEADER_BYTES:total])
        del self._buffer[:total]
        return decode(fields, body)


class MessageWriter:
    """Sends messages on a socket, one at a time (a lock: several threads send)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._lock = threading.Lock()

    def send(self, message: MessageBase) -> None:
        data = message.pack()
        with self._lock:
            self.sock.sendall(data)


def describe(message: MessageBase) -> str:
    """One line for a transcript: type, device name and the content in short."""
    kind, name = message.message_type, message.device_name
    if isinstance(message, StringMessage):
        return f"{kind} {name} {message.string!r}"
    if isinstance(message, StatusMessage):
        text = f" {message.status_string!r}" if message.status_string else ""
        return f"{kind} {name} {message.code_name} [{message.error_name}]{text}"
    if isinstance(message, TransformMessage):
        t = message.matrix[:3, 3]
        return f"{kind} {name} t = ({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}) mm"
    if isinstance(message, PointMessage):
        p = message.positions[0] if message.positions is not None else None
        where = "" if p is None else f" ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) mm"
        return f"{kind} {name}{where}"
    if isinstance(message, ImageMessage):
        return f"{kind} {name} {tuple(message.image.shape)} {message.world_coordinate_system}"
    return f"{kind} {name}"
