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
        "file",
        help="experiment definition: a TOML path, or the name of a shipped experiment "
        "(e.g. paper_table1)",
    )
    p.add_argument("--out", default=None, help="output folder (default results/<experiment name>)")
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
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="run the cases on a Dask cluster: a scheduler address (tcp://host:8786; every "
        "worker needs this needlebot installed) or local[:N] (a LocalCluster of N worker "
        "processes, default --jobs); default: the local process pool",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def renders(args: argparse.Namespace) -> bool:
    """An experiment renders its video unless ``--no-video`` (the file may turn it off too)."""
    return not args.no_video


def run(args: argparse.Namespace) -> int:
    import time

    from needlebot.core.errors import UserError
    from needlebot.core.resources import experiment_file

    if args.jobs is not None and not 0 <= args.jobs <= 256:
        raise UserError(f"--jobs must be in 0..256 (0 = every CPU), got {args.jobs}")
    path = experiment_file(args.file)  # before the heavy imports: a bad path fails at once
    from needlebot.ct.study import is_study_file, run_study_command

    if is_study_file(path):  # a CT targeting study: its own cases and report
        return run_study_command(
            path,
            args.out,
            args.jobs,
            progress=not args.quiet,
            resume=not args.no_resume,
            cluster=args.cluster,
        )
    from needlebot.experiment.bound import bound_text
    from needlebot.experiment.run import run_experiment
    from needlebot.experiment.spec import load_experiment

    cfg = load_experiment(path)
    t0 = time.perf_counter()
    outcome = run_experiment(
        cfg,
        args.out,
        video=not args.no_video,
        jobs=args.jobs,
        resume=not args.no_resume,
        progress=not args.quiet,
        cluster=args.cluster,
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
    if outcome.bound:
        print(bound_text(outcome.bound, outcome.wall_time_s["runs_s"]))
    print(
        f"results: {outcome.out_dir}/ (results.json, results.csv, "
        f"{'table1.md, figures' if 'table1' in outcome.files else 'step_reach.md'})"
    )
    if "video" in outcome.files:
        print(f"video:   {outcome.files['video']}")
    for c in outcome.failed:
        print(
            f"needlebot experiment: error: {c.controller} at {c.delay_ms:g} ms stopped early "
            f"(no table row): {c.error}",
            file=sys.stderr,
        )
    return 1 if outcome.failed else 0
