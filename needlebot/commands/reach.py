"""``needlebot reach --tip-mm=X,Y,Z``: drive the physics tip to a target and report how it went."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reach",
        help="move the needle tip to a target with a controller and report the error",
        description="Plan the block coordinates with the inverse kinematics, drive the MuJoCo "
        "plant there from home with the controller (through the command delay), and report the "
        "physics tip's final error and settling time. Model-based controllers (mpc*) use the "
        "identified model, identified once and cached.",
    )
    p.add_argument(
        "--tip-mm",
        required=True,
        metavar="X,Y,Z",
        help="tip target in mm, world frame (origin at block b's pivot, z up), "
        "e.g. --tip-mm=10,-5,-40",
    )
    p.add_argument(
        "--controller",
        default="mpc",
        help="controller name: mpc, mpc-paper, pid, pid-paper, open-loop or a plug-in",
    )
    p.add_argument("--delay-ms", default="0", help="command transport delay (ms, 0-1000)")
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
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def _number(text: str, what: str, *, integer: bool = False) -> float:
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise ValueError(f"{what} must be {kind}, got {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {text!r}")
    return value


def parse_tip_mm(text: str) -> tuple[float, float, float]:
    """``"X,Y,Z"`` (mm) -> 3 floats; errors name the problem."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"--tip-mm needs 3 coordinates X,Y,Z in mm, got {len(parts)}: {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--tip-mm coordinates must be numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"--tip-mm coordinates must be finite, got {text!r}")
    return values  # type: ignore[return-value]


def run(args: argparse.Namespace) -> int:
    from needlebot.controllers import registry
    from needlebot.experiment import (
        Case,
        ControllerSpec,
        ExperimentConfig,
        ReferenceSpec,
        VideoSpec,
        cached_model,
        needs_model,
        run_case,
    )
    from needlebot.loop import LoopParams
    from needlebot.plant import SensorParams

    tip_mm = parse_tip_mm(args.tip_mm)
    delay = _number(args.delay_ms, "--delay-ms")
    if delay < 0:
        raise ValueError(f"--delay-ms must be >= 0, got {args.delay_ms}")
    seed = int(_number(args.seed, "--seed", integer=True))
    duration = _number(args.duration_s, "--duration-s")
    if duration <= 0:
        raise ValueError(f"--duration-s must be positive, got {args.duration_s}")
    tol_mm = _number(args.tolerance_mm, "--tolerance-mm")
    noise_um = _number(args.noise_um, "--noise-um")
    if args.controller not in registry.available():
        raise ValueError(
            f"unknown controller {args.controller!r}; available: {', '.join(registry.available())}"
        )
    cfg = ExperimentConfig(
        name="reach",
        controllers=(ControllerSpec(label=args.controller),),
        seed=seed,
        delays_ms=(delay,),
        sensors=SensorParams(encoder_noise_m=noise_um * 1e-6),
        loop=LoopParams(duration_s=duration, command_delay_ms=delay),
        reference=ReferenceSpec(kind="tip-steps", targets_mm=(tip_mm,)),
        video=VideoSpec(enabled=args.video is not None, camera="needle"),
        settle_tolerance_m=tol_mm * 1e-3,
    )
    # plan first: an unreachable target is reported before any simulation
    cfg.geometry.inverse(np.asarray(tip_mm) * 1e-3)
    step_ms = cfg.plant.timestep_s * 1e3
    if abs(delay / step_ms - round(delay / step_ms)) > 1e-6:
        # checked here too (run_loop refuses it) so the user hears it before the identification
        raise ValueError(
            f"--delay-ms = {args.delay_ms} is not a whole number of physics steps ({step_ms:g} ms)"
        )
    model = None
    if needs_model(cfg):
        quiet = (lambda msg: None) if args.json else print
        model = cached_model(dataclass_for_cache(cfg), log=quiet)
    case = Case(args.controller, delay, tip_mm)
    if args.video is not None:
        from needlebot.experiment_video import render_case, write_frames

        frames, summary, log = render_case(cfg, case, model, {})
        write_frames(args.video, frames, cfg.video.fps)
    else:
        summary, log = run_case(cfg, case, model)
    if args.log is not None:
        log.save_npz(args.log)
    target = np.asarray(tip_mm) * 1e-3
    tip = log.tip_m[-1]
    out = {
        "target_m": target.tolist(),
        "tip_m": tip.tolist(),
        "error_m": float(np.linalg.norm(tip - target)),
        "q_m": log.blocks_m[-1].tolist(),
        "q_target_m": log.reference_m[-1].tolist(),
        "settle_time_s": _none_if_nan(summary.get("settle_time_s")),
        "overshoot_pct": summary.get("overshoot_pct"),
        "controller": args.controller,
        "delay_ms": delay,
        "duration_s": duration,
        "seed": seed,
        "stopped_early": summary.get("error"),
        "controller_stats": summary.get("controller_stats", {}),
    }
    if args.video is not None:
        out["video"] = str(args.video)
    if args.log is not None:
        out["log"] = str(args.log)
    if args.json:
        print(json.dumps(out))
    else:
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
        print(
            f"blocks  ({', '.join(f'{v * 1e3:.3f}' for v in out['q_m'])}) mm (x_a, y_a, x_b, y_b)"
        )
        if out["stopped_early"]:
            print(f"note: the run stopped early: {out['stopped_early']}")
        if args.video is not None:
            print(f"video   {args.video}")
    return 0 if not out["stopped_early"] else 1


def _none_if_nan(x):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def dataclass_for_cache(cfg):
    """The reach config with the fields the identification does not depend on normalised, so
    every reach shares one cached model per plant."""
    import dataclasses

    return dataclasses.replace(cfg, seed=0, delays_ms=(0.0,))
