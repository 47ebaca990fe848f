"""Figures of an identification run: parameter convergence (paper Fig. 6) and measured vs
simulated output with the error on held-out data (paper Fig. 7). PNG via matplotlib's Agg."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from needlebot.atomic import atomic_path  # noqa: E402
from needlebot.identification.pipeline import IdentificationResult  # noqa: E402

#: Figure resolution (dots per inch).
DPI: int = 110
#: File names of the two figures, the same wherever they are written (paper Figs. 6 and 7).
FIGURE_FILES: dict[str, str] = {
    "convergence": "fig6_parameter_convergence.png",
    "validation": "fig7_validation.png",
}
#: Display scales: block positions in mm, errors in um, b coefficients in mm/rad.
_MM, _UM = 1e3, 1e6


def plot_convergence(result: IdentificationResult, path: str | Path) -> Path:
    """Kalman-filter parameter estimates over the estimation data, per axis (paper Fig. 6);
    dashed lines are the batch least-squares values. Returns the PNG path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = result.data.t_s[: result.split]
    fig, grid = plt.subplots(
        len(result.axes), 2, figsize=(11, 2.3 * len(result.axes)), sharex=True, squeeze=False
    )
    for row, ax_id in zip(grid, result.axes, strict=True):
        hist, na = ax_id.kalman.history, ax_id.na
        assert hist is not None  # the Kalman estimate keeps its history
        for i in range(na):
            (line,) = row[0].plot(t, hist[:, i], lw=1.0, label=f"$a_{i + 1}$")
            row[0].axhline(ax_id.least_squares.a[i], color=line.get_color(), ls="--", lw=0.8)
        for j in range(ax_id.nb):
            (line,) = row[1].plot(t, hist[:, na + j] * _MM, lw=1.0, label=f"$b_{j}$")
            row[1].axhline(ax_id.least_squares.b[j] * _MM, color=line.get_color(), ls="--", lw=0.8)
        row[0].set_ylabel(f"{ax_id.name}\n$a_i$")
        row[1].set_ylabel("$b_j$ (mm/rad)")
        for a in row:
            a.grid(alpha=0.3)
            a.legend(loc="upper right", fontsize=7, ncol=3)
        row[0].set_title(f"{ax_id.name}: na={ax_id.na}, nb={ax_id.nb}, nk={ax_id.nk}", fontsize=9)
    for a in grid[-1]:
        a.set_xlabel("time (s)")
    fig.suptitle("Kalman-filter parameter estimates (dashed: batch least squares)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI)
    plt.close(fig)
    return path


def plot_validation(result: IdentificationResult, path: str | Path) -> Path:
    """Measured block position vs the identified model's free-run simulation on the held-out
    data, and their difference, per axis (paper Fig. 7). Returns the PNG path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = result.data.t_s[result.split :]
    fig, grid = plt.subplots(
        len(result.axes), 2, figsize=(11, 2.3 * len(result.axes)), sharex=True, squeeze=False
    )
    for i, (row, ax_id) in enumerate(zip(grid, result.axes, strict=True)):
        y = result.data.y[result.split :, i]
        y_sim = ax_id.validation.y_sim
        row[0].plot(t, y * _MM, lw=1.2, label="measured (encoder)")
        row[0].plot(t, y_sim * _MM, lw=0.9, ls="--", label="model (simulated)")
        row[0].set_ylabel(f"{ax_id.name} (mm)")
        row[0].set_title(f"{ax_id.name}: fit {ax_id.validation.fit_percent:.2f} %", fontsize=9)
        row[0].legend(loc="upper right", fontsize=7)
        row[1].plot(t, (y - y_sim) * _UM, lw=0.8, color="tab:red")
        row[1].axhline(0.0, color="k", lw=0.5)
        row[1].set_ylabel("error (um)")
        for a in row:
            a.grid(alpha=0.3)
    for a in grid[-1]:
        a.set_xlabel("time (s)")
    fig.suptitle("Held-out validation: measured vs identified model, and the error")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI)
    plt.close(fig)
    return path


def save_figures(result: IdentificationResult, folder: str | Path) -> dict[str, Path]:
    """Both figures into ``folder`` under :data:`FIGURE_FILES`; returns {kind: path}."""
    folder = Path(folder)
    return {
        "convergence": plot_convergence(result, folder / FIGURE_FILES["convergence"]),
        "validation": plot_validation(result, folder / FIGURE_FILES["validation"]),
    }
