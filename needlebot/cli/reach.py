"""``needlebot reach --tip-mm=X,Y,Z`` (or ``--entry-mm=X,Y,Z --target-mm=X,Y,Z``): drive the
physics tip to a target and report how it went."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from needlebot.core.errors import UserError

if TYPE_CHECKING:
    from needlebot.link import LinkParams

#: Longest simulated reach (s).
MAX_DURATION_S = 600.0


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
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def _number(text: str, what: str, *, integer: bool = False) -> float:
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise UserError(f"{what} must be {kind}, got {text!r}") from None
    if not math.isfinite(value):
        raise UserError(f"{what} must be finite, got {text!r}")
    return value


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


def renders(args: argparse.Namespace) -> bool:
    """A reach renders only with ``--video``."""
    return args.video is not None


@dataclasses.dataclass(frozen=True)
class ReachInputs:
    """The command line of a reach, checked (mm, ms, s, um as the flags)."""

    tip_mm: tuple[float, float, float]
    entry_mm: tuple[float, ...]
    seed: int
    duration_s: float
    tolerance_mm: float
    noise_um: float

    @property
    def flag(self) -> str:
        return "--target-mm" if self.entry_mm else "--tip-mm"


def parse_inputs(args: argparse.Namespace) -> ReachInputs:
    """Every number and output path of the command line, checked before any work."""
    from needlebot.core.outputs import check_output_file

    if args.target_mm is not None:
        if args.entry_mm is None:
            raise UserError("--target-mm needs --entry-mm (the needle's entry point)")
        tip_mm = parse_tip_mm(args.target_mm, "--target-mm")
        entry_mm: tuple[float, ...] = parse_tip_mm(args.entry_mm, "--entry-mm")
    else:
        if args.entry_mm is not None:
            raise UserError("--entry-mm goes with --target-mm, not with --tip-mm")
        tip_mm, entry_mm = parse_tip_mm(args.tip_mm), ()
    seed = int(_number(args.seed, "--seed", integer=True))
    if seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {args.seed}")
    duration = _number(args.duration_s, "--duration-s")
    if not 0 < duration <= MAX_DURATION_S:
        raise UserError(f"--duration-s must be in (0, {MAX_DURATION_S:g}] s, got {args.duration_s}")
    tol_mm = _number(args.tolerance_mm, "--tolerance-mm")
    if tol_mm <= 0:
        raise UserError(f"--tolerance-mm must be > 0, got {args.tolerance_mm}")
    noise_um = _number(args.noise_um, "--noise-um")
    if noise_um < 0:
        raise UserError(f"--noise-um must be >= 0, got {args.noise_um}")
    if args.log is not None:
        check_output_file(args.log, "--log", (".npz",))
    if args.video is not None:
        check_output_file(args.video, "--video", (".mp4",))
    return ReachInputs(tip_mm, entry_mm, seed, duration, tol_mm, noise_um)


def run(args: argparse.Namespace) -> int:
    inputs = parse_inputs(args)  # before the heavy imports: bad input fails at once
    import numpy as np

    from needlebot.experiment.assemble import case_reference, run_case
    from needlebot.experiment.spec import Case

    link = reach_link(args.link, args.delay_ms, args.jitter_ms, args.loss)
    cfg = _reach_config(args, inputs, link)
    model = _model(cfg, quiet=args.json)
    case = Case(args.controller, 0.0, inputs.tip_mm)
    if args.video is not None:
        from needlebot.experiment.assemble import case_setup
        from needlebot.experiment.video import render_setup, write_frames

        frames, _, summary, log = render_setup(case_setup(cfg, case, model), cfg.video)
        write_frames(args.video, frames, cfg.video.fps)
    else:
        summary, log = run_case(cfg, case, model)
    if args.log is not None:
        log.save_npz(args.log)
    target = case_reference(cfg, inputs.tip_mm)[2]  # on an entry line: where the line puts the tip
    assert target is not None
    tip = log.tip_m[-1]
    entry_mm = inputs.entry_mm
    out = {
        "target_m": target.tolist(),
        "entry_m": (np.asarray(entry_mm) * 1e-3).tolist() if entry_mm else None,
        "line_target_m": (np.asarray(inputs.tip_mm) * 1e-3).tolist() if entry_mm else None,
        "tip_m": tip.tolist(),
        "error_m": float(np.linalg.norm(tip - target)),
        "q_m": log.blocks_m[-1].tolist(),
        "q_target_m": log.reference_m[-1].tolist(),
        "settle_time_s": _none_if_nan(summary.metrics.get("settle_time_s")),
        "overshoot_pct": summary.metrics.get("overshoot_pct"),
        "controller": args.controller,
        "delay_ms": link.uplink.delay_ms,
        "link": _link_figures(args.link, link, log.stats),
        "delay_estimate_ms": log.stats.get("delay_model_ms"),
        # the model delay is learned only from commands that arrived and were measured
        "delay_measured": any(f"delay_{d}_estimate_ms" in log.stats for d in ("uplink", "command")),
        "duration_s": inputs.duration_s,
        "seed": inputs.seed,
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
        _print_report(out, inputs, args)
    return 0 if not out["stopped_early"] else 1


def _reach_config(args: argparse.Namespace, inputs: ReachInputs, link: LinkParams) -> Any:
    """The one-case experiment of a reach, its references and timing checked (an unreachable
    target or a delay that is not a whole number of physics steps fails before any work)."""
    from needlebot.controllers import registry
    from needlebot.experiment.preflight import check_references, check_timing
    from needlebot.experiment.spec import (
        ControllerSpec,
        ExperimentConfig,
        ReferenceSpec,
        VideoSpec,
    )
    from needlebot.loop import LoopParams
    from needlebot.plant import SensorParams

    registry.info(args.controller)  # unknown names fail here, listing the known ones
    cfg = ExperimentConfig(
        name="reach",
        controllers=(ControllerSpec(label=args.controller),),
        seed=inputs.seed,
        delays_ms=(0.0,),  # the delay is in the link, not told to the controller
        sensors=SensorParams(encoder_noise_m=inputs.noise_um * 1e-6),
        loop=LoopParams(duration_s=inputs.duration_s, link=link),
        reference=ReferenceSpec(
            kind="tip-steps", targets_mm=(inputs.tip_mm,), entry_mm=inputs.entry_mm
        ),
        video=VideoSpec(enabled=args.video is not None, camera="needle"),
        settle_tolerance_m=inputs.tolerance_mm * 1e-3,
    )
    try:
        check_references(cfg)
    except UserError as exc:
        raise UserError(f"{inputs.flag}: {str(exc).split(': ', 1)[-1]}") from None
    try:
        check_timing(cfg)
    except UserError as exc:
        raise UserError(f"--delay-ms = {args.delay_ms}: {exc}") from None
    return cfg


def _model(cfg: Any, quiet: bool) -> Any:
    """The cached identified model when the controller needs one (else None)."""
    from needlebot.experiment.modelstore import ModelInputs, cached_model
    from needlebot.experiment.run import needs_model

    if not needs_model(cfg):
        return None
    log = (lambda msg: None) if quiet else print
    # every reach shares one cached model per plant and sensors (identified with seed 0)
    return cached_model(dataclasses.replace(ModelInputs.of(cfg), seed=0), log=log)


def _print_report(out: dict[str, Any], inputs: ReachInputs, args: argparse.Namespace) -> None:
    settle = out["settle_time_s"]
    target, tip = out["target_m"], out["tip_m"]
    print(f"target  ({', '.join(f'{v * 1e3:.3f}' for v in target)}) mm")
    print(
        f"tip     ({', '.join(f'{v * 1e3:.3f}' for v in tip)}) mm after {inputs.duration_s:g} s "
        f"with {args.controller}, delay {out['delay_ms']:g} ms"
    )
    print(
        f"error   {out['error_m'] * 1e3:.4f} mm; settled within {inputs.tolerance_mm:g} mm "
        + (f"at {settle:.3f} s" if settle is not None else "never")
    )
    print(f"blocks  ({', '.join(f'{v * 1e3:.3f}' for v in out['q_m'])}) mm (x_a, y_a, x_b, y_b)")
    link_out = out["link"]
    print(
        f"link    {link_out.get('commands_lost', 0):g} of "
        f"{link_out.get('commands_sent', 0):g} command packets lost"
        + _delay_note(out["delay_estimate_ms"], out["delay_measured"])
    )
    if out["stopped_early"]:
        print(f"note: the run stopped early: {out['stopped_early']}")
    if args.video is not None:
        print(f"video   {args.video}")


def _delay_note(model_ms: float | None, measured: bool) -> str:
    """What the controller's delay model is: learned from the link, or still its start."""
    if model_ms is None:
        return ""
    if measured:
        return f"; the controller learned a {model_ms:g} ms delay"
    return (
        f"; the controller measured no delay (too few commands acknowledged) and "
        f"predicted with its starting {model_ms:g} ms"
    )


def reach_link(
    name: str | None, delay_ms: str | None, jitter_ms: str | None, loss: str | None
) -> LinkParams:
    """The link of a reach: the preset ``name`` (default: ``constant``) with its command
    direction's delay (ms), uniform jitter (+- ms) and loss probability replaced where given."""
    from needlebot.link import ChannelParams, preset

    base = preset(name) if name is not None else preset("constant")
    changes: dict[str, object] = {}
    if delay_ms is not None:
        changes["delay_ms"] = _number(delay_ms, "--delay-ms")
    if jitter_ms is not None:
        jitter = _number(jitter_ms, "--jitter-ms")
        changes["jitter_ms"] = jitter
        changes["jitter"] = "uniform" if jitter > 0 else "none"
    if loss is not None:
        changes["loss"] = _number(loss, "--loss")
    try:
        up: ChannelParams = dataclasses.replace(base.uplink, **changes)  # type: ignore[arg-type]
    except UserError as exc:
        flag = {"delay_ms": "--delay-ms", "jitter_ms": "--jitter-ms", "loss": "--loss"}
        text = str(exc)
        for key, name_ in flag.items():
            text = text.replace(f"link {key}", name_)
        raise UserError(text) from None
    return dataclasses.replace(base, uplink=up)


def _link_figures(name: str | None, link: LinkParams, stats: dict[str, float]) -> dict:
    """The link of the run and what happened on it (packets sent and lost)."""
    up = link.uplink
    return {
        "preset": name or "constant",
        "delay_ms": up.delay_ms,
        "jitter": up.jitter,
        "jitter_ms": up.jitter_ms,
        "loss": up.loss,
        **{k[len("link_") :]: v for k, v in stats.items() if k.startswith("link_")},
    }


def _none_if_nan(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x
