"""``needlebot workspace``: the tip workspace's convex-hull volume (cm^3) and a PNG of the cloud."""

from __future__ import annotations

import argparse
import json

from needlebot.kinematics import Geometry
from needlebot.workspace import plot_workspace, sample_workspace


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("workspace", help="sample the reachable tip workspace, print its volume")
    p.add_argument("--samples", type=int, default=20000, help="joint samples (default 20000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="renders/workspace.png", help="PNG of the tip cloud")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    ws = sample_workspace(Geometry(), n_samples=args.samples, seed=args.seed)
    png = plot_workspace(ws, args.out)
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
