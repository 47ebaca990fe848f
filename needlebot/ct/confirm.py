"""The confirmation scan: a CT slab of the needle in its final physical pose in the phantom,
and the needle's tip and axis found from that image.

The needle is a steel rod (18 G) rendered with partial volume, blurred wider than tissue (the
metal's blooming), ringed by dark/bright streaks and saturated at the scanner's top value
(3071 HU). The finder thresholds the metal, fits the axis (weighted principal axis of the shaft)
and places the tip where the shaft's mass runs out: the metal's mass beyond a point well up the
shaft, divided by the shaft's mass per millimetre, which blur does not change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from needlebot.core.errors import RunError
from needlebot.ct import render, rigid
from needlebot.ct.grid import Grid, Volume, axial_grid
from needlebot.ct.phantom import PhantomParams, Scene, render_tissue

#: The default phantom (the scene the needle is scanned in).
_PHANTOM = PhantomParams()

#: Highest value the scanner stores (HU): steel saturates.
SATURATION_HU = 3071.0


@dataclass(frozen=True)
class NeedleParams:
    """The needle as the scanner sees it (mm, HU)."""

    radius_mm: float = 0.635  # 18 G
    contrast_hu: float = 12000.0  # steel above tissue, before blur and saturation
    blooming_sigma_mm: float = 0.5  # extra blur of the metal, on top of the PSF
    streak_hu: float = 150.0  # amplitude of the dark/bright ringing around the metal
    streak_wavelength_mm: float = 3.0
    streak_decay_mm: float = 4.0
    shaft_mm: float = 120.0  # rendered length above the tip (leaves the slab)
    slab_up_mm: float = 40.0  # the slab covers the needle this far up from the tip
    slab_margin_mm: float = 12.0


def confirmation_grid(
    tip_lps_mm: np.ndarray,
    axis_lps: np.ndarray,
    spacing_mm: ArrayLike,
    needle: NeedleParams = NeedleParams(),
) -> Grid:
    """Axial slab around the needle's last ``slab_up_mm`` (tip at the centre of its depth)."""
    top = tip_lps_mm - needle.slab_up_mm * axis_lps
    pts = np.vstack([tip_lps_mm, top])
    m = needle.slab_margin_mm
    return axial_grid(pts.min(axis=0) - m, pts.max(axis=0) + m, spacing_mm)


def render_confirmation(
    scene: Scene,
    tip_lps_mm: np.ndarray,
    axis_lps: np.ndarray,
    grid: Grid,
    params: PhantomParams = _PHANTOM,
    needle: NeedleParams = NeedleParams(),
    seed: int = 0,
    tissue_hu: np.ndarray | None = None,
) -> Volume:
    """The confirmation CT on ``grid``: tissue, lesion and the needle whose tip is at
    ``tip_lps_mm`` and whose unit ``axis_lps`` points from the hub to the tip. ``tissue_hu``:
    the tissue and lesion above air on ``grid`` (:func:`render_tissue` on zeros), when the
    caller has it already."""
    axis = np.asarray(axis_lps, dtype=float) / np.linalg.norm(axis_lps)
    hu = render.noise_volume(
        grid.shape, params.air_hu, params.noise_hu, np.random.default_rng([seed, 2])
    )
    if tissue_hu is None:
        render_tissue(hu, grid, scene, params)
    else:
        hu += tissue_hu
    blur = float(np.hypot(params.psf_sigma_mm, needle.blooming_sigma_mm))
    render.add_rod(
        hu, grid, tip_lps_mm, -axis, needle.shaft_mm, needle.radius_mm, needle.contrast_hu, blur
    )
    if needle.streak_hu > 0:
        _add_streaks(hu, grid, tip_lps_mm, -axis, needle)
    np.minimum(hu, SATURATION_HU, out=hu)
    return Volume(hu, grid)


def _add_streaks(
    hu: np.ndarray, grid: Grid, start: np.ndarray, up: np.ndarray, needle: NeedleParams
) -> None:
    idx = render.box_index_points(
        (slice(0, grid.shape[0]), slice(0, grid.shape[1]), slice(0, grid.shape[2]))
    )
    rel = grid.to_lps(idx) - start
    s = np.clip(rel @ up, 0.0, needle.shaft_mm)
    d = np.linalg.norm(rel - s[..., None] * up, axis=-1)
    ring = np.cos(2 * np.pi * d / needle.streak_wavelength_mm) * np.exp(-d / needle.streak_decay_mm)
    hu += (needle.streak_hu * ring * (d > 2 * needle.radius_mm)).astype(hu.dtype)


@dataclass(frozen=True)
class NeedleFound:
    """The needle in an image: tip (LPS mm) and unit axis pointing towards the tip."""

    tip_lps_mm: np.ndarray
    axis_lps: np.ndarray


def find_needle(
    volume: Volume, toward_lps: np.ndarray, threshold_hu: float = 400.0, radius_mm: float = 1.8
) -> NeedleFound:
    """The needle's tip and axis in a confirmation scan; ``toward_lps`` is roughly the way the
    needle was inserted (the planned axis), which tells the tip from the hub.

    Raises:
        RunError: no metal above ``threshold_hu`` in the scan.
    """
    grid = volume.grid
    kji = np.argwhere(volume.hu > threshold_hu)
    if len(kji) < 3:
        raise RunError(f"confirmation scan: no metal above {threshold_hu:g} HU")
    pts = grid.to_lps(kji[:, ::-1].astype(float))
    w = volume.hu[tuple(kji.T)].astype(float) - threshold_hu
    centre = (pts * w[:, None]).sum(axis=0) / w.sum()
    _, _, vt = np.linalg.svd((pts - centre) * np.sqrt(w)[:, None], full_matrices=False)
    axis = vt[0] if vt[0] @ toward_lps >= 0 else -vt[0]
    s = (pts - centre) @ axis
    rough_tip = float(s.max())
    pts_all = grid.to_lps(render.box_index_points(_whole(grid)))
    hu = volume.hu.astype(float)
    for reach in (4.0, 2.5, radius_mm):
        axis, centre = _refit_axis(pts_all, hu, centre, axis, rough_tip, reach)
    rel = pts_all - centre
    sa = rel @ axis
    r = np.linalg.norm(rel - sa[..., None] * axis, axis=-1)
    tip_s = rough_tip - (centre - centre) @ axis
    mass = (hu - _background_along(sa, r, hu, radius_mm)) * float(np.prod(grid.spacing_mm))
    inside = r < radius_mm
    ref = tip_s - 5.0
    window = _hann(sa[inside], ref - 8.0, ref - 1.0)
    per_mm = float((mass[inside] * window).sum() / (0.5 * 7.0))
    beyond = float((mass[inside] * _smooth_step(sa[inside], ref, 1.0)).sum())
    return NeedleFound(centre + (ref + beyond / per_mm) * axis, axis)


def _whole(grid: Grid) -> tuple[slice, ...]:
    return (slice(0, grid.shape[0]), slice(0, grid.shape[1]), slice(0, grid.shape[2]))


def _refit_axis(
    pts: np.ndarray,
    hu: np.ndarray,
    centre: np.ndarray,
    axis: np.ndarray,
    tip_s: float,
    radius_mm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted principal axis of the bright voxels of the shaft near the tip; the centre moved
    along the axis so that ``tip_s`` keeps its meaning."""
    rel = pts - centre
    sa = rel @ axis
    r = np.linalg.norm(rel - sa[..., None] * axis, axis=-1)
    shaft = (r < radius_mm) & (sa > tip_s - 25.0) & (sa < tip_s - 3.0)
    w = np.clip(
        hu[shaft]
        - np.median(
            hu[(r > radius_mm + 1) & (r < radius_mm + 4) & (sa > tip_s - 25.0) & (sa < tip_s)]
        ),
        0,
        None,
    )
    p = pts[shaft]
    c = (p * w[:, None]).sum(axis=0) / w.sum()
    _, _, vt = np.linalg.svd((p - c) * np.sqrt(w)[:, None], full_matrices=False)
    new_axis = vt[0] if vt[0] @ axis > 0 else -vt[0]
    # keep the origin of s where it was along the needle: c sits at s = (c - centre) . axis
    return new_axis, c - ((c - centre) @ axis) * new_axis


def _background_along(
    sa: np.ndarray, r: np.ndarray, hu: np.ndarray, radius_mm: float
) -> np.ndarray:
    """Background (HU) at each voxel: the mean of an annulus one streak wavelength wide around
    the axis, in 1 mm steps of s, interpolated."""
    ring = (r > radius_mm + 0.5) & (r < radius_mm + 3.5)
    lo, hi = np.floor(sa[ring].min()), np.ceil(sa[ring].max())
    edges = np.arange(lo, hi + 1.0, 1.0)
    which = np.digitize(sa[ring], edges)
    sums = np.bincount(which, weights=hu[ring], minlength=len(edges) + 1)
    counts = np.bincount(which, minlength=len(edges) + 1)
    ok = counts > 0
    mids = np.concatenate([[lo - 0.5], edges + 0.5])[ok]
    return np.interp(sa, mids, sums[ok] / counts[ok])


def _hann(s: np.ndarray, a: float, b: float) -> np.ndarray:
    x = np.clip((s - a) / (b - a), 0.0, 1.0)
    return np.sin(np.pi * x) ** 2


def _smooth_step(s: np.ndarray, at: float, half_width: float) -> np.ndarray:
    x = np.clip((s - at + half_width) / (2 * half_width), 0.0, 1.0)
    return x - np.sin(2 * np.pi * x) / (2 * np.pi)


def needle_pose_lps(
    scene: Scene, tip_robot_m: np.ndarray, pivot_b_robot_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The physical needle's tip (LPS mm) and unit axis (LPS, towards the tip) from its tip and
    block b's pivot in the robot frame (m)."""
    tip = rigid.apply(scene.robot_to_lps_mm, np.asarray(tip_robot_m) * 1e3)
    pivot = rigid.apply(scene.robot_to_lps_mm, np.asarray(pivot_b_robot_m) * 1e3)
    axis = tip - pivot
    return tip, axis / np.linalg.norm(axis)
