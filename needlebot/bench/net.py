"""The wire's figures for ``needlebot bench``: the loopback round trip of the UDP exchange and
the robot process's step lateness while it serves a session (``docs/net.md``)."""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from needlebot.net.run import spawn_robot, stop_robot
from needlebot.net.udp import bind_udp, receive_all
from needlebot.net.wire import Hello, PacketType, SyncReply, WireError, decode, encode


def loopback_figures(
    duration_s: float = 3.0, period_s: float = 0.01, log: Callable[[str], None] = print
) -> dict[str, Any]:
    """Start a robot process on the loopback, hold a session with it for ``duration_s`` and
    exchange a clock request every ``period_s``: the round trips (ms, the robot's own time
    excluded) and the robot's lateness figures."""
    log(f"bench: robot process on the loopback, {duration_s:g} s of exchanges ...")
    proc, addr = spawn_robot([], duration_s + 60.0)
    sock = bind_udp("127.0.0.1", 0)
    session = int.from_bytes(os.urandom(4), "big") or 1
    rtts: list[float] = []
    try:
        sock.sendto(encode(PacketType.HELLO, session, 0, time.monotonic(),
                           Hello(np.zeros(4), period_s)), addr)  # fmt: skip
        end = time.monotonic() + duration_s
        seq = 0
        while time.monotonic() < end:
            sock.sendto(encode(PacketType.SYNC_REQUEST, session, seq, time.monotonic()), addr)
            seq += 1
            tick = time.monotonic() + period_s
            while (wait := tick - time.monotonic()) > 0:
                select.select([sock], [], [], wait)
                for data, _, t4 in receive_all(sock):
                    try:
                        header, body = decode(data)
                    except WireError:
                        continue
                    if isinstance(body, SyncReply):
                        rtts.append((t4 - body.t1_ctrl_s) - (header.sent_s - body.t2_s))
    finally:
        sock.close()
        robot = stop_robot(proc)
    rtt_ms = np.asarray(rtts) * 1e3 if rtts else np.full(1, np.nan)
    return {
        "round_trip_ms": {
            "median": float(np.median(rtt_ms)),
            "p99": float(np.percentile(rtt_ms, 99)),
            "max": float(np.max(rtt_ms)),
            "exchanges": len(rtts),
        },
        "robot": {
            k: robot[k]
            for k in (
                "steps",
                "late_steps_fraction",
                "lateness_median_ms",
                "lateness_p99_ms",
                "lateness_max_ms",
                "scheduler",
            )
        },  # fmt: skip
    }
