"""``needlebot bench``: MPC step time per QP back end, next to the naive approach, the real-time
factors of the physics alone and of the closed loop with MPC and PID, and the render speed (see
:mod:`needlebot.bench.suite`)."""

from __future__ import annotations

import argparse
import json
import sys

#: BenchParams' defaults, repeated here so that the parser imports nothing heavy (a test checks
#: that they agree).
DEFAULT_STEPS = 1201
DEFAULT_NAIVE_STEPS = 300


def renders(args: argparse.Namespace) -> bool:
    """The bench renders unless ``--no-render``."""
    return not args.no_render


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "bench",
        help="time the MPC step per QP back end, the naive approach, and the real-time factor",
        description="Closed loop on the MuJoCo plant tracking the paper's sine references from "
        "a start away from them (Np = 60, Nc = 30, Ts = 0.01 s): the MPC step time (median, "
        "p99, max) for each installed QP back end, the naive approach (rebuild the QP and call "
        "qpsolvers.solve_qp every step), and the real-time factor of the whole loop with MPC "
        "and PID next to the physics alone, without rendering, and the frames per second of the "
        "default look at 640x480. The identified model is cached (as for reach).",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=DEFAULT_STEPS,
        metavar="N",
        help="timed MPC steps per back end (default %(default)s)",
    )
    p.add_argument(
        "--naive-steps",
        type=int,
        default=DEFAULT_NAIVE_STEPS,
        metavar="N",
        help="timed steps of the naive approach, at most --steps (default %(default)s)",
    )
    p.add_argument(
        "--backends",
        default="",
        metavar="A,B",
        help="comma-separated QP back ends (default: every installed one)",
    )
    p.add_argument("--no-render", action="store_true", help="skip the render-speed measurement")
    p.add_argument(
        "--no-net",
        action="store_true",
        help="skip the loopback round trip and the robot process's lateness",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from needlebot.bench.suite import BenchParams, format_report, run_bench
    from needlebot.controllers.qp import available_backends
    from needlebot.core.errors import UserError

    backends = tuple(b.strip() for b in args.backends.split(",") if b.strip())
    unknown = [b for b in backends if b not in available_backends()]
    if unknown:
        raise UserError(
            f"unknown QP back end(s) {', '.join(unknown)}; installed: "
            f"{', '.join(available_backends())}"
        )
    try:
        params = BenchParams(steps=args.steps, naive_steps=args.naive_steps, backends=backends)
    except ValueError as exc:  # the bench's own checks of --steps / --naive-steps
        raise UserError(str(exc)) from None

    def progress(msg: str) -> None:
        print(msg, file=sys.stderr)

    result = run_bench(params, log=progress, render=not args.no_render)
    if not args.no_net:
        from needlebot.bench.net import loopback_figures

        result["net"] = loopback_figures(log=progress)
    if args.json:
        print(json.dumps(result))
    else:
        print(format_report(result))
        if "net" in result:
            rtt, robot = result["net"]["round_trip_ms"], result["net"]["robot"]
            print(
                f"UDP loopback round trip {rtt['median']:.3f} ms median, {rtt['p99']:.3f} ms p99, "
                f"{rtt['max']:.3f} ms max; robot process ({robot['scheduler']}): "
                f"{robot['late_steps_fraction'] * 100:.3f} % of steps late by more than 1 ms, "
                f"lateness median {robot['lateness_median_ms']:.3f} ms, p99 "
                f"{robot['lateness_p99_ms']:.3f} ms, max {robot['lateness_max_ms']:.3f} ms"
            )
    return 0
