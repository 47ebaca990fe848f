"""The one module that knows the paper: its Table 1, which of its rows a case compares with
(``registry.info(name).paper_row``), the authors' reference data, and the paper's figures."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.controllers import registry
from needlebot.core import atomic
from needlebot.experiment.assemble import case_reference
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, ExperimentConfig
from needlebot.experiment.summary import YA_STD, groups, mean_sd_text, metric_spread
from needlebot.loop.metrics import cold_start_floor_std_cm

#: Table 1 as printed in the paper (std of the y_a error, cm; its PID-0 entry is a typo for
#: 0.5860). These are the paper's published numbers, shown next to ours.
PAPER_TABLE1_CM: dict[str, float] = {
    "Y1-MPC-250": 0.6625,
    "Y1-MPC-150": 0.4048,
    "Y1-MPC-50": 0.1512,
    "Y1-MPC-0": 0.0728,
    "Y1-pid-250": 1.6730,
    "Y1-pid-150": 0.7067,
    "Y1-pid-50": 0.6178,
    "Y1-pid-0": 0.6860,
    "Y1-reality-0": 0.1077,
}
AUTHORS_TABLE = "authors-table1.csv"
AUTHORS_RUNS = "authors-mpc-pid-runs.npz"


def find_authors_dir(cfg: ExperimentConfig) -> Path | None:
    """The authors' reference folder if it can be found (cwd, then the repository's parent)."""
    from needlebot import MODELS_DIR

    for c in (Path(cfg.authors_reference), MODELS_DIR.parent / cfg.authors_reference):
        if (c / AUTHORS_TABLE).exists():
            return c
    return None


def authors_table(folder: Path | None) -> dict[str, float] | None:
    """The authors' data, recomputed (case -> std of the y_a error, cm); None without it."""
    if folder is None:
        return None
    with open(folder / AUTHORS_TABLE, newline="") as f:
        return {row["case"]: float(row["data_std_cm"]) for row in csv.DictReader(f)}


def paper_case(registry_name: str, delay_ms: float) -> str | None:
    """The paper's Table 1 column a controller at a delay compares with, if any."""
    row = registry.info(registry_name).paper_row
    if row is None:
        return None
    key = f"Y1-{row}-{delay_ms:g}"
    return key if key in PAPER_TABLE1_CM else None


def protocol(cfg: ExperimentConfig, label: str, scenario: str | None) -> str:
    """Which Table 1 a row belongs in: ``"paper"`` (the paper's protocol: a constant delay known
    to the controller as the authors' was, no lead-in, the reference previewed),
    ``"lead-in"`` (the same with a lead-in) or ``"link"`` (over a link scenario, the delay not
    told to the controller, or the reference streamed live)."""
    spec = cfg.controller(label)
    if scenario or not spec.delay_known or spec.live_reference:
        return "link"
    return "lead-in" if lead_in_s(cfg, label) > 0 else "paper"


def lead_in_s(cfg: ExperimentConfig, label: str) -> float:
    """The lead-in (s) of a controller's runs."""
    spec = cfg.controller(label)
    return spec.lead_in_s if spec.lead_in_s >= 0 else cfg.loop.lead_in_s


def table1_rows(
    cfg: ExperimentConfig, results: list[CaseResult], authors: dict[str, float] | None
) -> list[dict]:
    """One row per controller × condition over its seeds' complete runs, with its protocol, the
    cold-start floor (no lead-in only), and the paper's printed value and the authors' data
    beside it (``authors_data_cm`` is ``"n/a"`` when the authors' folder was not found). The
    ratio to the paper is given only for rows on the paper's protocol."""
    ref = case_reference(cfg, None)[0]
    out = []
    for (label, _), rs in groups(results).items():
        first = rs[0]
        std = metric_spread(rs, YA_STD)
        if std["n"] == 0:
            continue
        proto = protocol(cfg, label, first.scenario)
        key = paper_case(first.registry_name, first.delay_ms) if proto == "paper" else None
        paper = PAPER_TABLE1_CM.get(key) if key else None
        data: Any = "n/a" if authors is None else (authors.get(key) if key else None)
        lead = lead_in_s(cfg, label)
        floor = (
            cold_start_floor_std_cm(ref, cfg.loop.ts_s, first.delay_ms * 1e-3)
            if lead == 0
            else None
        )
        name = f"{label}@{first.scenario}" if first.scenario else f"{label}-{first.delay_ms:g}"
        out.append(
            {
                "case": name,
                "protocol": proto,
                "controller": label,
                "scenario": first.scenario,
                "delay_ms": first.delay_ms,
                "delay_known": cfg.controller(label).delay_known,
                "lead_in_s": lead,
                "seeds": std["n"],
                "std_cm": std,
                "tip_rms_mm": metric_spread(rs, "tip_rms_mm"),
                "floor_cm": floor,
                "paper_case": key,
                "paper_cm": paper,
                "authors_data_cm": data,
                "ratio_to_paper": None if not paper else float(std["mean"] or 0.0) / paper,
            }
        )
    return out


def _f(x: Any, spec: str = ".4f") -> str:
    if isinstance(x, str):
        return x
    return "—" if x is None else format(x, spec)


def table1_markdown(
    cfg: ExperimentConfig, results: list[CaseResult], authors_dir: Path | None
) -> str:
    """Table 1 of our complete cases as Markdown, over seeds (mean ± sd), in three labelled
    tables: the paper's protocol (with the ratio to the paper), the lead-in rows, the
    uncertain-link rows."""
    authors = authors_table(authors_dir)
    source = (
        "authors' data = recomputed from the authors' logged runs (its PID-0 is 0.5860: the "
        "paper's 0.6860 is a typo)."
        if authors is not None
        else f"authors' data: n/a (the authors' folder {cfg.authors_reference!r} was not found)."
    )
    rows = table1_rows(cfg, results, authors)
    lines = [
        f"# Table 1 on MuJoCo physics: {cfg.name}",
        "",
        "Std (N-1) of the y_a block error over the run, cm (Table 1's figure; the paper's caption",
        "says variance, cm², which is its square), as mean ± sd over the seeds "
        f"{', '.join(map(str, cfg.case_seeds))} (sensor noise and link draws).",
        "Cold-start floor: the std if the block stood still up to t = TD (the first command acts",
        "at TD) and tracked the reference exactly afterwards; no controller without a lead-in",
        "can go below it.",
    ]
    paper_rows = [t for t in rows if t["protocol"] == "paper"]
    if paper_rows:
        lines += [
            "",
            "## The paper's protocol: no lead-in, the delay known (as the authors' was)",
            "",
            f"Paper = the value printed in the paper; {source} Ratio = our mean / paper.",
            "",
            "| case | seeds | ours, std (cm) | cold-start floor (cm) | tip RMS (mm) | paper case "
            "| paper (cm) | authors' data (cm) | ours / paper |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
    for t in paper_rows:
        lines.append(
            f"| {t['case']} | {t['seeds']} | {mean_sd_text(t['std_cm'])} | {_f(t['floor_cm'])} "
            f"| {mean_sd_text(t['tip_rms_mm'], '.3f')} | {t['paper_case'] or '—'} "
            f"| {_f(t['paper_cm'])} | {_f(t['authors_data_cm'])} "
            f"| {_f(t['ratio_to_paper'], '.3f')} |"
        )
    lead = [t for t in rows if t["protocol"] == "lead-in"]
    if lead:
        lines += [
            "",
            "## With a lead-in (not the paper's protocol): the delay known, the plant at rest",
            "",
            "Before t = 0 the reference is held at its first value for the lead-in, so a",
            "controller with preview fills the delay line before the motion starts. No ratio to",
            "the paper: its runs had no lead-in.",
            "",
            "| case | seeds | lead-in (s) | ours, std (cm) | max over seeds (cm) | tip RMS (mm) |",
            "|---|---|---|---|---|---|",
        ]
        for t in lead:
            lines.append(
                f"| {t['case']} | {t['seeds']} | {t['lead_in_s']:g} | {mean_sd_text(t['std_cm'])} "
                f"| {_f(t['std_cm']['max'])} | {mean_sd_text(t['tip_rms_mm'], '.3f')} |"
            )
    link = [t for t in rows if t["protocol"] == "link"]
    if link:
        lines += [
            "",
            "## Over an uncertain link (not the paper's protocol)",
            "",
            "The controller is not told the delay (it learns it from the link), or the link is a",
            "scenario with jitter, loss or drift (docs/link.md), or the reference is streamed",
            "live. The floor is at the nominal delay, for rows without a lead-in.",
            "",
            "| case | link | delay told | lead-in (s) | seeds | ours, std (cm) "
            "| max over seeds (cm) | cold-start floor (cm) | tip RMS (mm) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for t in link:
            where = t["scenario"] or f"constant {t['delay_ms']:g} ms"
            told = "yes" if t["delay_known"] else "no"
            lines.append(
                f"| {t['case']} | {where} | {told} | {t['lead_in_s']:g} | {t['seeds']} "
                f"| {mean_sd_text(t['std_cm'])} | {_f(t['std_cm']['max'])} "
                f"| {_f(t['floor_cm'])} | {mean_sd_text(t['tip_rms_mm'], '.3f')} |"
            )
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ figures
#: Line colours (Okabe-Ito, colour-blind safe): the headline case's first, then the others'.
HEADLINE_COLOUR = "#009E73"
CASE_COLOURS = ("#0072B2", "#CC79A7", "#D55E00", "#000000", "#E69F00", "#56B4E9")
CASE_DASHES = ("-", "--", "-.", (0, (5, 1, 1, 1, 1, 1)))
REFERENCE_STYLE = {"color": "0.78", "lw": 4.0, "zorder": 1, "solid_capstyle": "butt"}


def headline_label(cfg: ExperimentConfig) -> str | None:
    """The case the figures put forward: the first main (not supplementary) controller of the
    experiment that reproduces no row of the paper (``registry.info(name).paper_row`` is None);
    None when every main controller is a paper row."""
    for spec in cfg.controllers:
        if not spec.supplementary and registry.info(spec.registry_name).paper_row is None:
            return spec.label
    return None


def line_styles(cfg: ExperimentConfig, labels: list[str]) -> dict[str, dict[str, Any]]:
    """Matplotlib keywords per case label: the headline thick, solid and on top; supplementary
    cases thin and dotted; the others in distinct colours and dash patterns."""
    head = headline_label(cfg)
    supplementary = {c.label for c in cfg.controllers if c.supplementary}
    styles: dict[str, dict[str, Any]] = {}
    k = 0
    for label in labels:
        if label == head:
            styles[label] = {"color": HEADLINE_COLOUR, "lw": 2.4, "ls": "-", "zorder": 10}
            continue
        colour = CASE_COLOURS[k % len(CASE_COLOURS)]
        dash = ":" if label in supplementary else CASE_DASHES[k % len(CASE_DASHES)]
        styles[label] = {"color": colour, "lw": 1.1, "ls": dash, "zorder": 3 + k % 5}
        k += 1
    return styles


def _legend_outside(ax: Any) -> None:
    """The panel's legend to the right of its axes (never on the data)."""
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _error_std(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def paper_figures(
    cfg: ExperimentConfig,
    out: Path,
    cases: list[Case],
    results: list[CaseResult],
    arrays: list[dict[str, np.ndarray]],
    authors_dir: Path | None,
) -> dict[str, Path]:
    """Figures 8-10 of the paper for our complete cases, and the overlay on the authors' runs
    when their data is there. Each file is written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    delays = sorted({c.delay_ms for c in cases})
    labels = list(dict.fromkeys(c.label for c in cases))
    by_case = {
        (c.label, c.delay_ms): a
        for c, r, a in zip(cases, results, arrays, strict=True)
        if r.complete
    }
    styles = line_styles(cfg, labels)
    head = headline_label(cfg)

    def save(fig: Any, name: str) -> Path:
        path = out / name
        with atomic.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        return path

    def grid(
        title: str, ylabel: str, signal: Any, name: str, with_ref: Any = None, std: bool = False
    ) -> Path:
        fig, axes = plt.subplots(
            len(delays), 1, figsize=(12, 2.5 * len(delays)), sharex=True, squeeze=False
        )
        for ax, d in zip(axes[:, 0], delays, strict=True):
            drawn_ref = False
            for label in labels:
                arr = by_case.get((label, d))
                if arr is None:
                    continue
                if with_ref is not None and not drawn_ref:
                    ax.plot(arr["t_s"], with_ref(arr), label="reference", **REFERENCE_STYLE)
                    drawn_ref = True
                values = signal(arr)
                text = label + (" (headline)" if label == head else "")
                if std:
                    text += f", std {_error_std(values):.4f} cm"
                ax.plot(arr["t_s"], values, label=text, **styles[label])
            ax.set_title(f"TD = {d:g} ms", fontsize=9)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            _legend_outside(ax)
        axes[-1, 0].set_xlabel("t (s)")
        fig.suptitle(title)
        fig.tight_layout()
        return save(fig, name)

    files = {
        "fig8": grid(
            "Block a, y (paper Fig. 8)",
            "y_a (cm)",
            lambda a: a["blocks_m"][:, 1] * 100,
            "fig8_ya_trajectories.png",
            with_ref=lambda a: a["reference_m"][:, 1] * 100,
        )
    }
    geom = cfg.geometry
    files["fig9"] = grid(
        "Needle tip z (paper Fig. 9)",
        "tip z (cm)",
        lambda a: a["tip_m"][:, 2] * 100,
        "fig9_tip_z.png",
        with_ref=lambda a: geom.forward(a["reference_m"])[:, 2] * 100,
    )
    files["fig10"] = grid(
        "Error of block a, y: reference - block (paper Fig. 10)",
        "y_a error (cm)",
        lambda a: (a["reference_m"][:, 1] - a["blocks_m"][:, 1]) * 100,
        "fig10_ya_error.png",
        std=True,
    )
    runs = authors_dir / AUTHORS_RUNS if authors_dir else None
    if runs is not None and runs.exists():
        files["overlay"] = save(
            _authors_overlay(runs, delays, cases, by_case, styles, head, plt),
            "overlay_authors.png",
        )
    return files


def _authors_overlay(
    runs: Path,
    delays: list[float],
    cases: list[Case],
    by_case: dict,
    styles: dict[str, dict[str, Any]],
    head: str | None,
    plt: Any,
) -> Any:
    """Our y_a under the paper's MPC and PID (and the headline case) next to the authors'
    logged runs."""
    with np.load(runs) as z:
        authors = {k: z[k] for k in z.files}
    wanted = ["mpc-paper", "pid-paper"] + ([head] if head else [])
    shown = [label for label in dict.fromkeys(wanted) if any(c.label == label for c in cases)]
    fig, axes = plt.subplots(
        len(delays), 1, figsize=(12, 2.5 * len(delays)), sharex=True, squeeze=False
    )
    for ax, d in zip(axes[:, 0], delays, strict=True):
        prefix = f"d{d:g}ms__"
        if prefix + "t_s" in authors:
            t = authors[prefix + "t_s"]
            ax.plot(t, authors[prefix + "y1_desired_cm"], label="reference", **REFERENCE_STYLE)
            for col, colour, name in (
                ("y1_mpc_cm", "#0072B2", "MPC"),
                ("y1_pid_cm", "#D55E00", "PID"),
            ):
                ax.plot(
                    t,
                    authors[prefix + col],
                    color=colour,
                    alpha=0.35,
                    lw=3.0,
                    zorder=2,
                    label=f"authors' {name}",
                )
        for label in shown:
            a = by_case.get((label, d))
            if a is not None:
                style = dict(styles[label])
                if label != head:
                    style["lw"] = 1.2
                ax.plot(
                    a["t_s"],
                    a["blocks_m"][:, 1] * 100,
                    label=f"ours: {label}" + (" (headline)" if label == head else ""),
                    **style,
                )
        ax.set_title(f"TD = {d:g} ms", fontsize=9)
        ax.set_ylabel("y_a (cm)")
        ax.grid(alpha=0.3)
        _legend_outside(ax)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle("Our physics runs over the authors' logged runs (block a, y)")
    fig.tight_layout()
    return fig
