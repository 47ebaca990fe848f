"""``needlebot robot --listen HOST:PORT``: the robot process (MuJoCo plant in real time, UDP)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from needlebot.cli.net_options import (
    add_impairment_options,
    number,
    outgoing_channel,
    parse_address,
)
from needlebot.core.errors import UserError

if TYPE_CHECKING:  # the command's module stays light: `needlebot --help` imports it
    from needlebot.loop.params import ImagingParams

#: The imaging options: flag -> (ImagingParams field, factor from the flag's unit to the field's).
_IMAGING_FLAGS = {
    "--imaging-period-s": ("period_s", 1.0),
    "--imaging-delay-s": ("delay_s", 1.0),
    "--imaging-noise-um": ("noise_m", 1e-6),
}


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "robot",
        help="run the robot (the MuJoCo plant in real time) as a UDP server",
        description="Run the MuJoCo plant paced to the wall clock (1 ms physics), the robot's "
        "playout, encoders and watchdog, and talk to a `needlebot controller` over UDP "
        "(docs/net.md). Runs until SIGTERM or --duration-s, then prints its summary.",
    )
    p.add_argument("--listen", default="127.0.0.1:47800", metavar="HOST:PORT",
                   help="UDP address to listen on (port 0: a free one, printed first)")  # fmt: skip
    p.add_argument("--watchdog-ms", default="500", help="hold after this long without a command")
    p.add_argument("--clock-offset-ms", default="0", help="the robot's clock ahead by this (ms)")
    p.add_argument("--clock-drift-ppm", default="0", help="the robot's clock fast by this (ppm)")
    p.add_argument("--duration-s", default=None, help="stop after this long (s)")
    p.add_argument("--seed", default="0", help="seed of the impairment and the encoder noise")
    p.add_argument("--noise-um", default="0", help="encoder noise std (um)")
    p.add_argument("--no-realtime", action="store_true",
                   help="do not ask for the SCHED_FIFO real-time scheduling class")  # fmt: skip
    add_impairment_options(p, "downlink")
    add_imaging_options(p)
    p.add_argument("--log", type=Path, default=None, help="write the last session's samples")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)
    return p


def add_imaging_options(p: argparse.ArgumentParser) -> None:
    """``--imaging`` and its settings (the simulated loop's ``[loop.imaging]``)."""
    p.add_argument("--imaging", action="store_true",
                   help="send the controller a tip image every imaging period, after the "
                   "imaging delay (the simulated loop's [loop.imaging])")  # fmt: skip
    p.add_argument("--imaging-period-s", default=None, help="time between images (s; 0.5)")
    p.add_argument("--imaging-delay-s", default=None, help="capture to delivery (s; 0.3)")
    p.add_argument("--imaging-noise-um", default=None, help="image noise std per axis (um; 200)")
    p.add_argument("--imaging-source", default=None, choices=("noise", "ct"),
                   help="noise: the tip plus Gaussian noise; ct: the tip found in a synthetic "
                   "CT slab (about 20 ms of the robot's CPU per image)")  # fmt: skip


def imaging_params(args: argparse.Namespace) -> ImagingParams:
    """The imaging settings from the options; a setting without ``--imaging`` is refused."""
    from needlebot.loop.params import ImagingParams

    given = {flag: getattr(args, flag[2:].replace("-", "_")) for flag in _IMAGING_FLAGS}
    if args.imaging_source is not None:
        given["--imaging-source"] = args.imaging_source
    if not args.imaging:
        if any(v is not None for v in given.values()):
            flag = next(f for f, v in given.items() if v is not None)
            raise UserError(f"{flag} needs --imaging")
        return ImagingParams()
    values: dict[str, Any] = {}
    for flag, (name, factor) in _IMAGING_FLAGS.items():
        if given[flag] is not None:
            values[name] = number(given[flag], flag) * factor
    if args.imaging_source is not None:
        values["source"] = args.imaging_source
    try:
        return ImagingParams(enabled=True, **values)
    except UserError as exc:
        text = str(exc)
        for flag, (name, _) in _IMAGING_FLAGS.items():
            if f"imaging.{name} " in text:
                raise UserError(f"{flag} = {given[flag]} is out of range ({text})") from None
        raise


def run(args: argparse.Namespace) -> int:
    from needlebot.net.robot import Robot, RobotParams
    from needlebot.plant import SensorParams

    host, port = parse_address(args.listen, "--listen")
    seed = int(number(args.seed, "--seed", integer=True))
    noise = number(args.noise_um, "--noise-um")
    params = RobotParams(
        host=host,
        port=port,
        watchdog_ms=number(args.watchdog_ms, "--watchdog-ms"),
        clock_offset_ms=number(args.clock_offset_ms, "--clock-offset-ms"),
        clock_drift_ppm=number(args.clock_drift_ppm, "--clock-drift-ppm"),
        duration_s=None if args.duration_s is None else number(args.duration_s, "--duration-s"),
        downlink=outgoing_channel(args, "downlink"),
        seed=seed,
        realtime=not args.no_realtime,
        sensors=SensorParams(encoder_noise_m=noise * 1e-6),
        imaging=imaging_params(args),
    )
    robot = Robot(params)
    print(f"listening {robot.address[0]}:{robot.address[1]}", flush=True)
    summary = robot.run()
    if args.log is not None:
        robot.record.save(args.log, robot.dt)
        summary["log"] = str(args.log)
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        pk = summary["packets"]
        print(
            f"robot   {summary['steps']} physics steps, {summary['late_steps_fraction'] * 100:.3f} "
            f"% late by more than 1 ms; lateness median {summary['lateness_median_ms']:.3f} ms, "
            f"p99 {summary['lateness_p99_ms']:.3f} ms, max {summary['lateness_max_ms']:.3f} ms "
            f"({summary['scheduler']})"
        )
        print(
            f"wire    {pk['received']} datagrams received, {pk['malformed']} malformed, "
            f"{sum(pk['dropped'].values())} dropped; {pk['sent']} sent"
        )
        print(
            f"safety  {summary['watchdog_holds']} watchdog holds, {summary['emergency_stops']} "
            "emergency stops"
        )
    return 0
