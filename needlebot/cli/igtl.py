"""``needlebot igtl``: the simulated robot as an OpenIGTLink server (3D Slicer, BRP workphases)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "igtl",
        help="serve the simulated robot over OpenIGTLink (3D Slicer), paced to real time",
        description="An OpenIGTLink server in front of the simulated robot, stepped at its "
        "control period in real time: the BRP workphases (CMD_/ACK_, CALIBRATION with a "
        "CLB_ robot-to-RAS TRANSFORM, TARGETING with a TGT_ TRANSFORM or a POINT, "
        "MOVE_TO_TARGET streaming CURRENT_POSITION), one client at a time. See docs/igtl.md.",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on")
    p.add_argument("--port", default="18944", help="TCP port (0: any free port, printed)")
    p.add_argument(
        "--controller",
        default="pid",
        help="controller name: pid (default: starts at once), mpc (identifies the plant once, "
        "cached), mpc-paper, pid-paper or a plug-in",
    )
    p.add_argument(
        "--link",
        default=None,
        metavar="PRESET",
        help="a named link between the controller and the robot (constant, lan, transatlantic, "
        "jittery-250, bursty-150, drift-100-300); default: none, commands applied at once",
    )
    p.add_argument(
        "--robot",
        default=None,
        metavar="HOST:PORT",
        help="drive a running `needlebot robot --listen HOST:PORT` over UDP (the networked "
        "robot; --link is then the robot's own); default: the in-process loop",
    )
    p.add_argument("--stream-hz", default="20", help="CURRENT_POSITION rate during a move (Hz)")
    p.add_argument("--speed-mm-s", default="10", help="peak block speed of a move (mm/s)")
    p.add_argument("--seed", default="0", help="seed of the plant's sensor noise and the scan")
    p.add_argument(
        "--truth",
        type=Path,
        default=None,
        help="the scene's truth.json (`needlebot ct phantom`): after HAS_REACHED_TARGET send the "
        "confirmation CT of the needle as IMAGE CONFIRMATION (LPS; needs needlebot.ct)",
    )
    p.add_argument(
        "--serve-s", default=None, help="stop after this many seconds (default: until Ctrl-C)"
    )
    p.add_argument("--verbose", action="store_true", help="log every message in and out")
    p.set_defaults(func=run)
    return p


def _number(text: str, flag: str, low: float, high: float) -> float:
    from needlebot.core.errors import UserError

    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{flag} must be a number, got {text!r}") from None
    if not (math.isfinite(value) and low <= value <= high):
        raise UserError(f"{flag} must be in [{low:g}, {high:g}], got {text!r}")
    return value


def _address(text: str) -> tuple[str, int]:
    from needlebot.core.errors import UserError

    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise UserError(f"--robot must be HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port)


def run(args: argparse.Namespace) -> int:
    import logging
    import threading

    from needlebot.core.errors import UserError
    from needlebot.igtl.motion import MotionParams
    from needlebot.igtl.net_robot import NetRobot, make_net_robot
    from needlebot.igtl.phases import Workphases
    from needlebot.igtl.robot import RealTimeRobot, make_robot
    from needlebot.igtl.server import IgtlServer, ServerParams

    port = int(_number(args.port, "--port", 0, 65535))
    stream_hz = _number(args.stream_hz, "--stream-hz", 0.1, 200)
    speed = _number(args.speed_mm_s, "--speed-mm-s", 0.01, 100)
    seed = int(_number(args.seed, "--seed", 0, 2**31 - 1))
    serve_s = None if args.serve_s is None else _number(args.serve_s, "--serve-s", 0.1, 1e7)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    confirmation = None
    if args.truth is not None:
        from needlebot.igtl.confirmation import ConfirmationScan

        scan = ConfirmationScan(args.truth, seed=seed)

        def confirmation():  # type: ignore[no-untyped-def]
            now = robot.latest()
            return scan.message(now.blocks_m, now.tip_m)

    motion = MotionParams(max_speed_m_s=speed * 1e-3)
    robot: RealTimeRobot | NetRobot
    if args.robot is not None:
        if args.link is not None:
            raise UserError("--link is the in-process loop's: give it to `needlebot robot`")
        address = _address(args.robot)
        robot = make_net_robot(address, args.controller, seed=seed, motion=motion, say=print)
        robot.start()  # before the server: a robot that does not answer fails here
    else:
        robot = make_robot(args.controller, seed=seed, motion=motion, say=print, link=args.link)
    params = ServerParams(args.host, port, stream_hz)
    try:
        server = IgtlServer(Workphases(robot), params, confirmation=confirmation)
    except UserError:
        robot.close()
        raise
    if args.robot is None:
        robot.start()
    server.start()
    host, bound = server.address
    over = f", link {args.link}" if args.link else ""
    over += f", robot over UDP at {args.robot}" if args.robot else ""
    print(
        f"needlebot igtl: listening on {host}:{bound} ({args.controller}{over}, real time)",
        flush=True,
    )
    try:
        threading.Event().wait(serve_s)  # None: until interrupted
    finally:
        server.close()
        robot.close()
    return 0
