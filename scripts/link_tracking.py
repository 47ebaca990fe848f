"""Track the paper's sine references (an experiment file's protocol: its plant, sensors, loop,
lead-in, reference and identified model) with one controller over a named link preset, the delay
not told to the controller, over a few seeds; print the y_a error std (cm) and the link figures.

    python scripts/link_tracking.py experiments/paper_table1.toml --link jittery-250 --seeds 0,1,2
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from needlebot.controllers import registry
from needlebot.experiment.assemble import make_context, make_plant
from needlebot.experiment.modelstore import cached_model
from needlebot.experiment.spec import load_experiment
from needlebot.link import preset
from needlebot.loop import run_loop
from needlebot.loop.metrics import tracking_metrics
from needlebot.loop.reference import paper_sines, sample_times


def _link(text: str) -> object:
    """A preset by name, or ``constant:D`` (D ms); ``fast:D`` is link = None with delay D."""
    if text.startswith("constant:"):
        from needlebot.link.presets import constant

        return constant(float(text.split(":", 1)[1]))
    return preset(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("experiment")
    ap.add_argument("--link", default="jittery-250")
    ap.add_argument("--controller", default="mpc")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--live", action="store_true", help="live reference (no preview)")
    ap.add_argument("--known-ms", type=float, default=None, help="tell the controller this delay")
    ap.add_argument("--lead-in-s", type=float, default=None, help="override the lead-in (s)")
    ap.add_argument("--set", action="append", default=[], help="controller setting KEY=JSON")
    ap.add_argument("--drive", action="append", default=[], help="drive parameter KEY=JSON")
    args = ap.parse_args()
    cfg = load_experiment(args.experiment)
    if args.drive:
        drive = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.drive)}
        plant = dataclasses.replace(cfg.plant, drive=dataclasses.replace(cfg.plant.drive, **drive))
        cfg = dataclasses.replace(cfg, plant=plant)
    model = cached_model(cfg, log=lambda msg: None)
    ref = paper_sines(
        sample_times(cfg.loop.duration_s, cfg.loop.ts_s),
        cfg.reference.amplitude_m,
        cfg.reference.clip_m,
    )
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        cfg_s = dataclasses.replace(cfg, seed=seed)
        plant = make_plant(cfg_s)
        known = None if args.known_ms is None else args.known_ms * 1e-3
        ctx = dataclasses.replace(make_context(cfg_s, plant, model, 0.0), delay_s=known)
        settings = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
        ctrl = registry.create(args.controller, ctx, **settings)
        params = dataclasses.replace(cfg.loop, seed=seed, live_reference=args.live)
        if args.link.startswith("fast:"):  # link = None: the constant preset's fast path
            params = dataclasses.replace(params, command_delay_ms=float(args.link[5:]))
        else:
            params = dataclasses.replace(params, link=_link(args.link))
        if args.lead_in_s is not None:
            params = dataclasses.replace(params, lead_in_s=args.lead_in_s)
        log = run_loop(plant, ctrl, ref, params)
        m = tracking_metrics(log, cfg.geometry)
        rows.append({"seed": seed, "ya_error_std_cm": m["ya_error_std_cm"], **log.stats})
    stds = np.array([r["ya_error_std_cm"] for r in rows])
    keys = ("seed", "ya_error_std_cm", "delay_model_ms", "delay_uplink_estimate_ms",
            "link_commands_lost", "link_commands_sent", "solve_time_median_s")  # fmt: skip
    for r in rows:
        print(json.dumps({k: r.get(k) for k in keys}))
    print(f"{args.controller} over {args.link}: y_a error std {stds.mean():.4f} cm mean, "
          f"{stds.max():.4f} max over {len(stds)} seeds")  # fmt: skip


if __name__ == "__main__":
    main()
