"""``needlebot reach --tip-mm=X,Y,Z`` (or ``--entry-mm=X,Y,Z --target-mm=X,Y,Z``): drive the
physics tip to a target and report how it went."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from needlebot.cli.link_options import link_figures, reach_link
from needlebot.cli.numbers import number as _number
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_REACH_DURATION_S

if TYPE_CHECKING:  # the command's module stays light: `needlebot --help` imports it
    import numpy as np

    from needlebot.link import LinkParams


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reach",
        help="move the needle tip to a target with a controller and report the error",
        description="Plan the block coordinates with the inverse kinematics, drive the MuJoCo "
        "plant there from home with the controller (through the command delay), and report the "
        "physics tip's final error and settling time. Controllers that need a model use the "
        "identified model, identified once and cached.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--tip-mm",
        metavar="X,Y,Z",
        help="tip target in mm, world frame (origin at block b's pivot, z up), "
        "e.g. --tip-mm=10,-5,-40",
    )
    where.add_argument(
        "--target-mm",
        metavar="X,Y,Z",
        help="a point (mm) the needle points at: the needle is put on the line from --entry-mm "
        "through it, its tip where its length puts it on that line",
    )
    p.add_argument(
        "--entry-mm",
        metavar="X,Y,Z",
        help="with --target-mm: the entry point (mm) the needle passes through",
    )
    p.add_argument(
        "--controller",
        default="mpc",
        help="controller name: mpc, mpc-paper, pid, pid-paper, open-loop or a plug-in",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a controller setting (repeatable), VALUE as in TOML (a number, true/false, a "
        "string), e.g. --set np_steps=40 --set backend=osqp; checked like an experiment's",
    )
    p.add_argument(
        "--delay-ms",
        default=None,
        help="command delay of the link (ms, 0-1000; default 0, or the --link preset's); the "
        "controller is not told it",
    )
    p.add_argument(
        "--jitter-ms",
        default=None,
        help="uniform jitter of the command delay, +- this (ms)",
    )
    p.add_argument("--loss", default=None, help="command packet loss probability (0-1)")
    p.add_argument(
        "--link",
        default=None,
        metavar="PRESET",
        help="a named link (constant, lan, transatlantic, jittery-250, bursty-150, "
        "drift-100-300); --delay-ms, --jitter-ms and --loss change its command direction",
    )
    p.add_argument("--seed", default="0", help="seed of the sensor noise")
    p.add_argument("--duration-s", default="2.0", help="simulated time (s)")
    p.add_argument("--tolerance-mm", default="0.05", help="settling band of the tip error (mm)")
    p.add_argument("--noise-um", default="0", help="encoder noise std (um)")
    p.add_argument("--video", type=Path, default=None, help="write an MP4 of the run")
    p.add_argument(
        "--log",
        type=Path,
        default=None,
        help="write every signal of the run (LoopLog) to this .npz",
    )
    p.add_argument(
        "--transport",
        choices=("sim", "udp"),
        default="sim",
        help="sim: the simulated loop (default); udp: a robot process on the loopback, driven "
        "over real UDP sockets in real time (docs/net.md)",
    )
    p.add_argument("--clock-offset-ms", default="0", help="udp: the robot's clock offset (ms)")
    p.add_argument("--clock-drift-ppm", default="0", help="udp: the robot's clock drift (ppm)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def parse_tip_mm(text: str, flag: str = "--tip-mm") -> tuple[float, float, float]:
    """``"X,Y,Z"`` (mm) -> 3 floats; errors name the flag and the problem."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise UserError(f"{flag} needs 3 coordinates X,Y,Z in mm, got {len(parts)}: {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise UserError(f"{flag} coordinates must be numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"{flag} coordinates must be finite, got {text!r}")
    return values  # type: ignore[return-value]


def parse_settings(items: list[str]) -> dict[str, object]:
    """``["KEY=VALUE", ...]`` -> settings; a VALUE is read as a TOML value (``40``, ``0.5``,
    ``true``, ``"osqp"``, ``[1, 2]``), else taken as a plain string (``osqp``)."""
    import tomllib

    settings: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"--set needs KEY=VALUE, got {item!r}")
        if key in settings:
            raise UserError(f"--set {key} is given twice")
        try:
            settings[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            settings[key] = text.strip()
    return settings


def _run_numbers(args: argparse.Namespace) -> tuple[int, float, float, float]:
    """``--seed``, ``--duration-s`` (s), ``--tolerance-mm`` and ``--noise-um``, checked."""
    seed = int(_number(args.seed, "--seed", integer=True))
    if seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {args.seed}")
    duration = _number(args.duration_s, "--duration-s")
    if not 0 < duration <= MAX_REACH_DURATION_S:
        raise UserError(
            f"--duration-s must be in (0, {MAX_REACH_DURATION_S:g}] s, got {args.duration_s}"
        )
    tol_mm = _number(args.tolerance_mm, "--tolerance-mm")
    if tol_mm <= 0:
        raise UserError(f"--tolerance-mm must be > 0, got {args.tolerance_mm}")
    noise_um = _number(args.noise_um, "--noise-um")
    if noise_um < 0:
        raise UserError(f"--noise-um must be >= 0, got {args.noise_um}")
    return seed, duration, tol_mm, noise_um


def _targets(args: argparse.Namespace) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """The tip target (mm) and the entry point (mm, or empty) of ``--tip-mm`` or
    ``--target-mm`` with ``--entry-mm``."""
    if args.target_mm is not None:
        if args.entry_mm is None:
            raise UserError("--target-mm needs --entry-mm (the needle's entry point)")
        return parse_tip_mm(args.target_mm, "--target-mm"), parse_tip_mm(
            args.entry_mm, "--entry-mm"
        )
    if args.entry_mm is not None:
        raise UserError("--entry-mm goes with --target-mm, not with --tip-mm")
    return parse_tip_mm(args.tip_mm), ()


def reach_case(args: argparse.Namespace) -> tuple[Any, Any, Any, tuple[float, ...], LinkParams]:
    """The experiment of a reach from its options, checked (the target reachable, the timing
    whole physics steps), and its identified model when the controller needs one: (config,
    case, model, entry point (mm) or (), link). With ``args.sines`` (``needlebot controller``)
    the case tracks the paper's sines instead."""
    from needlebot.controllers import registry
    from needlebot.experiment.modelstore import ModelInputs, cached_model
    from needlebot.experiment.preflight import check_references, check_timing
    from needlebot.experiment.run import needs_model
    from needlebot.experiment.spec import (
        Case,
        ControllerSpec,
        ExperimentConfig,
        ReferenceSpec,
        VideoSpec,
    )
    from needlebot.loop import LoopParams
    from needlebot.plant import SensorParams

    sines = bool(getattr(args, "sines", False))
    tip_mm: tuple[float, float, float] | None = None
    entry_mm: tuple[float, ...] = ()
    if not sines:
        tip_mm, entry_mm = _targets(args)
    link = reach_link(args.link, args.delay_ms, args.jitter_ms, args.loss)
    seed, duration, tol_mm, noise_um = _run_numbers(args)
    settings = parse_settings(getattr(args, "set", None) or [])
    lead_in = _number(getattr(args, "lead_in_s", None) or "-1", "--lead-in-s")
    reference = (
        ReferenceSpec(kind="tip-steps", targets_mm=(tip_mm,), entry_mm=entry_mm)
        if tip_mm is not None
        else ReferenceSpec(kind="paper-sines")
    )
    # unknown names fail here, listing the known ones; then the settings, by the declared type
    registry.check_settings(args.controller, settings, source="--set", prefix="")
    cfg = ExperimentConfig(
        name="reach",
        controllers=(
            ControllerSpec(label=args.controller, settings=settings, lead_in_s=lead_in),
        ),
        seed=seed,
        delays_ms=(0.0,),  # the delay is in the link, not told to the controller
        sensors=SensorParams(encoder_noise_m=noise_um * 1e-6),
        loop=LoopParams(duration_s=duration, link=link),
        reference=reference,
        video=VideoSpec(enabled=getattr(args, "video", None) is not None, camera="needle"),
        settle_tolerance_m=tol_mm * 1e-3,
    )
    # plan and check the timing first: an unreachable target or a delay that is not a whole
    # number of physics steps is reported before any identification or simulation
    flag = "--target-mm" if entry_mm else "--tip-mm" if not sines else "--sines"
    try:
        check_references(cfg)
    except UserError as exc:
        raise UserError(f"{flag}: {str(exc).split(': ', 1)[-1]}") from None
    try:
        check_timing(cfg)
    except UserError as exc:
        raise UserError(f"--delay-ms = {args.delay_ms}: {exc}") from None
    model = None
    if needs_model(cfg):
        quiet = (lambda msg: None) if args.json else print
        # every reach shares one cached model per plant and sensors (identified with seed 0)
        model = cached_model(dataclasses.replace(ModelInputs.of(cfg), seed=0), log=quiet)
    case = Case(args.controller, 0.0, tip_mm)
    return cfg, case, model, entry_mm, link


def renders(args: argparse.Namespace) -> bool:
    """A reach renders only with ``--video``."""
    return getattr(args, "video", None) is not None


def _check_outputs(args: argparse.Namespace) -> None:
    """``--log`` and ``--video`` writable, before any work."""
    from needlebot.core.outputs import check_output_file

    if args.log is not None:
        check_output_file(args.log, "--log", (".npz",))
    if args.video is not None:
        check_output_file(args.video, "--video", (".mp4",))


def run(args: argparse.Namespace) -> int:
    if args.transport == "udp" and getattr(args, "video", None) is not None:
        raise UserError("--video needs --transport sim (the robot process renders nothing)")
    _check_outputs(args)
    cfg, case, model, entry_mm, link = reach_case(args)
    if args.transport == "udp":
        from needlebot.cli.reach_udp import run_udp

        return run_udp(args, cfg, case, model)
    import numpy as np

    from needlebot.experiment.assemble import run_case

    tip_mm = case.target_mm
    delay = link.uplink.delay_ms
    seed, duration = cfg.seed, cfg.loop.duration_s
    tol_mm = cfg.settle_tolerance_m * 1e3
    if args.video is not None:
        from needlebot.experiment.assemble import case_setup
        from needlebot.experiment.video import render_setup, write_frames

        frames, _, summary, log = render_setup(case_setup(cfg, case, model), cfg.video)
        write_frames(args.video, frames, cfg.video.fps)
    else:
        summary, log = run_case(cfg, case, model)
    if args.log is not None:
        log.save_npz(args.log)
    from needlebot.experiment.assemble import case_reference

    target = case_reference(cfg, tip_mm)[2]  # on an entry line: where the line puts the tip
    assert target is not None
    tip = log.tip_m[-1]
    out = {
        "target_m": target.tolist(),
        "entry_m": (np.asarray(entry_mm) * 1e-3).tolist() if entry_mm else None,
        "line_target_m": (np.asarray(tip_mm) * 1e-3).tolist() if entry_mm else None,
        "tip_m": tip.tolist(),
        "error_m": float(np.linalg.norm(tip - target)),
        "q_m": log.blocks_m[-1].tolist(),
        "q_target_m": log.reference_m[-1].tolist(),
        "settle_time_s": _none_if_nan(summary.metrics.get("settle_time_s")),
        "overshoot_pct": summary.metrics.get("overshoot_pct"),
        "controller": args.controller,
        "delay_ms": delay,
        "link": link_figures(args.link, link, log.stats),
        "delay_estimate_ms": log.stats.get("delay_model_ms"),
        # False: no echo reached the controller, which kept the delay it started from
        "delay_learned": "delay_uplink_estimate_ms" in log.stats,
        "duration_s": duration,
        "seed": seed,
        "stopped_early": summary.error,
        "controller_stats": {
            **{k: v for k, v in summary.controller_stats.items() if not k.startswith("link_")},
            **summary.controller_timing,
        },
        "timing": dict(summary.timing),
    }
    if args.video is not None:
        out["video"] = str(args.video)
    if args.log is not None:
        out["log"] = str(args.log)
    if args.json:
        print(json.dumps(out))
    else:
        _print_report(out, args, target, tip, tol_mm)
    return 0 if not out["stopped_early"] else 1


def _print_report(
    out: dict, args: argparse.Namespace, target: np.ndarray, tip: np.ndarray, tol_mm: float
) -> None:
    """The reach's outcome as lines of text (``out`` is the JSON object)."""
    duration, delay = out["duration_s"], out["delay_ms"]
    settle = out["settle_time_s"]
    print(f"target  ({', '.join(f'{v * 1e3:.3f}' for v in target)}) mm")
    print(
        f"tip     ({', '.join(f'{v * 1e3:.3f}' for v in tip)}) mm after {duration:g} s "
        f"with {args.controller}, delay {delay:g} ms"
    )
    print(
        f"error   {out['error_m'] * 1e3:.4f} mm; settled within {tol_mm:g} mm "
        + (f"at {settle:.3f} s" if settle is not None else "never")
    )
    print(f"blocks  ({', '.join(f'{v * 1e3:.3f}' for v in out['q_m'])}) mm (x_a, y_a, x_b, y_b)")
    link_out = out["link"]
    print(
        f"link    {link_out.get('commands_lost', 0):g} of "
        f"{link_out.get('commands_sent', 0):g} command packets lost"
        + _delay_words(out["delay_estimate_ms"], out["delay_learned"])
    )
    if out["stopped_early"]:
        print(f"note: the run stopped early: {out['stopped_early']}")
    if args.video is not None:
        print(f"video   {args.video}")


def _delay_words(model_ms: float | None, learned: bool) -> str:
    """What the report says of the delay the controller predicted through (ms) at the end."""
    if model_ms is None:
        return ""
    if learned:
        return f"; the controller learned a {model_ms:g} ms delay from the link's echoes"
    return f"; no echo reached the controller: it kept the {model_ms:g} ms it started from"


def _none_if_nan(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x
