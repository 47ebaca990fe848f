"""What a study leaves in its output folder: study.json, best.toml and two figures.

All files go through :mod:`needlebot.core.atomic`.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import optuna

from needlebot.core import atomic

#: Figure files in the output folder.
HISTORY_PNG = "optimization_history.png"
IMPORTANCES_PNG = "param_importances.png"


def study_summary(
    study: optuna.Study,
    *,
    storage: str,
    objective: str,
    controller: Mapping[str, Any],
    baseline: tuple[float, Mapping[str, float]],
    run: Mapping[str, Any],
) -> dict[str, Any]:
    """The object of study.json (and of ``--json``).

    ``n_trials`` counts the finished trials of the whole study (complete + pruned); failed and
    running ones are counted apart. ``best_*`` is None while no trial has completed.
    """
    states = [t.state for t in study.trials]
    count = {s: states.count(s) for s in optuna.trial.TrialState}
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = min(complete, key=lambda t: (t.value, t.number)) if complete else None
    baseline_value, baseline_cases = baseline
    best_settings = {**controller["settings"], **best.params} if best else None
    return {
        "study": study.study_name,
        "storage": storage,
        "objective": objective,
        "controller": controller["name"],
        "label": controller["label"],
        "n_trials": count[optuna.trial.TrialState.COMPLETE] + count[optuna.trial.TrialState.PRUNED],
        "n_complete": count[optuna.trial.TrialState.COMPLETE],
        "n_pruned": count[optuna.trial.TrialState.PRUNED],
        "n_failed": count[optuna.trial.TrialState.FAIL],
        "n_running": count[optuna.trial.TrialState.RUNNING],
        "best_trial": best.number if best else None,
        "best_value": best.value if best else None,
        "best_params": dict(best.params) if best else None,
        "best_settings": best_settings,
        "best_cases": dict(best.user_attrs.get("cases", {})) if best else None,
        "baseline_value": baseline_value,
        "baseline_cases": dict(baseline_cases),
        "improvement": (
            1.0 - best.value / baseline_value
            if best and best.value is not None and baseline_value and math.isfinite(baseline_value)
            else None
        ),
        **dict(run),
    }


def toml_value(v: Any) -> str:
    """A TOML literal for a setting's value (bool, int, float, str, list, table)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return (
            "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + " }"
        )
    raise TypeError(f"no TOML literal for {type(v).__name__} {v!r}")


def best_toml(summary: Mapping[str, Any]) -> str:
    """A ``[[controllers]]`` block with the best settings, ready to paste into an experiment."""
    settings = summary["best_settings"] or {}
    lines = [
        f"# Best trial ({summary['best_trial']}) of study {summary['study']!r}: "
        f"{summary['objective']} = {summary['best_value']!r}",
        f"# (the defaults: {summary['baseline_value']!r}); {summary['n_trials']} trials.",
        "[[controllers]]",
        f"label = {toml_value(summary['label'])}",
        f"name = {toml_value(summary['controller'])}",
        "",
        "[controllers.settings]",
    ]
    lines += [f"{k} = {toml_value(v)}" for k, v in settings.items()]
    return "\n".join(lines) + "\n"


def write_plots(
    study: optuna.Study,
    out_dir: Path,
    objective: str = "objective",
    metric: str = "",
    baseline_value: float | None = None,
) -> dict[str, str | None]:
    """The optimisation history (:func:`needlebot.tuning.history.history_figure`: the objective
    in the unit of ``metric``, the defaults' ``baseline_value`` as a line, pruned trials shown)
    and the parameter importances (None with a note when there is not enough to show:
    importances need two tuned settings and two completed trials)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    from needlebot.tuning.history import history_figure, metric_unit

    files: dict[str, str | None] = {"history": None, "importances": None}
    notes: list[str] = []
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if complete:
            with plt.style.context("default"):  # optuna's plots set ggplot for the process
                fig = history_figure(study, objective, metric_unit(metric), baseline_value)
                files["history"] = str(_save(fig, out_dir / HISTORY_PNG))
            plt.close("all")
        else:
            notes.append("no completed trial: no optimisation history")
        n_params = len({k for t in complete for k in t.params})
        if n_params >= 2 and len(complete) >= 2:
            try:
                ax = ovm.plot_param_importances(study)
            except (ValueError, RuntimeError) as exc:
                notes.append(f"parameter importances not computed: {exc}")
            else:
                files["importances"] = str(_save(ax.figure, out_dir / IMPORTANCES_PNG))
                plt.close("all")
        else:
            notes.append("parameter importances need >= 2 tuned settings and >= 2 completed trials")
    if notes:
        files["notes"] = "; ".join(notes)
    return files


def _save(fig: Any, path: Path) -> Path:
    fig.set_size_inches(9.0, 4.5)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return path


def write_outputs(summary: dict[str, Any], out_dir: Path) -> dict[str, str]:
    """best.toml (when a trial completed) and study.json; returns {what: path}."""
    files = {"study": str(out_dir / "study.json")}
    if summary["best_settings"] is not None:
        atomic.write_text(out_dir / "best.toml", best_toml(summary))
        files["best"] = str(out_dir / "best.toml")
    atomic.write_json(out_dir / "study.json", summary)
    return files
