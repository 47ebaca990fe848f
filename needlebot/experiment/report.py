"""An experiment's report from its typed case results: results.json / results.csv, table1.md
(or step_reach.md), figures, timing.json.

``results.json`` holds only the deterministic part of each result, so a rerun reproduces it byte
for byte. The report is complete or absent: every file is written atomically, ``results.json``
last, and a report that fails part-way removes what it wrote. A case that stopped early is
listed in results.json with its ``error`` but gets no table row.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core import atomic
from needlebot.experiment.figures import paper_figures
from needlebot.experiment.paper import find_authors_dir, table1_markdown
from needlebot.experiment.result import CaseResult
from needlebot.experiment.robustness import (
    ROBUSTNESS_FIG,
    ROBUSTNESS_MD,
    distribution_figure,
    robustness_markdown,
)
from needlebot.experiment.spec import Case, ExperimentConfig
from needlebot.experiment.summary import summary_rows

RESULTS_JSON = "results.json"
RESULTS_CSV = "results.csv"
TABLE1 = "table1.md"
STEP_TABLE = "step_reach.md"
TIMING_JSON = "timing.json"
#: Every file a report may write (removed at the start of a run so none looks current).
REPORT_FILES = (
    RESULTS_JSON,
    RESULTS_CSV,
    TABLE1,
    STEP_TABLE,
    TIMING_JSON,
    ROBUSTNESS_MD,
    ROBUSTNESS_FIG,
    "fig8_ya_trajectories.png",
    "fig9_tip_z.png",
    "fig10_ya_error.png",
    "overlay_authors.png",
)
#: A case's logged arrays (name -> array), read when a figure needs them.
ArraysOf = Callable[[Case], Mapping[str, np.ndarray]]


def remove_report(out: Path) -> None:
    """Delete every report file of a previous run in ``out``."""
    for name in REPORT_FILES:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()


def write_report(
    cfg: ExperimentConfig,
    out: Path,
    cases: list[Case],
    results: list[CaseResult],
    arrays_of: ArraysOf,
    identification: dict | None,
    tuned: dict[str, dict],
) -> dict[str, Path]:
    """Write every report file for the experiment; returns {name: path}. ``arrays_of(case)``:
    a case's logged arrays, asked for only where a figure draws the case, one case at a time."""
    try:
        return _write(cfg, out, cases, results, arrays_of, identification, tuned)
    except BaseException:
        remove_report(out)
        raise


def _write(
    cfg: ExperimentConfig,
    out: Path,
    cases: list[Case],
    results: list[CaseResult],
    arrays_of: ArraysOf,
    identification: dict | None,
    tuned: dict[str, dict],
) -> dict[str, Path]:
    files: dict[str, Path] = {}
    supplementary = {spec.label for spec in cfg.controllers if spec.supplementary}
    main_rows = [r.deterministic() for r in results if r.controller not in supplementary]
    extra_rows = [r.deterministic() for r in results if r.controller in supplementary]
    files["results_csv"] = _write_csv(out / RESULTS_CSV, results)
    summary = summary_rows(results)
    if cfg.reference.kind == "paper-sines":
        authors_dir = find_authors_dir(cfg)
        files["table1"] = atomic.write_text(
            out / TABLE1, table1_markdown(cfg, results, authors_dir)
        )
        # the paper's figures: the constant-delay runs of the first seed (one curve per case)
        shown = [
            i
            for i, c in enumerate(cases)
            if c.scenario is None and c.seed in (None, cfg.case_seeds[0])
        ]
        if shown:  # a scenario-only study has no constant-delay curves to draw
            files.update(
                paper_figures(
                    cfg,
                    out,
                    [cases[i] for i in shown],
                    [results[i] for i in shown],
                    (arrays_of(cases[i]) if results[i].complete else {} for i in shown),
                    authors_dir,
                )
            )
        if cfg.scenarios or len(cfg.case_seeds) > 1:
            files["robustness"] = atomic.write_text(
                out / ROBUSTNESS_MD, robustness_markdown(cfg, summary)
            )
            files["robustness_figure"] = distribution_figure(cfg, out, results)
    else:
        files["step_table"] = atomic.write_text(out / STEP_TABLE, step_table(results))
    atomic.write_json(
        out / RESULTS_JSON,
        {
            "experiment": cfg.name,
            "description": cfg.description,
            "seed": cfg.seed,
            "seeds": list(cfg.case_seeds),
            "units": {
                "ya_error_std_cm": "cm",
                "*_mm": "mm",
                "settle_time_s": "s",
                "overshoot_pct": "%",
            },
            "summary": summary,
            "cases": main_rows,
            "supplementary_cases": extra_rows,
            "tuned_settings": tuned,
            "identification": identification,
        },
    )
    files["results_json"] = out / RESULTS_JSON
    return files


def timing_table(cases: list[Case], results: list[CaseResult]) -> dict[str, Any]:
    """Wall-clock figures per case (for timing.json)."""
    return {"cases": [{"case": c.key, **r.timing} for c, r in zip(cases, results, strict=True)]}


def _write_csv(path: Path, results: list[CaseResult]) -> Path:
    cols: list[str] = []
    flat_rows = []
    for r in results:
        flat: dict[str, Any] = {}
        for k, v in r.to_record().items():
            if isinstance(v, dict):
                for sk, sv in v.items():
                    flat[sk if k == "timing" else f"{k}.{sk}"] = sv
            elif isinstance(v, list):
                flat[k] = " ".join(f"{x:g}" for x in v)
            else:
                flat[k] = v
        for k in flat:
            if k not in cols:
                cols.append(k)
        flat_rows.append(flat)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for flat in flat_rows:
        writer.writerow({k: _fmt(flat.get(k)) for k in cols})
    return atomic.write_text(path, buf.getvalue())


def _fmt(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    return v


def _finite(x: Any) -> bool:
    return x is not None and math.isfinite(x)


def step_summary(results: list[CaseResult]) -> list[dict[str, Any]]:
    """Per controller and delay, over the tip targets of the complete cases: how many settled,
    median and max settling time (s) of those that did, max overshoot (%) and max static tip
    error (mm)."""
    groups: dict[tuple[str, float], list[CaseResult]] = {}
    for r in results:
        if r.complete:
            groups.setdefault((r.controller, r.delay_ms), []).append(r)
    out = []
    for (label, delay), rs in groups.items():
        settles = [
            r.metrics["settle_time_s"] for r in rs if _finite(r.metrics.get("settle_time_s"))
        ]
        out.append(
            {
                "controller": label,
                "delay_ms": delay,
                "targets": len(rs),
                "settled": len(settles),
                "settle_median_s": float(np.median(settles)) if settles else None,
                "settle_max_s": max(settles) if settles else None,
                "overshoot_max_pct": max(r.metrics["overshoot_pct"] for r in rs),
                "static_error_max_mm": max(r.metrics["static_tip_error_mm"] for r in rs),
            }
        )
    return out


def step_table(results: list[CaseResult]) -> str:
    """The step experiment's table (summary and every complete case) as Markdown."""

    def f(x: Any, spec: str = ".2f") -> str:
        return "—" if x is None else format(x, spec)

    lines = [
        "# Step responses of the needle tip",
        "",
        "Settling: the tip error stays within the experiment's tolerance from then on;",
        "overshoot: along the move, % of the move; static error: tip error at the end.",
        "",
        "## Summary over the targets",
        "",
        "| controller | delay (ms) | settled | settling, median / max (s) | max overshoot (%) "
        "| max static tip error (mm) |",
        "|---|---|---|---|---|---|",
    ]
    for g in step_summary(results):
        lines.append(
            f"| {g['controller']} | {g['delay_ms']:g} | {g['settled']} of {g['targets']} "
            f"| {f(g['settle_median_s'])} / {f(g['settle_max_s'])} "
            f"| {g['overshoot_max_pct']:.1f} | {g['static_error_max_mm']:.4f} |"
        )
    lines += [
        "",
        "## Every case",
        "",
        "| controller | delay (ms) | target (mm) | move (mm) | settling (s) | overshoot (%) "
        "| static tip error (mm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if not r.complete:
            continue
        m = r.metrics
        tgt = ", ".join(f"{v:g}" for v in (r.target_mm or ()))
        settle = m.get("settle_time_s")
        settle_s = f"{settle:.2f}" if _finite(settle) else "not settled"
        lines.append(
            f"| {r.controller} | {r.delay_ms:g} | ({tgt}) | {m['move_mm']:.2f} "
            f"| {settle_s} | {m['overshoot_pct']:.2f} | {m['static_tip_error_mm']:.4f} |"
        )
    return "\n".join(lines) + "\n"
