"""``needlebot tune FILE``: tune a controller's settings against the physics with Optuna."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "tune",
        help="tune a controller's settings on an experiment protocol (Optuna)",
        description="Run a tuning definition (TOML): trials of the controller's settings, each "
        "running the protocol's cases and minimising the objective. A rerun with the same --out "
        "resumes the study and adds --trials more. Writes best.toml (a [[controllers]] block), "
        "study.json and plots to --out.",
    )
    p.add_argument(
        "file",
        help="tuning definition: a TOML path, or the name of a shipped one (e.g. tune_pid)",
    )
    p.add_argument("--trials", type=int, default=None, help="trials to add (default: the file's)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="an Optuna RDB URL shared by workers on many machines, e.g. "
        "postgresql://user@host:5432/db (default: a journal file in --out)",
    )
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="run the trials on a Dask cluster: a scheduler address (tcp://host:8786; needs "
        "--storage on a database server, and this needlebot on every worker) or local[:N] (a "
        "LocalCluster of N worker processes, default --workers); default: local processes",
    )
    p.add_argument("--study", default=None, metavar="NAME", help="study name (default: the file's)")
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default results/<definition name>)"
    )
    p.add_argument("--json", action="store_true", help="print study.json's object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from needlebot.core.outputs import check_output_dir
    from needlebot.core.resources import tuning_file
    from needlebot.tuning.options import TuneOptions, check_options

    opts = TuneOptions(
        out_dir=Path("."),
        trials=args.trials,
        workers=args.workers,
        storage_url=args.storage,
        study_name=args.study,
        progress=not args.quiet,
        cluster=args.cluster,
    )
    check_options(opts)  # before the heavy imports: a bad count or name fails at once
    path = tuning_file(args.file)
    from needlebot.core.atomic import jsonable
    from needlebot.tuning.definition import load_definition
    from needlebot.tuning.tune import tune

    defn = load_definition(path)
    out = args.out if args.out is not None else Path("results") / defn.name
    check_output_dir(out, "--out")
    summary = tune(defn, dataclasses.replace(opts, out_dir=out))
    if args.json:
        print(json.dumps(jsonable(summary), indent=2))
        return 0
    print(
        f"study {summary['study']} ({summary['storage']}): {summary['n_trials']} trials "
        f"({summary['n_complete']} complete, {summary['n_pruned']} pruned, "
        f"{summary['n_failed']} failed); {summary['objective']}"
    )
    print(f"  defaults: {summary['baseline_value']:.6g}")
    if summary["best_value"] is not None:
        print(f"  best:     {summary['best_value']:.6g}  (trial {summary['best_trial']})")
        print(f"  settings: {json.dumps(summary['best_settings'])}")
        print(f"best.toml: {out / 'best.toml'}")
    else:
        print("  no trial completed yet", file=sys.stderr)
    print(f"results:   {out}/ (study.json, plots)")
    return 0
