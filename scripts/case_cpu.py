"""CPU time per case of an experiment, by controller, in this one process.

    .venv/bin/python scripts/case_cpu.py [EXPERIMENT] [--seeds 3,4] [--labels mpc,pid]

Runs the experiment's cases of the given seeds (every scenario and delay) one after another,
the first case of each controller once before the clock (so the per-process caches, such as the
MPC core templates, are built as a sweep's worker has them), and prints the CPU seconds
(``time.process_time``) per case for each controller label. Pin it to a core
(``taskset -c 1``) and take the best of a few rounds: on a shared machine the wall time of a
sweep says less than this. Nothing is written.
"""

from __future__ import annotations

import argparse
import collections
import time

from needlebot.core.resources import experiment_file
from needlebot.experiment.assemble import case_setup, run_setup
from needlebot.experiment.modelstore import cached_model
from needlebot.experiment.spec import cases, load_experiment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", nargs="?", default="telesurgery")
    parser.add_argument("--seeds", default="3,4", help="comma-separated seeds (default 3,4)")
    parser.add_argument("--labels", default=None, help="comma-separated controller labels")
    args = parser.parse_args()
    cfg = load_experiment(experiment_file(args.experiment))
    seeds = {int(s) for s in args.seeds.split(",")}
    labels = None if args.labels is None else set(args.labels.split(","))
    model = cached_model(cfg, log=lambda *a: None)
    chosen = [
        c for c in cases(cfg) if c.seed in seeds and (labels is None or c.label in labels)
    ]
    if not chosen:
        parser.error("no case of those seeds and labels")
    warmed: set[str] = set()
    for case in chosen:
        if case.label not in warmed:
            warmed.add(case.label)
            run_setup(case_setup(cfg, case, model, {}))
    cpu_s: dict[str, float] = collections.defaultdict(float)
    count: collections.Counter[str] = collections.Counter()
    for case in chosen:
        setup = case_setup(cfg, case, model, {})
        t0 = time.process_time()
        run_setup(setup)
        cpu_s[case.label] += time.process_time() - t0
        count[case.label] += 1
    for label, total in cpu_s.items():
        print(f"{label:12s} {total / count[label]:.4f} s CPU per case over {count[label]}")


if __name__ == "__main__":
    main()
