"""The robustness study's report: the summary table (robustness.md) and the figure of the
distributions over seeds per controller and condition (robustness_ya_std.png)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core import atomic
from needlebot.experiment.paper import lead_in_s
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import ExperimentConfig
from needlebot.experiment.summary import (
    BOOTSTRAP_RESAMPLES,
    CI_LEVEL,
    TIP_SETTLING,
    YA_STD,
    groups,
)
from needlebot.experiment.words import delay_model_text, seed_list

ROBUSTNESS_MD = "robustness.md"
ROBUSTNESS_FIG = "robustness_ya_std.png"


def _f(x: Any, spec: str = ".4f") -> str:
    return "—" if x is None else format(x, spec)


def _ci(row: dict[str, Any], name: str, q: int, spec: str = ".4f") -> str:
    """``"p [low, high]"`` of percentile ``q`` of figure ``name`` in a summary row."""
    value = row.get(f"{name}_p{q}")
    low, high = row.get(f"{name}_p{q}_ci_low"), row.get(f"{name}_p{q}_ci_high")
    if low is None or high is None:
        return _f(value, spec)
    return f"{_f(value, spec)} [{_f(low, spec)}, {_f(high, spec)}]"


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
    hold = cfg.reference.hold_s
    window = (
        f"over the {cfg.loop.duration_s - hold:g} s of sines only, as Table 1 (the "
        f"{hold:g} s hold after them left out)"
        if hold > 0
        else f"over the whole {cfg.loop.duration_s:g} s run, as Table 1"
    )
    leads = sorted({lead_in_s(cfg, r["controller"]) for r in summary})
    lead_text = (
        "No lead-in: the reference moves from t = 0."
        if leads == [0.0]
        else "Lead-in: " + " / ".join(f"{v:g} s" for v in leads) + " at rest before t = 0, the "
        "reference held at its first value (per row below); not part of any figure."
    )
    lines = [
        f"# Robustness over seeds: {cfg.name}",
        "",
        f"Seeds {seed_list(cfg.case_seeds)} (sensor noise, loop and link draws); "
        f"{varied}.",
        lead_text,
        f"y_a error std: the std (N - 1) of the y_a error per run (cm), {window}; median, p95, "
        f"p99, max over the runs; [low, high]: the {CI_LEVEL:.0%} bootstrap confidence interval "
        f"of the percentile ({BOOTSTRAP_RESAMPLES} resamples of the runs).",
        "Delay in the prediction: none, told, or learned from the link's echoes starting from "
        "the controller's initial guess.",
    ]
    if hold > 0:
        lines.append(
            f"Settling tip error: the largest tip error from {hold / 2:g} to {hold:g} s after the "
            "sines stop (the reference held still; the tip is still settling then, so this is "
            "the tail of the transient, not a static error), mm; p95 over the runs."
        )
    settling = "| settling tip error p95 (mm) | p99 (mm) " if hold > 0 else ""
    lines += [
        "",
        "| controller | scenario | lead-in (s) | delay in the prediction | n "
        f"| y_a std median (cm) | p95 (cm) | p99 (cm) | max (cm) {settling}| failed |",
        "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if hold > 0 else "") + "---|",
    ]
    for r in summary:
        scenario = r["scenario"] or f"constant {r['delay_ms']:g} ms"
        spec = cfg.controller(r["controller"])
        tip = (
            f"| {_ci(r, TIP_SETTLING, 95, '.3f')} | {_ci(r, TIP_SETTLING, 99, '.3f')} "
            if hold > 0
            else ""
        )
        lines.append(
            f"| {r['controller']} | {scenario} | {lead_in_s(cfg, r['controller']):g} "
            f"| {delay_model_text(spec)} | {r['n']} | {_f(r[f'{YA_STD}_median'])} "
            f"| {_ci(r, YA_STD, 95)} | {_ci(r, YA_STD, 99)} | {_f(r[f'{YA_STD}_max'])} {tip}"
            f"| {r['failed']} |"
        )
    return "\n".join(lines) + "\n"


def _condition_title(cfg: ExperimentConfig, condition: str) -> str:
    """A panel title: the scenario's name and its link in words, or the constant delay."""
    if condition in {sc.name for sc in cfg.scenarios}:
        up = cfg.scenario(condition).link().uplink
        text = f"{up.delay_ms:g}"
        if up.drift_to_ms is not None:
            text += f" → {up.drift_to_ms:g}"
        if up.jitter != "none" and up.jitter_ms > 0:
            text += f" ± {up.jitter_ms:g}"
        loss = up.loss + up.burst_loss
        return f"{condition}\n{text} ms" + (f", {loss * 100:g} % loss" if loss else "")
    return f"constant delay\n{condition}"


def distribution_figure(cfg: ExperimentConfig, out: Path, results: list[CaseResult]) -> Path:
    """Box and strip plot of the y_a error std over the runs: one panel per condition (titled
    with its link), one box per controller (log scale), every run a point. Written atomically
    to ``out / ROBUSTNESS_FIG``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.style.context("default"):  # not a style another library set in this process
        return _distribution_figure(cfg, out, results, plt)


def _distribution_figure(
    cfg: ExperimentConfig, out: Path, results: list[CaseResult], plt: Any
) -> Path:
    by = groups([r for r in results if r.complete])
    conditions = list(dict.fromkeys(c for _, c in by))
    labels = list(dict.fromkeys(lbl for lbl, _ in by))
    fig, axes = plt.subplots(
        1, len(conditions), figsize=(3.6 * len(conditions) + 1.2, 4.8), sharey=True, squeeze=False
    )
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    colours = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
    for ax, cond in zip(axes[0], conditions, strict=True):
        data, names = [], []
        for label in labels:
            rs = by.get((label, cond))
            if rs:
                data.append([r.metrics[YA_STD] for r in rs])
                names.append(label)
        ax.boxplot(data, widths=0.6, showfliers=False, medianprops={"color": "black"})
        for i, (label, values) in enumerate(zip(names, data, strict=True), start=1):
            colour = colours[labels.index(label) % len(colours)]
            x = i + rng.uniform(-0.15, 0.15, len(values))
            ax.plot(x, values, "o", ms=3.5, alpha=0.7, color=colour)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=25, ha="right", fontsize=10)
        ax.set_title(_condition_title(cfg, cond), fontsize=11)
        ax.set_yscale("log")
        ax.tick_params(axis="y", labelsize=10)
        ax.grid(alpha=0.3, which="both")
    hold = cfg.reference.hold_s
    over = f"over the {cfg.loop.duration_s - hold:g} s of sines" if hold > 0 else "over the run"
    axes[0, 0].set_ylabel(f"y_a error std per run (cm),\n{over}", fontsize=11)
    runs = len({r.seed for r in results})
    fig.suptitle(
        f"{cfg.name}: tracking error of each of {runs} seeded runs (plant mismatch, noise, link "
        "draws) per controller and link; box = quartiles, line = median",
        fontsize=11,
    )
    fig.tight_layout()
    path = out / ROBUSTNESS_FIG
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return path
