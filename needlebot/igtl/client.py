"""A navigation client over TCP (pyigtl's message classes, the framing of :mod:`.wire`): every
message received is kept in order with its receipt time, for waiting on and for a transcript.

pyigtl's own ``OpenIGTLinkClient`` keeps only the newest message per device name, which would
lose the position stream and the order of replies; hence this small client.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from pyigtl import MessageBase

from needlebot.core.errors import RunError
from needlebot.igtl.wire import MessageReader, MessageWriter, PeerClosed, ProtocolError, describe

#: Largest body the client accepts (bytes): a confirmation IMAGE is megabytes.
CLIENT_MAX_BODY_BYTES = 1 << 30


@dataclass(frozen=True)
class Received:
    """A message and when it arrived (``time.time()``, s)."""

    at_s: float
    message: MessageBase


class IgtlClient:
    """Connects to ``host:port`` and reads in a thread; ``transcript`` is one line per message,
    ``>`` sent, ``<`` received."""

    def __init__(self, host: str, port: int, timeout_s: float = 5.0) -> None:
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as exc:
            raise RunError(f"cannot connect to {host}:{port}: {exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(0.05)
        self.writer = MessageWriter(self.sock)
        self.received: list[Received] = []
        self.transcript: list[str] = []
        self.closed_by_peer = False
        self._t0 = time.time()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="igtl-client-read", daemon=True)
        self._thread.start()

    def _line(self, arrow: str, message: MessageBase, at_s: float) -> str:
        return f"{at_s - self._t0:8.3f} s {arrow} {describe(message)}"

    def _read(self) -> None:
        reader = MessageReader(self.sock, max_body_bytes=CLIENT_MAX_BODY_BYTES)
        while not self._stop.is_set():
            try:
                message = reader.read()
            except (PeerClosed, ProtocolError, OSError):
                with self._cond:
                    self.closed_by_peer = True
                    self._cond.notify_all()
                return
            if message is None:
                continue
            now = time.time()
            with self._cond:
                self.received.append(Received(now, message))
                self.transcript.append(self._line("<", message, now))
                self._cond.notify_all()

    def send(self, message: MessageBase) -> None:
        now = time.time()
        message.timestamp = now
        with self._cond:
            self.transcript.append(self._line(">", message, now))
        self.writer.send(message)

    def wait_for(
        self, match: Callable[[MessageBase], bool], timeout_s: float = 10.0, start: int = 0
    ) -> Received:
        """The first message from index ``start`` on that ``match``es, waiting up to
        ``timeout_s``; RunError when none comes."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for r in self.received[start:]:
                    if match(r.message):
                        return r
                left = deadline - time.monotonic()
                if left <= 0 or self.closed_by_peer:
                    why = (
                        "the server closed the connection"
                        if self.closed_by_peer
                        else (f"nothing matching within {timeout_s:g} s")
                    )
                    raise RunError(f"waiting for a reply: {why}")
                self._cond.wait(left)

    def mark(self) -> int:
        """The index of the next message to arrive (for ``wait_for(start=...)``)."""
        with self._cond:
            return len(self.received)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()


def named(device: str, kind: str | None = None) -> Callable[[MessageBase], bool]:
    """A matcher: device name ``device`` (and type ``kind`` when given)."""
    return lambda m: m.device_name == device and (kind is None or m.message_type == kind)
