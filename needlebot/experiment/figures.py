"""The paper's figures 8-10 for our runs and the overlay on the authors' logged runs.

Every listed curve stays visible where curves lie on each other (or on the reference): each
curve carries its own marker, placed at times staggered between the curves, and the curves
closest to the reference are drawn last. The error figure uses a symmetric-log axis so that
errors a hundred times smaller than the largest still show. The plotted seed is named, and the
blocks' travel (the reference's clip) is marked."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.controllers import registry
from needlebot.core import atomic
from needlebot.experiment.paper import AUTHORS_RUNS
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, ExperimentConfig

#: Line colours (Okabe-Ito, colour-blind safe): the headline case's first, then the others'.
HEADLINE_COLOUR = "#009E73"
CASE_COLOURS = ("#0072B2", "#CC79A7", "#D55E00", "#000000", "#E69F00", "#56B4E9")
CASE_DASHES = ("-", "--", "-.", (0, (5, 1, 1, 1, 1, 1)))
CASE_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*")
REFERENCE_STYLE = {"color": "0.78", "lw": 4.0, "zorder": 1, "solid_capstyle": "butt"}
#: Markers per curve: one every MARK_EVERY_S seconds, curve k's shifted by k / (curves) of that.
MARK_EVERY_S = 1.0
#: The error figure's symmetric-log axis is linear within this (cm).
SYMLOG_LINEAR_CM = 0.01


def headline_label(cfg: ExperimentConfig) -> str | None:
    """The case the figures put forward: the first main (not supplementary) controller of the
    experiment that reproduces no row of the paper (``registry.info(name).paper_row`` is None);
    None when every main controller is a paper row."""
    for spec in cfg.controllers:
        if not spec.supplementary and registry.info(spec.registry_name).paper_row is None:
            return spec.label
    return None


def line_styles(cfg: ExperimentConfig, labels: list[str]) -> dict[str, dict[str, Any]]:
    """Matplotlib keywords per case label: the headline solid, a little thicker and in its own
    colour; supplementary cases dotted; the others in distinct colours and dash patterns; every
    case its own marker."""
    head = headline_label(cfg)
    supplementary = {c.label for c in cfg.controllers if c.supplementary}
    styles: dict[str, dict[str, Any]] = {}
    k = 0
    for i, label in enumerate(labels):
        marker = {"marker": CASE_MARKERS[i % len(CASE_MARKERS)], "ms": 5, "mfc": "none"}
        if label == head:
            styles[label] = {"color": HEADLINE_COLOUR, "lw": 1.8, "ls": "-", **marker}
            continue
        colour = CASE_COLOURS[k % len(CASE_COLOURS)]
        dash = ":" if label in supplementary else CASE_DASHES[k % len(CASE_DASHES)]
        styles[label] = {"color": colour, "lw": 1.1, "ls": dash, **marker}
        k += 1
    return styles


def mark_every(t_s: np.ndarray, k: int, n: int) -> list[int]:
    """Sample indices of curve ``k``'s markers (of ``n`` curves): every :data:`MARK_EVERY_S`,
    shifted by ``k / n`` of that, so that curves on top of each other show every marker."""
    t = np.asarray(t_s, float)
    if len(t) < 2:
        return [0] if len(t) else []
    times = np.arange(t[0] + MARK_EVERY_S * (k + 0.5) / max(n, 1), t[-1], MARK_EVERY_S)
    return sorted(set(np.searchsorted(t, times).clip(0, len(t) - 1).tolist()))


def _legend_outside(ax: Any, order: list[str] | None = None) -> None:
    """The panel's legend to the right of its axes (never on the data); entries whose label
    starts with one of ``order`` come in that order (after the others)."""
    handles, texts = ax.get_legend_handles_labels()
    if order:

        def rank(text: str) -> int:
            hits = [i for i, o in enumerate(order) if text == o or text.startswith(o + " ")]
            hits += [i for i, o in enumerate(order) if text.startswith(o + ",")]
            return min(hits) if hits else -1

        pairs = sorted(zip(handles, texts, strict=True), key=lambda p: rank(p[1]))
        handles, texts = [h for h, _ in pairs], [t for _, t in pairs]
    ax.legend(
        handles, texts, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0
    )


def _error_std(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def _travel_lines(ax: Any, clip_cm: float) -> None:
    """Dashed lines at ± the blocks' travel (cm), labelled once."""
    for sign in (1, -1):
        ax.axhline(
            sign * clip_cm,
            color="0.35",
            lw=0.8,
            ls=(0, (2, 2)),
            zorder=0,
            label=f"travel ±{clip_cm:g} cm (reference clipped)" if sign > 0 else None,
        )


def _panel(
    ax: Any,
    curves: list[tuple[str, np.ndarray, np.ndarray]],
    ref_curve: tuple[np.ndarray, np.ndarray] | None,
    error: bool,
    styles: dict[str, dict[str, Any]],
    labels: list[str],
    head: str | None,
) -> None:
    """One delay's panel: the reference (if any), then the curves (label, t (N,), values (N,))
    farthest from the reference first, so that those on it are drawn last, on top."""
    if ref_curve is not None:
        ax.plot(*ref_curve, label="reference", **REFERENCE_STYLE)
    base = ref_curve[1] if ref_curve is not None else 0.0
    order = sorted(curves, key=lambda c: -float(np.max(np.abs(c[2] - base))))
    for rank, (label, t_s, values) in enumerate(order):
        text = label + (" (headline)" if label == head else "")
        if error:
            text += f", std {_error_std(values):.4f} cm"
        ax.plot(
            t_s,
            values,
            label=text,
            markevery=mark_every(t_s, labels.index(label), len(labels)),
            zorder=3 + rank,
            **styles[label],
        )
    if error:
        ax.set_yscale("symlog", linthresh=SYMLOG_LINEAR_CM)
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=0)
    ax.grid(alpha=0.3)


def plotted_series(cfg: ExperimentConfig, arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """What figures 8-10 and the overlay draw of one case, from its logged arrays (``t_s``
    (N,) s, ``reference_m`` and ``blocks_m`` (N, 4) m, ``tip_m`` (N, 3) m): ``t_s``, block a's
    y ``ya_cm`` and its reference ``ya_ref_cm``, the tip's z ``tip_z_cm`` and its reference's
    ``tip_z_ref_cm``, and ``ya_error_cm`` = reference - block, each (N,) in cm: new arrays, so
    the case's logs can be dropped."""
    ref, blocks = arrays["reference_m"], arrays["blocks_m"]
    return {
        "t_s": arrays["t_s"],
        "ya_cm": blocks[:, 1] * 100,
        "ya_ref_cm": ref[:, 1] * 100,
        "tip_z_cm": arrays["tip_m"][:, 2] * 100,
        "tip_z_ref_cm": cfg.geometry.forward(ref)[:, 2] * 100,
        "ya_error_cm": (ref[:, 1] - blocks[:, 1]) * 100,
    }


def paper_figures(
    cfg: ExperimentConfig,
    out: Path,
    cases: list[Case],
    results: list[CaseResult],
    arrays: Iterable[Mapping[str, np.ndarray]],
    authors_dir: Path | None,
) -> dict[str, Path]:
    """Figures 8-10 of the paper for our complete cases (one seed's runs: the first), and the
    overlay on the authors' runs when their data is there. Each file is written atomically.

    ``arrays``: per case, its logged arrays (or anything, say ``{}``, for an incomplete case),
    taken one case at a time (an iterator may load them) and kept only as
    :func:`plotted_series`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.style.context("default"):  # not a style another library set in this process
        return _paper_figures(cfg, out, cases, results, arrays, authors_dir, plt)


def _paper_figures(
    cfg: ExperimentConfig,
    out: Path,
    cases: list[Case],
    results: list[CaseResult],
    arrays: Iterable[Mapping[str, np.ndarray]],
    authors_dir: Path | None,
    plt: Any,
) -> dict[str, Path]:
    delays = sorted({c.delay_ms for c in cases})
    labels = list(dict.fromkeys(c.label for c in cases))
    by_case = {
        (c.label, c.delay_ms): plotted_series(cfg, a)
        for c, r, a in zip(cases, results, arrays, strict=True)
        if r.complete
    }
    seeds = sorted({r.seed for r in results if r.seed is not None})
    seed_text = (
        f"seed {seeds[0]} of the {len(cfg.case_seeds)} seeds" if len(seeds) == 1 else "one run"
    )
    styles = line_styles(cfg, labels)
    head = headline_label(cfg)
    clip_cm = cfg.reference.clip_m * 100

    def save(fig: Any, name: str) -> Path:
        path = out / name
        with atomic.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        return path

    def grid(title: str, ylabel: str, signal: Any, ref: Any = None, error: bool = False) -> Any:
        fig, axes = plt.subplots(
            len(delays), 1, figsize=(12, 2.6 * len(delays)), sharex=True, squeeze=False
        )
        for ax, d in zip(axes[:, 0], delays, strict=True):
            shown = [lbl for lbl in labels if (lbl, d) in by_case]
            curves = [(lbl, by_case[(lbl, d)]["t_s"], signal(by_case[(lbl, d)])) for lbl in shown]
            ref_curve = None
            if ref is not None and shown:
                first = by_case[(shown[0], d)]
                ref_curve = (first["t_s"], ref(first))
            _panel(ax, curves, ref_curve, error, styles, labels, head)
            if not error and ref is not None and ylabel.startswith("y_a"):
                _travel_lines(ax, clip_cm)
            ax.set_title(f"TD = {d:g} ms", fontsize=9)
            ax.set_ylabel(ylabel)
            _legend_outside(ax, labels)
        axes[-1, 0].set_xlabel("t (s)")
        note = f"; symlog axis, linear within ±{SYMLOG_LINEAR_CM:g} cm" if error else ""
        fig.suptitle(
            f"{title}; {seed_text}; every curve marked (markers staggered in time){note}",
            fontsize=10,
        )
        fig.tight_layout()
        return fig

    files = {
        "fig8": save(
            grid(
                "Block a, y (paper Fig. 8)",
                "y_a (cm)",
                lambda a: a["ya_cm"],
                ref=lambda a: a["ya_ref_cm"],
            ),
            "fig8_ya_trajectories.png",
        )
    }
    files["fig9"] = save(
        grid(
            "Needle tip z (paper Fig. 9)",
            "tip z (cm)",
            lambda a: a["tip_z_cm"],
            ref=lambda a: a["tip_z_ref_cm"],
        ),
        "fig9_tip_z.png",
    )
    files["fig10"] = save(
        grid(
            "Error of block a, y: reference - block (paper Fig. 10)",
            "y_a error (cm)",
            lambda a: a["ya_error_cm"],
            error=True,
        ),
        "fig10_ya_error.png",
    )
    runs = authors_dir / AUTHORS_RUNS if authors_dir else None
    if runs is not None and runs.exists():
        fig = authors_overlay(runs, delays, labels, by_case, styles, head, clip_cm, plt)
        files["overlay"] = save(fig, "overlay_authors.png")
    return files


def authors_overlay(
    runs: Path,
    delays: list[float],
    labels: list[str],
    by_case: dict,
    styles: dict[str, dict[str, Any]],
    head: str | None,
    clip_cm: float,
    plt: Any,
) -> Any:
    """Our y_a under the paper's MPC and PID (and the headline case) next to the authors'
    logged runs, the travel marked: our blocks stop at it, the authors' simulated PID did not.
    ``by_case``: (label, delay_ms) -> :func:`plotted_series`."""
    with np.load(runs) as z:
        authors = {k: z[k] for k in z.files}
    wanted = ["mpc-paper", "pid-paper"] + ([head] if head else [])
    shown = [label for label in dict.fromkeys(wanted) if label in labels]
    fig, axes = plt.subplots(
        len(delays), 1, figsize=(12, 2.6 * len(delays) + 0.6), sharex=True, squeeze=False
    )
    for ax, d in zip(axes[:, 0], delays, strict=True):
        prefix = f"d{d:g}ms__"
        if prefix + "t_s" in authors:
            t = authors[prefix + "t_s"]
            ax.plot(t, authors[prefix + "y1_desired_cm"], label="reference", **REFERENCE_STYLE)
            for col, colour, name in (
                ("y1_mpc_cm", "#0072B2", "MPC"),
                ("y1_pid_cm", "#D55E00", "PID (no travel limit)"),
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
        _travel_lines(ax, clip_cm)
        for label in shown:
            a = by_case.get((label, d))
            if a is not None:
                suffix = " (headline)" if label == head else ""
                if label == "pid-paper":
                    suffix += " (stops at the travel)"
                ax.plot(
                    a["t_s"],
                    a["ya_cm"],
                    label=f"ours: {label}{suffix}",
                    markevery=mark_every(a["t_s"], labels.index(label), len(labels)),
                    zorder=5,
                    **styles[label],
                )
        ax.set_title(f"TD = {d:g} ms", fontsize=9)
        ax.set_ylabel("y_a (cm)")
        ax.grid(alpha=0.3)
        _legend_outside(ax)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(
        "Our physics runs over the authors' logged runs (block a, y). Our blocks stop at the "
        f"±{clip_cm:g} cm travel (the plant's end stops), so our PID is clipped there; the "
        "authors' PID ran on a model without travel limits and goes beyond it.",
        fontsize=10,
        wrap=True,
    )
    fig.tight_layout()
    return fig
