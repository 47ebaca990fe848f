"""Figures of an identification run: parameter convergence (paper Fig. 6) and measured vs
simulated output with the error on held-out data (paper Fig. 7).
PNG via matplotlib's Figure (no pyplot state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from needlebot.core.atomic import atomic_path
from needlebot.identification.pipeline import IdentificationResult

#: Figure resolution (dots per inch).
DPI: int = 110
#: File names of the two figures, the same wherever they are written (paper Figs. 6 and 7).
FIGURE_FILES: dict[str, str] = {
    "convergence": "fig6_parameter_convergence.png",
    "validation": "fig7_validation.png",
}
#: Display scales: block positions in mm, errors in µm, b coefficients in mm/rad.
_MM, _UM = 1e3, 1e6
#: Line styles of the parameter curves, so that curves lying on top of each other stay visible:
#: (line style, width, marker); later curves are drawn thinner, over the earlier ones.
_STYLES = (("-", 2.4, None), ("--", 1.8, "o"), ("-.", 1.4, "s"), (":", 1.2, "^"), ("-", 0.9, "v"))


def _legend_outside(ax: Axes) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def _save(fig: Figure, path: str | Path) -> Path:
    target = Path(path)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=DPI)
    return target


def _curve(ax: Axes, t: np.ndarray, y: np.ndarray, i: int, label: str, ls_value: float) -> None:
    """One estimate over time in style ``i``, with its least-squares value dotted."""
    style, width, marker = _STYLES[i % len(_STYLES)]
    every = max(1, len(t) // 8)
    (line,) = ax.plot(
        t,
        y,
        ls=style,
        lw=width,
        marker=marker,
        markevery=(every // 2 + i * every // 8, every),
        ms=4,
        label=label,
        zorder=2 + i,
    )
    ax.axhline(ls_value, color=line.get_color(), ls=(0, (1, 2)), lw=0.8, alpha=0.8, zorder=1)


def plot_convergence(result: IdentificationResult, path: str | Path) -> Path:
    """Kalman-filter parameter estimates over the estimation data, per axis (paper Fig. 6);
    dotted lines are the batch least-squares values; each coefficient has its own line style
    and marker, so that coincident curves stay visible. Returns the PNG path (written
    atomically)."""
    t = result.data.t_s[: result.split]
    fig = Figure(figsize=(12, 2.3 * len(result.axes)))  # no pyplot: the caller's backend stays
    grid = fig.subplots(len(result.axes), 2, sharex=True, squeeze=False)
    for row, ax_id in zip(grid, result.axes, strict=True):
        hist, na = ax_id.kalman.history, ax_id.na
        assert hist is not None, "fit_arx_kalman records the estimate history"
        for i in range(na):
            _curve(row[0], t, hist[:, i], i, f"$a_{i + 1}$", ax_id.least_squares.a[i])
        for j in range(ax_id.nb):
            b_ls = ax_id.least_squares.b[j] * _MM
            _curve(row[1], t, hist[:, na + j] * _MM, j, f"$b_{j}$", b_ls)
        row[0].set_ylabel(f"{ax_id.name}\n$a_i$")
        row[1].set_ylabel("$b_j$ (mm/rad)")
        for a in row:
            a.grid(alpha=0.3)
            _legend_outside(a)
        row[0].set_title(f"{ax_id.name}: na={ax_id.na}, nb={ax_id.nb}, nk={ax_id.nk}", fontsize=9)
    for a in grid[-1]:
        a.set_xlabel("time (s)")
    fig.suptitle("Kalman-filter parameter estimates (dotted: batch least squares)")
    fig.tight_layout()
    return _save(fig, path)


def plot_validation(result: IdentificationResult, path: str | Path) -> Path:
    """Measured block position vs the identified model's free-run simulation on the held-out
    data, and their difference, per axis (paper Fig. 7). Returns the PNG path (written
    atomically)."""
    t = result.data.t_s[result.split :]
    fig = Figure(figsize=(12, 2.3 * len(result.axes)))  # no pyplot: the caller's backend stays
    grid = fig.subplots(len(result.axes), 2, sharex=True, squeeze=False)
    for i, (row, ax_id) in enumerate(zip(grid, result.axes, strict=True)):
        y = result.data.y[result.split :, i]
        y_sim = ax_id.validation.y_sim
        row[0].plot(t, y * _MM, lw=1.2, label="measured (encoder)")
        row[0].plot(t, y_sim * _MM, lw=0.9, ls="--", label="model (simulated)")
        row[0].set_ylabel(f"{ax_id.name} (mm)")
        row[0].set_title(f"{ax_id.name}: fit {ax_id.validation.fit_percent:.2f} %", fontsize=9)
        _legend_outside(row[0])
        row[1].plot(t, (y - y_sim) * _UM, lw=0.8, color="tab:red")
        row[1].axhline(0.0, color="k", lw=0.5)
        row[1].set_ylabel("error (µm)")
        for a in row:
            a.grid(alpha=0.3)
    for a in grid[-1]:
        a.set_xlabel("time (s)")
    fig.suptitle("Held-out validation: measured vs identified model, and the error")
    fig.tight_layout()
    return _save(fig, path)


def save_figures(result: IdentificationResult, folder: str | Path) -> dict[str, Path]:
    """Both figures into ``folder`` under :data:`FIGURE_FILES`; returns {kind: path}."""
    folder = Path(folder)
    return {
        "convergence": plot_convergence(result, folder / FIGURE_FILES["convergence"]),
        "validation": plot_validation(result, folder / FIGURE_FILES["validation"]),
    }
