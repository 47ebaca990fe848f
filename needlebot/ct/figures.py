"""Slice images of the CT volumes (PNG, headless): the planning CT and the confirmation scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from needlebot.ct.grid import Volume


def _axial_index(volume: Volume, lps_mm: np.ndarray) -> int:
    k = int(round(float(volume.grid.to_index(lps_mm)[2])))
    return min(max(k, 0), volume.grid.shape[0] - 1)


def _extent(volume: Volume) -> list[float]:
    """imshow extent (L, P in mm) of an axial slice of an axial grid."""
    g = volume.grid
    x0, y0 = g.origin_mm[0], g.origin_mm[1]
    sx, sy = g.spacing_mm[0], g.spacing_mm[1]
    return [x0 - sx / 2, x0 + (g.shape[2] - 0.5) * sx, y0 + (g.shape[1] - 0.5) * sy, y0 - sy / 2]


def _save(fig, path: Path) -> None:  # type: ignore[no-untyped-def]
    import matplotlib.pyplot as plt

    from needlebot.core.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def phantom_png(volume: Volume, lesion_lps_mm: np.ndarray, path: Path) -> None:
    """Two panels: the axial slice through the lesion (soft-tissue window) and the maximum
    intensity projection along S (the seven markers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = _axial_index(volume, lesion_lps_mm)
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 2.6), dpi=100)
    axes[0].imshow(volume.hu[k], cmap="gray", vmin=-20, vmax=130, extent=_extent(volume))
    axes[0].plot(lesion_lps_mm[0], lesion_lps_mm[1], "o", mfc="none", color="tab:red", ms=14)
    axes[0].set_title(
        f"axial slice S = {volume.grid.to_lps([0, 0, k])[2]:.1f} mm: phantom, lesion (circled)",
        fontsize=8,
    )
    axes[1].imshow(
        volume.hu.max(axis=0), cmap="gray", vmin=-1000, vmax=3000, extent=_extent(volume)
    )
    axes[1].set_title("maximum intensity along S: the 7 fiducials", fontsize=8)
    for ax in axes:
        ax.set_xlabel("L (mm)", fontsize=7)
        ax.set_ylabel("P (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    _save(fig, path)


def confirm_png(
    volume: Volume, tip_true_lps_mm: np.ndarray, tip_found_lps_mm: np.ndarray, path: Path
) -> None:
    """The confirmation scan's axial slice through the needle's tip and the maximum intensity
    across the slab, with the true tip (simulator) and the tip found in the image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = _axial_index(volume, tip_true_lps_mm)
    fig, axes = plt.subplots(1, 2, figsize=(6.4, 3.0), dpi=100)
    axes[0].imshow(volume.hu[k], cmap="gray", vmin=-200, vmax=1500, extent=_extent(volume))
    axes[0].set_title(f"axial slice S = {volume.grid.to_lps([0, 0, k])[2]:.1f} mm", fontsize=8)
    axes[1].imshow(volume.hu.max(axis=0), cmap="gray", vmin=-200, vmax=3071, extent=_extent(volume))
    axes[1].set_title("maximum intensity across the slab", fontsize=8)
    for ax in axes:
        ax.plot(
            tip_true_lps_mm[0],
            tip_true_lps_mm[1],
            "o",
            mfc="none",
            color="tab:green",
            ms=9,
            label="true tip",
        )
        ax.plot(
            tip_found_lps_mm[0], tip_found_lps_mm[1], "x", color="tab:red", ms=7, label="found tip"
        )
        ax.set_xlabel("L (mm)", fontsize=7)
        ax.set_ylabel("P (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[0].legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    _save(fig, path)
