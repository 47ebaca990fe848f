"""``needlebot experiment FILE``: run an experiment file, write results, figures and video."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "experiment",
        help="run an experiment file (identification, all cases, report, video)",
        description="Run every case of an experiment file in parallel processes, writing each "
        "result atomically (an interrupted run resumes where it stopped), then the report "
        "(results.json/csv, tables, figures) and the video.",
    )
    p.add_argument(
        "file", type=Path, help="experiment definition (TOML), e.g. experiments/paper_table1.toml"
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default results/<experiment name>)"
    )
    p.add_argument("--no-video", action="store_true", help="skip the video")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="parallel processes (default: the file's 'jobs'; 0 = every CPU)",
    )
    p.add_argument(
        "--no-resume",
        action="store_true",
        help="recompute every case even when a complete result exists",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import time

    from needlebot.experiment import load_experiment, run_experiment

    if not args.file.exists():
        raise ValueError(f"experiment file {args.file} does not exist")
    if args.jobs is not None and args.jobs < 0:
        raise ValueError(f"--jobs must be >= 0, got {args.jobs}")
    cfg = load_experiment(args.file)
    t0 = time.perf_counter()
    outcome = run_experiment(
        cfg,
        args.out,
        video=not args.no_video,
        jobs=args.jobs,
        resume=not args.no_resume,
        progress=not args.quiet,
    )
    wall = time.perf_counter() - t0
    table = outcome.files.get("table1") or outcome.files.get("step_table")
    if table is not None:
        print(Path(table).read_text())
    print(
        f"experiment {cfg.name}: {len(outcome.cases)} cases in {wall:.1f} s wall "
        f"(identification {outcome.wall_time_s['identification_s']:.1f} s, "
        f"tuning {outcome.wall_time_s['tuning_s']:.1f} s, "
        f"runs {outcome.wall_time_s['runs_s']:.1f} s, "
        f"video {outcome.wall_time_s['video_s']:.1f} s)"
    )
    print(
        f"results: {outcome.out_dir}/ (results.json, results.csv, "
        f"{'table1.md, figures' if 'table1' in outcome.files else 'step_reach.md'})"
    )
    if "video" in outcome.files:
        print(f"video:   {outcome.files['video']}")
    failed = [c for c in outcome.cases if c.get("error")]
    for c in failed:
        print(
            f"note: {c['controller']} at {c['delay_ms']:g} ms stopped early: {c['error']}",
            file=sys.stderr,
        )
    return 0
