"""``needlebot igtl-session``: a scripted navigation client (what a 3D Slicer user does)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "igtl-session",
        help="drive a `needlebot igtl` server as 3D Slicer would and report the error",
        description="Connect to a `needlebot igtl` server, go START_UP, PLANNING, CALIBRATION "
        "(the robot-to-RAS matrix), TARGETING (the target), MOVE_TO_TARGET, wait for "
        "HAS_REACHED_TARGET, and print the final tip, the target (LPS, mm), the error and the "
        "CURRENT_POSITION stream's rate and latency.",
    )
    p.add_argument("--host", default="127.0.0.1", help="the server's address")
    p.add_argument("--port", default="18944", help="the server's TCP port")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--series",
        type=Path,
        default=None,
        help="a planning CT (DICOM series folder): calibrate with its fiducial registration "
        "(needs needlebot.ct)",
    )
    where.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="a JSON file with robot_to_lps_mm (as `needlebot ct register --json` writes) or "
        "robot_to_ras_mm, a 4 x 4 list in mm; default: an example placement of the robot",
    )
    p.add_argument(
        "--target-lps-mm",
        default=None,
        metavar="X,Y,Z",
        help="the target in the image (LPS, mm); default: where the calibration puts the "
        "robot-frame tip (3, 2, -48) mm",
    )
    p.add_argument("--timeout-s", default="30", help="longest wait for any reply (s)")
    p.add_argument(
        "--confirmation-s",
        default="0",
        help="wait this long (s) after HAS_REACHED_TARGET for the confirmation IMAGE (a server "
        "started with --truth) and report the needle tip found in it; 0: do not wait",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from needlebot.cli.reach import _number, parse_tip_mm
    from needlebot.igtl import frames
    from needlebot.igtl.calibration import EXAMPLE_TIP_ROBOT_MM, load_calibration
    from needlebot.igtl.session import run_session

    port = int(_number(args.port, "--port", integer=True))
    timeout = _number(args.timeout_s, "--timeout-s")
    confirm_s = _number(args.confirmation_s, "--confirmation-s")
    robot_to_ras, source = load_calibration(args.series, args.calibration)
    if args.target_lps_mm is not None:
        target_ras = frames.lps_to_ras_point(parse_tip_mm(args.target_lps_mm, "--target-lps-mm"))
    else:
        target_ras = frames.apply(robot_to_ras, EXAMPLE_TIP_ROBOT_MM)
    report = run_session(
        args.host, port, robot_to_ras, np.asarray(target_ras), timeout, confirmation_s=confirm_s
    )
    out = {**report.to_dict(), "calibration": source}
    if args.json:
        print(json.dumps(out))
        return 0
    for line in report.transcript:
        print(line)
    fmt = lambda v: "(" + ", ".join(f"{x:.3f}" for x in v) + ") mm"  # noqa: E731
    print(f"calibration  {source}")
    print(f"target       {fmt(report.target_lps_mm)} LPS")
    print(f"final tip    {fmt(report.final_tip_lps_mm)} LPS")
    print(f"error        {report.error_mm:.4f} mm")
    print(
        f"positions    {report.positions} CURRENT_POSITION over {report.move_s:.2f} s: "
        f"{report.position_rate_hz:.2f} Hz, latency {report.position_latency_ms:.2f} ms (median)"
    )
    if report.confirmation is not None:
        c = report.confirmation
        print(f"confirmation IMAGE {c['shape_kji']} (k, j, i), {c['frame'].upper()}", end="")
        if "tip_lps_mm" in c:
            print(f": needle tip {fmt(c['tip_lps_mm'])}, {c['error_mm']:.3f} mm from the target")
        elif "finder_error" in c:
            print(f": {c['finder_error']}")
        else:
            print(" (needlebot.ct absent: the tip is not sought)")
    return 0
