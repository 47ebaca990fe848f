"""The robustness study's report: the summary table (robustness.md) and the figure of the
distributions over seeds per controller and condition (robustness_ya_std.png)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core import atomic
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import ExperimentConfig
from needlebot.experiment.summary import TIP_STATIC, YA_STD, groups

ROBUSTNESS_MD = "robustness.md"
ROBUSTNESS_FIG = "robustness_ya_std.png"


def _f(x: Any, spec: str = ".4f") -> str:
    return "—" if x is None else format(x, spec)


def robustness_markdown(cfg: ExperimentConfig, summary: list[dict[str, Any]]) -> str:
    """The summary rows (:func:`needlebot.experiment.summary.summary_rows`) as Markdown, with
    what varied between the runs."""
    m = cfg.mismatch
    varied = (
        f"plant mismatch: {', '.join(m.parameters)} each × U(1 − {m.spread:g}, 1 + {m.spread:g}), "
        "drawn per seed (the controllers' model identified on the nominal plant)"
        if m.parameters
        else "no plant mismatch (every run on the nominal plant)"
    )
    lines = [
        f"# Robustness over seeds: {cfg.name}",
        "",
        f"Seeds {', '.join(map(str, cfg.case_seeds))} (sensor noise, loop and link draws); "
        f"{varied}.",
        "y_a error std: Table 1's figure per run (cm); median, p95, max over the runs.",
    ]
    if cfg.reference.hold_s > 0:
        lines.append(
            f"Static tip error: the largest tip error over the last {cfg.reference.hold_s / 2:g} s "
            f"of each run, the second half of a {cfg.reference.hold_s:g} s hold of the reference "
            "after the sines (mm); p95 over the runs."
        )
    lines += [
        "",
        "| controller | scenario | n | y_a std median (cm) | p95 (cm) | max (cm) "
        "| static tip error p95 (mm) | failed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary:
        scenario = r["scenario"] or f"constant {r['delay_ms']:g} ms"
        lines.append(
            f"| {r['controller']} | {scenario} | {r['n']} | {_f(r[f'{YA_STD}_median'])} "
            f"| {_f(r[f'{YA_STD}_p95'])} | {_f(r[f'{YA_STD}_max'])} "
            f"| {_f(r.get(f'{TIP_STATIC}_p95'), '.3f')} | {r['failed']} |"
        )
    return "\n".join(lines) + "\n"


def distribution_figure(out: Path, results: list[CaseResult]) -> Path:
    """Box and strip plot of the y_a error std over the runs: one panel per condition, one box
    per controller (log scale). Written atomically to ``out / ROBUSTNESS_FIG``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = groups([r for r in results if r.complete])
    conditions = list(dict.fromkeys(c for _, c in by))
    labels = list(dict.fromkeys(lbl for lbl, _ in by))
    fig, axes = plt.subplots(
        1, len(conditions), figsize=(3.2 * len(conditions) + 1, 4), sharey=True, squeeze=False
    )
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    for ax, cond in zip(axes[0], conditions, strict=True):
        data, names = [], []
        for label in labels:
            rs = by.get((label, cond))
            if rs:
                data.append([r.metrics[YA_STD] for r in rs])
                names.append(label)
        ax.boxplot(data, widths=0.6, showfliers=False)
        for i, values in enumerate(data, start=1):
            ax.plot(i + rng.uniform(-0.15, 0.15, len(values)), values, "o", ms=3, alpha=0.6)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=8)
        ax.set_title(cond, fontsize=9)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("y_a error std per run (cm)")
    fig.suptitle("Tracking error over seeds, per controller and link")
    fig.tight_layout()
    path = out / ROBUSTNESS_FIG
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return path
