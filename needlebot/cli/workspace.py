"""``needlebot workspace``: the tip workspace's convex-hull volume (cm^3) and a PNG of the cloud."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from needlebot.core.errors import UserError

#: needlebot.workspace's sample limits, repeated here so that the parser imports nothing heavy
#: (a test checks that they agree).
MIN_SAMPLES = 16
MAX_SAMPLES = 2_000_000


def _samples(text: str) -> int:
    """``--samples``: a whole number (``20000``, ``2e4``) within the limits."""
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"--samples must be a whole number, got {text!r}") from None
    if not (math.isfinite(value) and value == int(value)):
        raise UserError(f"--samples must be a whole number, got {text!r}")
    if not MIN_SAMPLES <= value <= MAX_SAMPLES:
        raise UserError(f"--samples must be within {MIN_SAMPLES}..{MAX_SAMPLES:,}, got {text}")
    return int(value)


def _png_path(text: str) -> Path:
    """``--out``: the PNG file to write; a folder, a name without .png or a folder where nothing
    can be written is refused."""
    from needlebot.core.outputs import check_output_file

    return check_output_file(text, "--out", (".png",))


def _seed(text: str) -> int:
    """``--seed``: numpy's generator takes a non-negative integer."""
    try:
        value = int(text)
    except ValueError:
        raise UserError(f"--seed must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise UserError(f"--seed must be a non-negative integer, got {value}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("workspace", help="sample the reachable tip workspace, print its volume")
    p.add_argument(
        "--samples",
        default="20000",
        help=f"joint samples, {MIN_SAMPLES}..{MAX_SAMPLES:,} (default %(default)s)",
    )
    p.add_argument("--seed", default="0", help="seed of the joint samples, >= 0 (default 0)")
    p.add_argument(
        "--out",
        default="renders/workspace.png",
        help="PNG file of the tip cloud, ending in .png (default %(default)s)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    n_samples, out = _samples(str(args.samples)), _png_path(str(args.out))
    seed = _seed(str(args.seed))
    from needlebot.kinematics import Geometry
    from needlebot.workspace import plot_workspace, sample_workspace

    ws = sample_workspace(Geometry(), n_samples=n_samples, seed=seed)
    png = plot_workspace(ws, out)
    lo, hi = ws.bounds_m * 1e3
    if args.json:
        print(
            json.dumps(
                {
                    "volume_cm3": ws.volume_m3 * 1e6,
                    "samples": len(ws.tips),
                    "bounds_mm": {"min": lo.tolist(), "max": hi.tolist()},
                    "png": str(png),
                }
            )
        )
    else:
        print(f"workspace convex hull: {ws.volume_m3 * 1e6:.3f} cm^3 from {len(ws.tips)} samples")
        print(
            f"tip bounds (mm): x [{lo[0]:.2f}, {hi[0]:.2f}]  y [{lo[1]:.2f}, {hi[1]:.2f}]  "
            f"z [{lo[2]:.2f}, {hi[2]:.2f}]"
        )
        print(f"wrote {png}")
    return 0
