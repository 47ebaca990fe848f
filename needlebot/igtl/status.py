"""The OpenIGTLink STATUS message, on pyigtl's message base (pyigtl has none).

Body (big-endian, OpenIGTLink protocol, ``status.md``): status code ``uint16``, sub-code
``int64``, error name ``char[20]`` (NUL-padded), then the status message string; the reference
library (``igtl_status.c``) ends the string with a NUL, counted in the body size, and so does
this one. The 58-byte header and its CRC-64 (ECMA-182) of the body are pyigtl's.
"""

from __future__ import annotations

import struct
from enum import IntEnum

from pyigtl import MessageBase

#: Bytes of the fixed part of a STATUS body: code, sub-code, error name.
STATUS_HEADER_BYTES = 30
#: Length of the error-name field (bytes).
ERROR_NAME_BYTES = 20
_FIXED = struct.Struct(">Hq20s")


class StatusCode(IntEnum):
    """The protocol's status codes."""

    INVALID = 0
    OK = 1
    UNKNOWN_ERROR = 2
    PANIC = 3
    NOT_FOUND = 4
    ACCESS_DENIED = 5
    BUSY = 6
    TIME_OUT = 7
    OVERFLOW = 8
    CHECKSUM_ERROR = 9
    CONFIG_ERROR = 10
    RESOURCE_ERROR = 11
    ILLEGAL_INSTRUCTION = 12
    NOT_READY = 13
    MANUAL_MODE = 14
    DISABLED = 15
    NOT_PRESENT = 16
    UNKNOWN_VERSION = 17
    HARDWARE_FAILURE = 18
    SHUTDOWN = 19


class StatusMessage(MessageBase):  # type: ignore[misc]
    """A STATUS message: ``code`` (a :class:`StatusCode`), device-specific ``subcode``,
    ``error_name`` (ASCII, at most 20 bytes) and a free ``status_string``."""

    def __init__(
        self,
        code: int = StatusCode.OK,
        subcode: int = 0,
        error_name: str = "",
        status_string: str = "",
        timestamp: float | None = None,
        device_name: str | None = None,
    ) -> None:
        super().__init__(timestamp=timestamp, device_name=device_name)
        self._message_type = "STATUS"
        name = error_name.encode("ascii")
        if len(name) > ERROR_NAME_BYTES:
            raise ValueError(
                f"STATUS error name {error_name!r} is {len(name)} bytes, beyond {ERROR_NAME_BYTES}"
            )
        if not 0 <= int(code) <= 0xFFFF:
            raise ValueError(f"STATUS code {code} is not a uint16")
        self.code = int(code)
        self.subcode = int(subcode)
        self.error_name = error_name
        self.status_string = status_string
        self._valid_message = True

    @property
    def code_name(self) -> str:
        """The code's protocol name (``OK``, ``ACCESS_DENIED``, ...), or its number."""
        try:
            return StatusCode(self.code).name
        except ValueError:
            return str(self.code)

    def content_asstring(self) -> str:
        return (
            f"Code: {self.code_name}\nSubcode: {self.subcode}\nError name: {self.error_name}\n"
            f"Status: {self.status_string}"
        )

    def _pack_content(self) -> bytes:
        fixed = _FIXED.pack(self.code, self.subcode, self.error_name.encode("ascii"))
        return fixed + self.status_string.encode("utf8") + b"\0"

    def _unpack_content(self, content: bytes) -> None:
        if len(content) < STATUS_HEADER_BYTES:
            raise ValueError(
                f"STATUS body of {len(content)} bytes is shorter than its "
                f"{STATUS_HEADER_BYTES}-byte fixed part"
            )
        code, subcode, name = _FIXED.unpack(content[:STATUS_HEADER_BYTES])
        self.code, self.subcode = int(code), int(subcode)
        self.error_name = name.split(b"\0", 1)[0].decode("ascii", "replace")
        text = content[STATUS_HEADER_BYTES:].split(b"\0", 1)[0]
        self.status_string = text.decode("utf8", "replace")
