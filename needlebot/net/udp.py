"""UDP sockets of the two processes: bound, non-blocking, arrivals time-stamped by the kernel.

``SO_TIMESTAMPNS`` makes the kernel stamp each datagram when it arrives (on the system's
real-time clock), so an arrival time does not depend on when the process got round to reading
it (a physics chunk or a QP solve in between). The stamps are turned into the machine's
monotonic clock with the two clocks' difference read at each drain (the real-time clock's slew
between two reads is far below the resolution that matters here).
"""

from __future__ import annotations

import socket
import struct
import time

from needlebot.core.errors import UserError

_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESPEC = struct.Struct("@qq")


def bind_udp(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``host:port`` (port 0: a free one), with kernel
    arrival stamps when the system has them."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise UserError(f"{host}:{port}: cannot bind a UDP socket: {exc.strerror}") from None
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        pass  # no kernel stamps: arrivals are stamped when read
    sock.setblocking(False)
    return sock


def receive_all(sock: socket.socket) -> list[tuple[bytes, tuple[str, int], float]]:
    """Every datagram waiting on ``sock``: (data, sender, arrival on the monotonic clock, s)."""
    out: list[tuple[bytes, tuple[str, int], float]] = []
    offset = time.monotonic() - time.time()
    while True:
        try:
            data, anc, _, addr = sock.recvmsg(65536, 64)
        except (BlockingIOError, InterruptedError):
            return out
        except OSError:
            return out  # e.g. an ICMP port-unreachable from an earlier send
        arrival = time.monotonic()
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= 16:
                sec, nsec = _TIMESPEC.unpack_from(payload)
                arrival = min(sec + nsec * 1e-9 + offset, arrival)
        out.append((data, (addr[0], addr[1]), arrival))
