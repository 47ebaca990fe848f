"""The OpenIGTLink server: one navigation client at a time over TCP, in front of the robot.

Threads: the acceptor (a second client while one is served gets a STATUS ``BUSY`` and is
closed: refused, not read-only), the client's reader (each message through the workphases,
the replies sent back), and the streamer (the workphases' :meth:`poll` at the stream rate, 20 Hz
by default, on a fixed schedule). A bad client (garbage, a huge body, a stall) is logged, told
why in a STATUS where the stream still allows, and dropped; a wrong CRC or an unknown type is
answered with a STATUS and the connection goes on. When a client goes, a move under way is
braked to rest and the robot holds; the next client is served.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from pyigtl import MessageBase

from needlebot.core.errors import UserError
from needlebot.igtl.phases import Workphases
from needlebot.igtl.status import StatusCode, StatusMessage
from needlebot.igtl.wire import (
    MAX_BODY_BYTES,
    MessageReader,
    MessageWriter,
    PeerClosed,
    ProtocolError,
    describe,
)

log = logging.getLogger(__name__)

#: The OpenIGTLink port (3D Slicer's default).
DEFAULT_PORT = 18944
#: Poll interval of blocking socket reads (s): how soon a stop request is seen.
_POLL_S = 0.05


@dataclass(frozen=True)
class ServerParams:
    """Attributes: host and port to listen on (port 0: any free port), the stream rate (Hz),
    the largest message body accepted (bytes)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    stream_hz: float = 20.0
    max_body_bytes: int = MAX_BODY_BYTES

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise UserError(f"port must be in 0..65535, got {self.port}")
        if not 0 < self.stream_hz <= 200:
            raise UserError(f"stream rate must be in (0, 200] Hz, got {self.stream_hz}")


class IgtlServer:
    """Serves ``phases`` (and through it the robot) to one client at a time.

    ``on_message``: called with (direction ``"in"``/``"out"``, message) for a transcript.
    ``confirmation``: makes the confirmation IMAGE of the robot as it is now; sent after
    HAS_REACHED_TARGET (rendered outside the lock: commands are still served meanwhile).
    """

    def __init__(
        self,
        phases: Workphases,
        params: ServerParams | None = None,
        on_message: Callable[[str, MessageBase], None] | None = None,
        confirmation: Callable[[], MessageBase] | None = None,
    ) -> None:
        params = params if params is not None else ServerParams()
        self.confirmation = confirmation
        self.phases, self.params, self.on_message = phases, params, on_message
        self._lock = threading.Lock()  # the workphases: the reader and the streamer share them
        self._stop = threading.Event()
        try:
            self._listener = socket.create_server((params.host, params.port))
        except OSError as exc:
            raise UserError(
                f"cannot listen on {params.host}:{params.port}: {exc.strerror or exc}"
            ) from None
        self._listener.settimeout(_POLL_S)
        self.address: tuple[str, int] = self._listener.getsockname()[:2]
        self._busy = threading.Event()
        self._threads: list[threading.Thread] = []
        self.clients_served = 0
        self.clients_refused = 0
        self.bad_messages = 0

    # ------------------------------------------------------------------ lifetime
    def start(self) -> None:
        t = threading.Thread(target=self.serve_forever, name="igtl-accept", daemon=True)
        t.start()
        self._threads.append(t)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._listener.close()

    def serve_forever(self) -> None:
        log.info("OpenIGTLink server listening on %s:%d", *self.address)
        while not self._stop.is_set():
            try:
                conn, peer = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    break
                raise
            if self._busy.is_set():
                self._refuse(conn, peer)
                continue
            self._busy.set()
            t = threading.Thread(
                target=self._serve_client, args=(conn, peer), name="igtl-client", daemon=True
            )
            t.start()
            self._threads = [x for x in self._threads if x.is_alive()] + [t]

    def _refuse(self, conn: socket.socket, peer: tuple) -> None:
        self.clients_refused += 1
        log.warning("refused %s:%d: another client is being served", peer[0], peer[1])
        try:
            conn.settimeout(1.0)
            text = "another navigation client is connected; one client at a time"
            MessageWriter(conn).send(
                StatusMessage(StatusCode.BUSY, 0, "BUSY", text, device_name="CURRENT_STATUS")
            )
        except OSError:
            pass
        finally:
            conn.close()

    # ------------------------------------------------------------------ one client
    def _send(self, writer: MessageWriter, message: MessageBase) -> None:
        writer.send(message)
        if self.on_message is not None:
            self.on_message("out", message)
        log.debug("out %s", describe(message))

    def _serve_client(self, conn: socket.socket, peer: tuple) -> None:
        who = f"{peer[0]}:{peer[1]}"
        log.info("client %s connected", who)
        self.clients_served += 1
        conn.settimeout(_POLL_S)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        reader = MessageReader(conn, self.params.max_body_bytes)
        writer = MessageWriter(conn)
        done = threading.Event()
        streamer = threading.Thread(
            target=self._stream, args=(writer, done), name="igtl-stream", daemon=True
        )
        streamer.start()
        try:
            self._read_loop(reader, writer, who)
        except PeerClosed as exc:
            log.info("client %s: %s", who, exc)
        except OSError as exc:
            log.warning("client %s: connection error: %s", who, exc)
        finally:
            done.set()
            streamer.join(timeout=2.0)
            with self._lock:
                self.phases.client_lost()
            self._busy.clear()  # before the close: a client seeing it closed may come back
            conn.close()
            log.info("client %s gone; the robot holds; serving the next client", who)

    def _read_loop(self, reader: MessageReader, writer: MessageWriter, who: str) -> None:
        while not self._stop.is_set():
            try:
                message = reader.read()
            except ProtocolError as exc:
                self.bad_messages += 1
                log.warning("client %s: %s", who, exc)
                device = exc.device_name or "CURRENT_STATUS"
                try:
                    self._send(writer, StatusMessage(exc.code, 0, exc.code.name[:20], str(exc),
                                                     device_name=device))  # fmt: skip
                except OSError:
                    return
                if exc.fatal:
                    log.warning("client %s dropped: its stream cannot be followed", who)
                    return
                continue
            if message is None:
                continue
            if self.on_message is not None:
                self.on_message("in", message)
            log.debug("in %s", describe(message))
            with self._lock:
                replies = self.phases.handle(message)
            for reply in replies:
                self._send(writer, reply)

    def _confirmation(self) -> MessageBase:
        """The confirmation IMAGE, or a STATUS saying why there is none."""
        assert self.confirmation is not None
        try:
            return self.confirmation()
        except Exception as exc:  # noqa: BLE001 - a failed scan must not end the stream
            log.exception("the confirmation scan failed")
            text = f"confirmation scan failed: {type(exc).__name__}: {exc}"
            return StatusMessage(
                StatusCode.UNKNOWN_ERROR, 0, "CONFIRMATION", text, device_name="CONFIRMATION"
            )

    def _stream(self, writer: MessageWriter, done: threading.Event) -> None:
        period = 1.0 / self.params.stream_hz
        next_s = time.perf_counter()
        wait_sample = getattr(self.phases.robot, "wait_next_sample", None)
        while not done.is_set() and not self._stop.is_set():
            if wait_sample is not None:
                wait_sample(period)  # send right after the robot samples: a fresh pose
            with self._lock:
                messages = self.phases.poll()
                confirm, self.phases.confirmation_due = self.phases.confirmation_due, False
            try:
                for m in messages:
                    self._send(writer, m)
                if confirm and self.confirmation is not None:
                    self._send(writer, self._confirmation())
            except OSError:
                return
            next_s += period
            wait = next_s - time.perf_counter()
            if wait > 0:
                done.wait(wait)
            elif wait < -period:
                next_s = time.perf_counter()  # a period lost: keep the period from now on
