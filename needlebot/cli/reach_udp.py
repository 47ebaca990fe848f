"""``needlebot reach --transport udp``: a robot process on the loopback, driven by this process
over real UDP sockets in real time (not a command itself: ``reach`` calls it)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def run_udp(args: argparse.Namespace, cfg: Any, case: Any, model: Any) -> int:
    """The reach ``case`` of ``cfg`` (its options ``args``) against a robot process started
    for it; ``reach``'s output with the wire's, the clock's and the robot's figures."""
    from needlebot.cli.net_options import number, outgoing_channel, print_session
    from needlebot.net.run import run_session, spawn_robot, stop_robot

    uplink = outgoing_channel(args, "uplink")
    extra = ["--seed", str(cfg.seed), "--noise-um", str(args.noise_um)]
    extra += ["--clock-offset-ms", str(number(args.clock_offset_ms, "--clock-offset-ms"))]
    extra += ["--clock-drift-ppm", str(number(args.clock_drift_ppm, "--clock-drift-ppm"))]
    if args.link is not None:
        extra += ["--link", args.link]
    proc, address = spawn_robot(extra, cfg.loop.duration_s + 120.0)
    try:
        out = run_session(cfg, case, model, address, uplink, None, args.log)
    finally:
        robot = stop_robot(proc)
    out["robot"] = robot
    out["late_steps_fraction"] = robot["late_steps_fraction"]
    out["watchdog_holds"] = robot["watchdog_holds"]
    out["transport"] = "udp"
    if args.json:
        print(json.dumps(out))
    else:
        print_session(out, cfg.settle_tolerance_m * 1e3)
        print(
            f"        lateness median {robot['lateness_median_ms']:.3f} ms, p99 "
            f"{robot['lateness_p99_ms']:.3f} ms, max {robot['lateness_max_ms']:.3f} ms"
        )
    return 0 if not out["stopped_early"] else 1
