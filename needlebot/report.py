"""An experiment's report: results.json / results.csv, table1.md (or step_reach.md), figures.

``results.json`` holds only what the seeds determine (errors, overshoot, settling, solver
fallbacks), so a rerun reproduces it byte for byte; wall-clock figures (controller step times,
run times) go to ``results.csv`` and ``timing.json``.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.experiment import Case, ExperimentConfig
from needlebot.runner import ARRAYS_KEY, atomic_write_json, atomic_write_text

#: Table 1 as printed in the paper (std of the y_a error, cm; its PID-0 entry is a typo for
#: 0.5860, SPEC §6). These are the paper's published numbers, shown next to ours.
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

#: Which of the paper's rows each of our controllers is compared with.
PAPER_ROW_OF: dict[str, str] = {
    "mpc-paper": "MPC",
    "mpc-delay-aware": "MPC",
    "mpc": "MPC",
    "pid-paper": "pid",
    "pid-tuned": "pid",
    "pid": "pid",
    "open-loop": "reality",
}

#: Keys whose values are wall-clock measurements (not reproducible run to run).
_TIMING_WORDS = ("time_us", "wall_time", "solve_time", "_us")

_AXIS_COLS = ("x_a", "y_a", "x_b", "y_b")


def _is_timing(key: str) -> bool:
    return any(w in key for w in _TIMING_WORDS)


def deterministic_row(result: dict) -> dict[str, Any]:
    """A case's result without arrays or wall-clock figures."""
    row = {}
    for k, v in result.items():
        if k == ARRAYS_KEY or _is_timing(k):
            continue
        if k == "controller_stats":
            v = {sk: sv for sk, sv in v.items() if not _is_timing(sk)}
        row[k] = v
    return row


def timing_table(cases: list[Case], results: list[dict]) -> dict[str, Any]:
    """Wall-clock figures per case (for timing.json)."""
    rows = []
    for case, r in zip(cases, results, strict=True):
        rows.append(
            {
                "case": case.key,
                **{k: r.get(k) for k in r if _is_timing(k) and k != ARRAYS_KEY},
                **{
                    f"stats_{k}": v
                    for k, v in (r.get("controller_stats") or {}).items()
                    if _is_timing(k)
                },
            }
        )
    return {"cases": rows}


def find_authors_dir(cfg: ExperimentConfig) -> Path | None:
    """The authors' reference folder if it can be found (cwd, then the repository's parent)."""
    from needlebot import MODELS_DIR

    candidates = [Path(cfg.authors_reference), MODELS_DIR.parent / cfg.authors_reference]
    for c in candidates:
        if (c / "authors-table1.csv").exists():
            return c
    return None


def authors_table(cfg: ExperimentConfig) -> dict[str, float]:
    """The authors' data, recomputed (case -> std of the y_a error, cm), or {} if not found."""
    folder = find_authors_dir(cfg)
    if folder is None:
        return {}
    with open(folder / "authors-table1.csv", newline="") as f:
        return {row["case"]: float(row["data_std_cm"]) for row in csv.DictReader(f)}


def paper_case(label: str, delay_ms: float) -> str | None:
    """The paper's Table 1 column our case compares with, if any."""
    row = PAPER_ROW_OF.get(label)
    if row is None:
        for prefix, name in (("mpc", "MPC"), ("pid", "pid")):
            if label.startswith(prefix):
                row = name
    if row is None:
        return None
    key = f"Y1-{row}-{delay_ms:g}"
    return key if key in PAPER_TABLE1_CM else None


# ------------------------------------------------------------------ writers
def write_report(
    cfg: ExperimentConfig,
    out: Path,
    cases: list[Case],
    results: list[dict],
    identification: dict | None,
    tuned: dict[str, dict],
) -> dict[str, Path]:
    """Write every report file for the experiment; returns {name: path}."""
    files: dict[str, Path] = {}
    rows = [deterministic_row(r) for r in results]
    supplementary = {spec.label for spec in cfg.controllers if spec.supplementary}
    main_rows = [r for r in rows if r["controller"] not in supplementary]
    extra_rows = [r for r in rows if r["controller"] in supplementary]
    atomic_write_json(
        out / "results.json",
        {
            "experiment": cfg.name,
            "description": cfg.description,
            "seed": cfg.seed,
            "units": {
                "ya_error_std_cm": "cm",
                "*_mm": "mm",
                "settle_time_s": "s",
                "overshoot_pct": "%",
            },
            "cases": main_rows,
            "supplementary_cases": extra_rows,
            "tuned_settings": tuned,
            "identification": identification,
        },
    )
    files["results_json"] = out / "results.json"
    files["results_csv"] = _write_csv(out / "results.csv", results)
    if cfg.reference.kind == "paper-sines":
        files["table1"] = _write_table1(cfg, out / "table1.md", rows)
        files.update(_paper_figures(cfg, out, cases, results))
    else:
        files["step_table"] = _write_step_table(out / "step_reach.md", rows)
    return files


def _write_csv(path: Path, results: list[dict]) -> Path:
    cols: list[str] = []
    flat_rows = []
    for r in results:
        flat = {}
        for k, v in r.items():
            if k == ARRAYS_KEY:
                continue
            if isinstance(v, dict):
                for sk, sv in v.items():
                    flat[f"{k}.{sk}"] = sv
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
    atomic_write_text(path, buf.getvalue())
    return path


def _fmt(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    return v


def table1_rows(cfg: ExperimentConfig, rows: list[dict]) -> list[dict[str, Any]]:
    """Our rows with the paper's printed value and the authors' data beside them."""
    authors = authors_table(cfg)
    out = []
    for r in rows:
        std = r.get("ya_error_std_cm")
        key = paper_case(r["controller"], r["delay_ms"])
        paper = PAPER_TABLE1_CM.get(key) if key else None
        data = authors.get(key) if key else None
        out.append(
            {
                "case": f"{r['controller']}-{r['delay_ms']:g}",
                "std_cm": std,
                "var_cm2": None if std is None else std**2,
                "tip_rms_mm": r.get("tip_rms_mm"),
                "paper_case": key,
                "paper_cm": paper,
                "authors_data_cm": data,
                "ratio_to_paper": None if (std is None or not paper) else std / paper,
                "error": r.get("error"),
            }
        )
    return out


def _write_table1(cfg: ExperimentConfig, path: Path, rows: list[dict]) -> Path:
    lines = [
        f"# Table 1 on MuJoCo physics: {cfg.name}",
        "",
        "Std (N-1) of the y_a block error over the run, cm (Table 1's figure; the paper's caption",
        "says variance, cm², which is its square). Paper = the value printed in the paper;",
        "authors' data = recomputed from the authors' logged runs (its PID-0 is 0.5860: the",
        "paper's 0.6860 is a typo). Ratio = ours / paper.",
        "",
        "| case | ours, std (cm) | ours, var (cm²) | tip RMS (mm) | paper case | paper (cm) "
        "| authors' data (cm) | ours / paper |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def f(x, spec=".4f"):
        return "—" if x is None else format(x, spec)

    for t in table1_rows(cfg, rows):
        note = f" (stopped: {t['error']})" if t["error"] else ""
        lines.append(
            f"| {t['case']}{note} | {f(t['std_cm'])} | {f(t['var_cm2'], '.5f')} "
            f"| {f(t['tip_rms_mm'], '.3f')} | {t['paper_case'] or '—'} | {f(t['paper_cm'])} "
            f"| {f(t['authors_data_cm'])} | {f(t['ratio_to_paper'], '.3f')} |"
        )
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def step_summary(rows: list[dict]) -> list[dict[str, Any]]:
    """Per controller and delay, over the tip targets: how many settled, median and max
    settling time (s) of those that did, max overshoot (%) and max static tip error (mm)."""
    groups: dict[tuple[str, float], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["delay_ms"]), []).append(r)
    out = []
    for (label, delay), rs in groups.items():
        settles = [
            r["settle_time_s"]
            for r in rs
            if r.get("settle_time_s") is not None and math.isfinite(r["settle_time_s"])
        ]
        out.append(
            {
                "controller": label,
                "delay_ms": delay,
                "targets": len(rs),
                "settled": len(settles),
                "settle_median_s": float(np.median(settles)) if settles else None,
                "settle_max_s": max(settles) if settles else None,
                "overshoot_max_pct": max(r.get("overshoot_pct", 0.0) for r in rs),
                "static_error_max_mm": max(r.get("static_tip_error_mm", math.inf) for r in rs),
            }
        )
    return out


def _write_step_table(path: Path, rows: list[dict]) -> Path:
    def f(x, spec=".2f"):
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
    for g in step_summary(rows):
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
    for r in rows:
        tgt = ", ".join(f"{v:g}" for v in r.get("target_mm", []))
        settle = r.get("settle_time_s")
        settle_s = "not settled" if settle is None or not math.isfinite(settle) else f"{settle:.2f}"
        lines.append(
            f"| {r['controller']} | {r['delay_ms']:g} | ({tgt}) | {r.get('move_mm', 0):.2f} "
            f"| {settle_s} | {r.get('overshoot_pct', 0):.2f} "
            f"| {r.get('static_tip_error_mm', float('nan')):.4f} |"
        )
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------ figures
def _paper_figures(
    cfg: ExperimentConfig, out: Path, cases: list[Case], results: list[dict]
) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    delays = sorted({c.delay_ms for c in cases})
    labels = list(dict.fromkeys(c.label for c in cases))
    by_case = {(c.label, c.delay_ms): r for c, r in zip(cases, results, strict=True)}
    colours = dict(zip(labels, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    files = {}

    def grid(title: str, ylabel: str, signal, name: str, with_ref=None) -> Path:
        fig, axes = plt.subplots(
            len(delays), 1, figsize=(10, 2.4 * len(delays)), sharex=True, squeeze=False
        )
        for ax, d in zip(axes[:, 0], delays, strict=True):
            drawn_ref = False
            for label in labels:
                r = by_case.get((label, d))
                if r is None:
                    continue
                arr = r[ARRAYS_KEY]
                if with_ref is not None and not drawn_ref:
                    ax.plot(arr["t_s"], with_ref(arr), "k--", lw=1.2, label="reference")
                    drawn_ref = True
                ax.plot(arr["t_s"], signal(arr), lw=1.0, color=colours[label], label=label)
            ax.set_title(f"TD = {d:g} ms", fontsize=9)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7, ncol=3, loc="upper right")
        axes[-1, 0].set_xlabel("t (s)")
        fig.suptitle(title)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path

    files["fig8"] = grid(
        "Block a, y (paper Fig. 8)",
        "y_a (cm)",
        lambda a: a["blocks_m"][:, 1] * 100,
        "fig8_ya_trajectories.png",
        with_ref=lambda a: a["reference_m"][:, 1] * 100,
    )
    geom = cfg.geometry
    files["fig9"] = grid(
        "Needle tip z (paper Fig. 9)",
        "tip z (cm)",
        lambda a: a["tip_m"][:, 2] * 100,
        "fig9_tip_z.png",
        with_ref=lambda a: geom.forward(a["reference_m"])[:, 2] * 100,
    )
    files["fig10"] = grid(
        "Error of block a, y (paper Fig. 10)",
        "y_a error (cm)",
        lambda a: (a["reference_m"][:, 1] - a["blocks_m"][:, 1]) * 100,
        "fig10_ya_error.png",
    )
    overlay = _authors_overlay(cfg, out, delays, by_case, plt)
    if overlay is not None:
        files["overlay"] = overlay
    return files


def _authors_overlay(cfg, out: Path, delays, by_case, plt) -> Path | None:
    """Our y_a under the paper's MPC and PID next to the authors' logged runs."""

    folder = find_authors_dir(cfg)
    runs = folder / "authors-mpc-pid-runs.npz" if folder else None
    if runs is None or not runs.exists():
        return None
    with np.load(runs) as z:
        authors = {k: z[k] for k in z.files}
    fig, axes = plt.subplots(
        len(delays), 1, figsize=(10, 2.4 * len(delays)), sharex=True, squeeze=False
    )
    for ax, d in zip(axes[:, 0], delays, strict=True):
        prefix = f"d{d:g}ms__"
        if prefix + "t_s" in authors:
            t = authors[prefix + "t_s"]
            ax.plot(t, authors[prefix + "y1_desired_cm"], "k--", lw=1.0, label="reference")
            ax.plot(
                t,
                authors[prefix + "y1_mpc_cm"],
                color="tab:blue",
                alpha=0.5,
                lw=2.5,
                label="authors' MPC",
            )
            ax.plot(
                t,
                authors[prefix + "y1_pid_cm"],
                color="tab:red",
                alpha=0.5,
                lw=2.5,
                label="authors' PID",
            )
        for label, colour in (
            ("mpc-paper", "navy"),
            ("pid-paper", "darkred"),
            ("mpc-delay-aware", "green"),
        ):
            r = by_case.get((label, d))
            if r is not None:
                a = r[ARRAYS_KEY]
                ax.plot(
                    a["t_s"],
                    a["blocks_m"][:, 1] * 100,
                    color=colour,
                    lw=0.9,
                    label=f"ours: {label}",
                )
        ax.set_title(f"TD = {d:g} ms", fontsize=9)
        ax.set_ylabel("y_a (cm)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle("Our physics runs over the authors' logged runs (block a, y)")
    fig.tight_layout()
    path = out / "overlay_authors.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
