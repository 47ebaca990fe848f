"""``needlebot ct phantom|register|target``: a synthetic CT of the robot on a phantom, fiducial
registration of any CT series, and CT-guided targeting with a confirmation scan."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from needlebot.cli.reach import _number, parse_tip_mm, reach_link
from needlebot.core.errors import UserError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "ct",
        help="CT-guided targeting: synthetic CT, fiducial registration, targets in LPS",
        description="CT of the robot's seven fiducials on a soft-tissue phantom (DICOM, LPS mm), "
        "registration of a CT series to the robot, and targeting from image coordinates.",
    )
    ct = p.add_subparsers(dest="ct_command", metavar="SUBCOMMAND")
    ct.required = True
    ph = ct.add_parser("phantom", help="write a synthetic planning CT and its truth.json")
    ph.add_argument("out", type=Path, help="output folder: OUT/ct/ (the series), OUT/truth.json")
    ph.add_argument("--seed", default="0", help="seed of the placement, lesion and noise")
    ph.add_argument(
        "--spacing-mm",
        default="0.78,0.78,1.0",
        metavar="SX,SY,SZ",
        help="pixel spacing along rows and columns and the slice step (mm)",
    )
    ph.add_argument(
        "--pose-deg",
        default=None,
        metavar="RX,RY,RZ",
        help="the robot's rotation after its mounting, R_x R_y R_z (degrees)",
    )
    ph.add_argument(
        "--pose-mm", default=None, metavar="TX,TY,TZ", help="the robot frame's origin in LPS (mm)"
    )
    ph.add_argument("--noise-hu", default=None, help="image noise std (HU; 0: noiseless)")
    ph.add_argument(
        "--png",
        type=Path,
        default=None,
        help="also write a slice image (lesion slice and the markers' projection)",
    )
    reg = ct.add_parser("register", help="register a CT series to the robot (fiducials)")
    reg.add_argument("series", type=Path, help="folder of the DICOM CT series")
    reg.add_argument(
        "--reader",
        choices=("pydicom", "sitk"),
        default="pydicom",
        help="pixel reader (headers are always checked with pydicom)",
    )
    reg.add_argument("--json", action="store_true", help="print one JSON object")
    tg = ct.add_parser("target", help="drive the needle to a target given in image coordinates")
    tg.add_argument("series", type=Path, help="folder of the planning CT series")
    tg.add_argument("--target-lps", required=True, metavar="X,Y,Z", help="target (LPS mm)")
    tg.add_argument(
        "--entry-lps",
        default=None,
        metavar="X,Y,Z",
        help="skin entry (LPS mm): the needle is put on the line entry -> target",
    )
    tg.add_argument(
        "--truth",
        type=Path,
        default=None,
        help="the scene's truth.json: render a confirmation scan and the error budget",
    )
    tg.add_argument("--controller", default="mpc", help="controller name (as for reach)")
    tg.add_argument("--link", default=None, metavar="PRESET", help="a named link (as for reach)")
    tg.add_argument("--delay-ms", default=None, help="command delay of the link (ms)")
    tg.add_argument("--seed", default="0", help="seed of the sensor noise and the scan")
    tg.add_argument("--duration-s", default="2.0", help="simulated time (s)")
    tg.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for confirm/ (the confirmation series) and target.json",
    )
    tg.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def _triple(
    text: str | None, flag: str, *, positive: bool = False
) -> tuple[float, float, float] | None:
    if text is None:
        return None
    values = parse_tip_mm(text, flag)
    if positive and min(values) <= 0:
        raise UserError(f"{flag} must be 3 positive lengths in mm, got {text!r}")
    return values


def _seed(text: str) -> int:
    seed = int(_number(text, "--seed", integer=True))
    if seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {text}")
    return seed


def run(args: argparse.Namespace) -> int:
    return {"phantom": _phantom, "register": _register, "target": _target}[args.ct_command](args)


def _phantom(args: argparse.Namespace) -> int:
    import dataclasses

    from needlebot.core.atomic import write_json
    from needlebot.ct.dicom import write_series
    from needlebot.ct.phantom import PhantomParams, planning_grid, random_scene, render_planning

    spacing = _triple(args.spacing_mm, "--spacing-mm", positive=True)
    assert spacing is not None
    if min(spacing) < 0.3 or max(spacing) > 5.0:
        raise UserError(f"--spacing-mm must be within 0.3-5 mm, got {args.spacing_mm}")
    seed = _seed(args.seed)
    params = PhantomParams()
    if args.noise_hu is not None:
        noise = _number(args.noise_hu, "--noise-hu")
        if noise < 0:
            raise UserError(f"--noise-hu must be >= 0, got {args.noise_hu}")
        params = dataclasses.replace(params, noise_hu=noise)
    scene = random_scene(
        seed, params, _triple(args.pose_deg, "--pose-deg"), _triple(args.pose_mm, "--pose-mm")
    )
    grid = planning_grid(scene, spacing, params)
    volume = render_planning(scene, grid, params, seed)
    write_series(volume, args.out / "ct", seed=seed)
    write_json(
        args.out / "truth.json", {**scene.truth(params), "seed": seed, "spacing_mm": list(spacing)}
    )
    if args.png is not None:
        from needlebot.ct.figures import phantom_png

        phantom_png(volume, scene.lesion_lps_mm, args.png)
    n = grid.shape
    print(
        f"wrote {args.out / 'ct'}/ ({n[0]} slices of {n[2]} x {n[1]}, spacing "
        f"{', '.join(f'{s:g}' for s in spacing)} mm) and {args.out / 'truth.json'}"
    )
    lesion = scene.lesion_lps_mm
    print(f"lesion at LPS ({', '.join(f'{v:.2f}' for v in lesion)}) mm")
    return 0


def _print_registration(out: dict) -> None:
    print("robot_to_lps_mm:")
    for row in out["robot_to_lps_mm"]:
        print("  " + "  ".join(f"{v:+10.4f}" for v in row))
    for f in out["fiducials"]:
        p = f["lps_mm"]
        print(
            f"  {f['name']}  LPS ({p[0]:8.2f}, {p[1]:8.2f}, {p[2]:8.2f}) mm  "
            f"residual {f['residual_mm']:.3f} mm"
        )
    print(
        f"FRE {out['fre_mm']:.3f} mm over {len(out['fiducials'])} fiducials; predicted TRE at the "
        f"workspace centre {out['tre_predicted_mm']:.3f} mm (FLE {out['fle_estimated_mm']:.3f} mm)"
    )


def _register(args: argparse.Namespace) -> int:
    from needlebot.ct.dicom import read_series
    from needlebot.ct.register import register_volume

    out = register_volume(read_series(args.series, args.reader)).to_json()
    if args.json:
        print(json.dumps(out))
    else:
        _print_registration(out)
    return 0


def _target(args: argparse.Namespace) -> int:
    import numpy as np

    from needlebot.core.atomic import write_json
    from needlebot.ct.dicom import read_series
    from needlebot.ct.register import register_volume
    from needlebot.ct.target import DriveSpec, drive, measure, plan

    target = np.array(_triple(args.target_lps, "--target-lps"))
    entry = _triple(args.entry_lps, "--entry-lps")
    duration = _number(args.duration_s, "--duration-s")
    if not 0 < duration <= 600:
        raise UserError(f"--duration-s must be in (0, 600] s, got {args.duration_s}")
    truth = None
    if args.truth is not None:
        from needlebot.ct.phantom import scene_from_truth

        try:
            truth = scene_from_truth(json.loads(args.truth.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise UserError(f"--truth {args.truth}: {exc}") from None
    spec = DriveSpec(
        args.controller,
        reach_link(args.link, args.delay_ms, None, None),
        _seed(args.seed),
        duration,
    )
    volume = read_series(args.series)
    reg = register_volume(volume)
    target_r, entry_r, _ = plan(reg, target, None if entry is None else np.array(entry))
    summary, log, planned_m = drive(target_r, entry_r, spec, quiet=args.json)
    tip_m = log.tip_m[-1]
    out = {
        **reg.to_json(),
        "target_lps_mm": target.tolist(),
        "entry_lps_mm": None if entry is None else list(entry),
        "target_robot_mm": target_r.tolist(),
        "planned_tip_robot_mm": (planned_m * 1e3).tolist(),
        "tip_robot_m": tip_m.tolist(),
        "tip_lps_mm": reg.to_lps(tip_m * 1e3).tolist(),
        "controller": spec.controller,
        "link": args.link or "constant",
        "settle_time_s": summary.metrics.get("settle_time_s"),
        "stopped_early": summary.error,
    }
    if truth is not None:
        scene, params = truth
        pivot = np.array([log.blocks_m[-1][2], log.blocks_m[-1][3], 0.0])
        confirm_dir = None if args.out is None else args.out / "confirm"
        out.update(
            measure(
                scene,
                reg,
                planned_m * 1e3,
                tip_m,
                pivot,
                volume.grid.spacing_mm,
                params,
                seed=spec.seed,
                out=confirm_dir,
            )
        )
        if confirm_dir is not None:
            out["confirm_series"] = str(confirm_dir)
    if args.out is not None:
        write_json(args.out / "target.json", out)
    if args.json:
        print(json.dumps(out))
    else:
        _print_target(out)
    return 0 if not out["stopped_early"] else 1


def _print_target(out: dict) -> None:
    def f(p: list) -> str:
        return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"

    print(
        f"registration: FRE {out['fre_mm']:.3f} mm, predicted TRE {out['tre_predicted_mm']:.3f} mm"
    )
    print(f"target  LPS {f(out['target_lps_mm'])} mm = robot {f(out['target_robot_mm'])} mm")
    print(
        f"tip     robot {f([v * 1e3 for v in out['tip_robot_m']])} mm = "
        f"LPS {f(out['tip_lps_mm'])} mm "
        f"(through the registration), {out['controller']} over {out['link']}"
    )
    if "error_true_mm" in out:
        parts = out["error_parts_mm"]
        print(
            f"error   true {out['error_true_mm']:.3f} mm; in the confirmation scan "
            f"{out['error_image_mm']:.3f} mm (tip found at LPS {f(out['tip_image_lps_mm'])} mm)"
        )
        print(
            f"parts   registration {parts['registration']:.3f} mm, "
            f"control {parts['control']:.3f} mm, "
            f"imaging {parts['imaging']:.3f} mm"
        )
    if out["stopped_early"]:
        print(f"note: the run stopped early: {out['stopped_early']}")
