"""``needlebot controller --robot HOST:PORT``: a controller process driving a robot process over
UDP in real time (``docs/net.md``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from needlebot.cli.net_options import add_impairment_options, number, parse_address


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "controller",
        help="drive a `needlebot robot` over UDP with a controller at Ts, in real time",
        description="Run a controller at Ts on this machine's wall clock against a robot "
        "process (`needlebot robot`), estimate the robot's clock from NTP-style exchanges, and "
        "report what `reach` reports: the physics tip as the robot reported it, the error, the "
        "settling time, the wire's and the clock's figures.",
    )
    p.add_argument("--robot", required=True, metavar="HOST:PORT", help="the robot's address")
    add_case_options(p)
    p.add_argument("--emergency-at-s", default=None, help="send an EMERGENCY stop at this time")
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO")
    p.add_argument(
        "--clock-asymmetry-ms",
        default="0",
        help="the uplink's minimum one-way delay minus the downlink's (ms), when known: the "
        "clock estimate cannot see it (docs/net.md)",
    )
    p.set_defaults(func=run)
    return p


def add_case_options(p: argparse.ArgumentParser) -> None:
    """The case's options (the target or the tracking reference, the controller, timing) and
    the controller's outgoing impairment, as ``reach`` names them."""
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--tip-mm", metavar="X,Y,Z", help="tip target (mm), world frame")
    where.add_argument("--target-mm", metavar="X,Y,Z", help="with --entry-mm: the line's target")
    where.add_argument(
        "--sines", action="store_true", help="track the paper's sines (lead-in 0.5 s by default)"
    )
    p.add_argument("--entry-mm", metavar="X,Y,Z", help="with --target-mm: the entry point (mm)")
    p.add_argument("--controller", default="mpc", help="controller name (the registry's)")
    p.add_argument("--duration-s", default=None, help="run time (s); 2, or 10 with --sines")
    p.add_argument("--lead-in-s", default=None, help="lead-in before t = 0 (s)")
    p.add_argument("--seed", default="0", help="seed of the impairment")
    p.add_argument("--tolerance-mm", default="0.05", help="settling band of the tip error (mm)")
    p.add_argument("--noise-um", default="0", help="encoder noise std (um) of the model's plant")
    add_impairment_options(p, "uplink")
    p.add_argument("--log", type=Path, default=None, help="write the controller's log (.npz)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def prepare(args: argparse.Namespace) -> None:
    """Defaults that depend on the reference (in place)."""
    if args.duration_s is None:
        args.duration_s = "10" if args.sines else "2.0"
    if args.lead_in_s is None and args.sines:
        args.lead_in_s = "0.5"


def run(args: argparse.Namespace) -> int:
    from needlebot.cli.net_options import outgoing_channel, print_session
    from needlebot.cli.reach import reach_case
    from needlebot.net.run import run_session

    prepare(args)
    robot = parse_address(args.robot, "--robot")
    uplink = outgoing_channel(args, "uplink")
    emergency = (
        None if args.emergency_at_s is None else number(args.emergency_at_s, "--emergency-at-s")
    )
    cfg, case, model, _, _ = reach_case(args)

    def started() -> None:  # on stderr, so that --json's stdout stays one object
        print("controller: running", file=sys.stderr, flush=True)

    asym = number(args.clock_asymmetry_ms, "--clock-asymmetry-ms")
    out = run_session(
        cfg, case, model, robot, uplink, emergency, args.log, started, asym, not args.no_realtime
    )
    if args.json:
        print(json.dumps(out))
    else:
        print_session(out, cfg.settle_tolerance_m * 1e3)
    return 0 if not out["stopped_early"] else 1
