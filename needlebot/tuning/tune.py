"""A whole tuning run: prepare, run the trials with a progress bar, write the outputs."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any

from needlebot.core.atomic import remove_stale_temps
from needlebot.identification.arx import PlantModel
from needlebot.tuning.definition import TuningDefinition
from needlebot.tuning.options import TuneOptions, check_options, check_study_name
from needlebot.tuning.outputs import study_summary, write_outputs, write_plots
from needlebot.tuning.storage import repair_journal, storage_spec
from needlebot.tuning.study import TrialEvent, load, prepare, run_trials

__all__ = ["TuneOptions", "check_options", "tune"]


def tune(
    defn: TuningDefinition,
    opts: TuneOptions,
    log: Callable[[str], None] | None = None,
    model: PlantModel | None = None,
) -> dict[str, Any]:
    """Create or resume the study, add the trials, write study.json, best.toml and the plots;
    returns study.json's object. ``model``: the protocol's identified plant when the caller
    has it (else it is identified once, or reused from the model cache, when needed)."""
    log = log or (lambda msg: print(msg, file=sys.stderr))
    check_options(opts)
    spec = storage_spec(opts.storage_url, opts.out_dir, defn.search.heartbeat_s)
    check_study_name(opts.study_name or defn.name)
    if spec.journal_path is not None:
        repair_journal(spec.journal_path, log)
    t0 = time.perf_counter()
    prepared, baseline = prepare(defn, spec, opts.study_name, log, model)
    t_prepared = time.perf_counter()
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(opts.out_dir)
    trials = opts.trials if opts.trials is not None else defn.trials
    if opts.up_to:
        trials = max(0, trials - prepared.n_finished)
    objective = defn.objective.describe(len(prepared.cases))
    bar = _progress(trials, opts.progress and trials > 0, prepared.study_name)
    best = [math.inf]

    def report(event: TrialEvent) -> None:
        _number, state, value = event
        if state == "COMPLETE" and value is not None and value < best[0]:
            best[0] = value
        if bar is not None:
            bar.update(1)
            if math.isfinite(best[0]):
                bar.set_postfix_str(f"best {best[0]:.5g} (defaults {baseline.value:.5g})")

    n_local = max(1, min(opts.workers, trials))
    where = f"{n_local} local process" + ("es" if n_local > 1 else "")
    try:
        if trials and opts.cluster is not None:
            from needlebot.tuning.cluster import run_trials_on_cluster

            where = run_trials_on_cluster(prepared, trials, opts.cluster, opts.workers, report)
        elif trials:
            run_trials(prepared, trials, opts.workers, report)
    finally:
        if bar is not None:
            bar.close()
    t_trials = time.perf_counter()
    study = load(prepared)
    plots = write_plots(
        study, opts.out_dir, objective, defn.objective.metric, baseline_value=baseline.value
    )
    trial_s = t_trials - t_prepared
    summary = study_summary(
        study,
        storage=spec.display(),
        objective=objective,
        controller={
            "name": defn.controller.name,
            "label": defn.controller.block_label,
            "settings": dict(defn.controller.settings),
        },
        baseline=(baseline.value, baseline.cases),
        run={
            "cases": [c.key for c in prepared.cases],
            "sampler": defn.search.sampler,
            "pruner": defn.search.pruner,
            "seed": defn.search.seed,
            "workers": opts.workers,
            "cluster": opts.cluster,
            "ran_on": where,
            "trials_this_run": trials,
            "wall_time_s": {"prepare": t_prepared - t0, "trials": trial_s},
            "trials_per_minute": 60.0 * trials / trial_s if trials and trial_s > 0 else None,
            "plots": plots,
        },
    )
    write_outputs(summary, opts.out_dir)
    return summary


def _progress(total: int, enabled: bool, name: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=f"tune {name}", unit="trial", file=sys.stderr, dynamic_ncols=True)
