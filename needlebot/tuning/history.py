"""The study's optimisation history as a figure: every completed trial's objective (with its
unit), the best so far, the defaults' value as a line, and the pruned trials along the top
(their objective was never computed: they stopped after the cases that showed them poor)."""

from __future__ import annotations

import math
from typing import Any

import optuna

#: Unit of a metric by its name's suffix.
UNITS = {"cm": "cm", "mm": "mm", "m": "m", "s": "s", "ms": "ms", "us": "µs", "pct": "%"}


def metric_unit(metric: str) -> str:
    """The unit of a case metric from its name's suffix (``ya_error_std_cm`` -> ``cm``), or
    ``""`` when the name has none."""
    return UNITS.get(metric.rsplit("_", 1)[-1], "") if "_" in metric else ""


def history_figure(
    study: optuna.Study, objective: str, unit: str, baseline_value: float | None
) -> Any:
    """A matplotlib figure of the study's history (trial number on x, the objective in
    ``unit`` on y, log scale when it spans more than a decade)."""
    import matplotlib.pyplot as plt
    from matplotlib.transforms import blended_transform_factory

    trials = study.get_trials(deepcopy=False)
    done = [
        t for t in trials if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None
    ]
    pruned = [t for t in trials if t.state == optuna.trial.TrialState.PRUNED]
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    label_unit = f" ({unit})" if unit else ""
    if done:
        xs = [t.number for t in done]
        ys = [float(t.value) for t in done]  # type: ignore[arg-type]
        ax.plot(xs, ys, "o", ms=4, color="#0072B2", alpha=0.75, label=f"complete ({len(done)})")
        best, best_y = math.inf, []
        for y in ys:
            best = min(best, y)
            best_y.append(best)
        ax.step(xs, best_y, where="post", color="#D55E00", lw=1.6, label="best so far")
        finite = [y for y in ys if math.isfinite(y) and y > 0]
        if finite and max(finite) / min(finite) > 10:
            ax.set_yscale("log")
    if baseline_value is not None and math.isfinite(baseline_value):
        ax.axhline(
            baseline_value,
            color="0.3",
            ls="--",
            lw=1.2,
            label=f"the defaults: {baseline_value:.4g}{(' ' + unit) if unit else ''}",
        )
    if pruned:
        top = blended_transform_factory(ax.transData, ax.transAxes)
        ax.plot(
            [t.number for t in pruned],
            [0.97] * len(pruned),
            "x",
            ms=6,
            color="#CC79A7",
            transform=top,
            label=f"pruned ({len(pruned)}): stopped early, no objective",
        )
    ax.set_xlabel("trial number")
    ax.set_ylabel(f"objective{label_unit}")
    ax.set_title(f"{study.study_name}: {objective}", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return fig
