"""The one module that knows the paper's Table 1: its printed values, which of its rows a case
compares with (``registry.info(name).paper_row``), the authors' reference data, and our Table 1
(the paper's figures are in :mod:`needlebot.experiment.figures`)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from needlebot.controllers import registry
from needlebot.experiment.assemble import case_reference
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import ExperimentConfig
from needlebot.experiment.summary import YA_STD, groups, mean_sd_text, metric_spread
from needlebot.experiment.words import delay_model_text, seed_list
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
        f"{seed_list(cfg.case_seeds)} (sensor noise and link draws).",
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
            "The controller is not told the delay (it learns it from the link's echoes, starting",
            "from its initial guess: the delay column), or the link is a scenario with jitter,",
            "loss or drift (docs/link.md), or the reference is streamed live. The floor is at the",
            "nominal delay, for rows without a lead-in.",
            "",
            "| case | link | delay in the prediction | lead-in (s) | seeds | ours, std (cm) "
            "| max over seeds (cm) | cold-start floor (cm) | tip RMS (mm) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for t in link:
            where = t["scenario"] or f"constant {t['delay_ms']:g} ms"
            told = delay_model_text(cfg.controller(t["controller"]))
            lines.append(
                f"| {t['case']} | {where} | {told} | {t['lead_in_s']:g} | {t['seeds']} "
                f"| {mean_sd_text(t['std_cm'])} | {_f(t['std_cm']['max'])} "
                f"| {_f(t['floor_cm'])} | {mean_sd_text(t['tip_rms_mm'], '.3f')} |"
            )
    return "\n".join(lines) + "\n"
