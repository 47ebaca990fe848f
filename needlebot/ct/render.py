"""Rendering primitives of the synthetic CT: objects added to a volume in HU.

A CT voxel's value is the object's attenuation blurred by the scanner's point-spread function
(a Gaussian, ``psf_sigma_mm``) and averaged over the voxel (the slice profile is the voxel's
extent along w). Balls are rendered from the closed form of a ball convolved with a Gaussian,
averaged over sub-samples of each voxel, so a marker's intensity centroid is its centre to well
under a micrometre; larger objects get a partial-volume edge one voxel wide.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.special import erf

from needlebot.ct.grid import Grid

#: Sub-sample step within a voxel (mm) for the voxel average.
_SUBSAMPLE_MM = 0.2


def blurred_ball(rho_mm: np.ndarray, radius_mm: float, sigma_mm: float) -> np.ndarray:
    """Fraction (0-1) of a ball of ``radius_mm`` seen at distance ``rho_mm`` from its centre
    after a 3-D Gaussian blur of ``sigma_mm``; a sharp ball when ``sigma_mm`` is 0."""
    rho = np.asarray(rho_mm, dtype=float)
    if sigma_mm <= 0:
        return (rho <= radius_mm).astype(float)
    rho = np.maximum(rho, 1e-4 * sigma_mm)
    s2 = math.sqrt(2.0) * sigma_mm
    a, b = (radius_mm - rho) / s2, (radius_mm + rho) / s2
    tail = sigma_mm / (rho * math.sqrt(2.0 * math.pi)) * (np.exp(-(b**2)) - np.exp(-(a**2)))
    return 0.5 * (erf(a) + erf(b)) + tail


def _subsample_offsets(grid: Grid) -> np.ndarray:
    """(M, 3) offsets (voxel units, i j k) of the sub-samples that average one voxel."""
    per_axis = []
    for s in grid.spacing_mm:
        n = max(1, math.ceil(s / _SUBSAMPLE_MM))
        per_axis.append((np.arange(n) + 0.5) / n - 0.5)
    mesh = np.meshgrid(*per_axis, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def local_box(grid: Grid, centre_mm: np.ndarray, reach_mm: float) -> tuple[slice, ...] | None:
    """Slices [k, j, i] of the voxels within ``reach_mm`` of ``centre_mm`` (LPS) along each
    axis, or None when the box misses the grid."""
    c = grid.to_index(centre_mm)
    half = reach_mm / np.asarray(grid.spacing_mm)
    lo = np.maximum(np.floor(c - half).astype(int), 0)
    hi = np.minimum(np.ceil(c + half).astype(int) + 1, np.asarray(grid.shape)[::-1])
    if np.any(hi <= lo):
        return None
    return (slice(lo[2], hi[2]), slice(lo[1], hi[1]), slice(lo[0], hi[0]))


def box_index_points(box: tuple[slice, ...]) -> np.ndarray:
    """(n_k, n_j, n_i, 3) voxel indices (i, j, k) of a box of slices [k, j, i]."""
    kk, jj, ii = np.meshgrid(
        np.arange(box[0].start, box[0].stop),
        np.arange(box[1].start, box[1].stop),
        np.arange(box[2].start, box[2].stop),
        indexing="ij",
    )
    return np.stack([ii, jj, kk], axis=-1).astype(float)


def add_ball(
    hu: np.ndarray,
    grid: Grid,
    centre_mm: np.ndarray,
    radius_mm: float,
    contrast_hu: float,
    psf_sigma_mm: float,
) -> None:
    """Add a ball (LPS centre, radius in mm) of ``contrast_hu`` above its surroundings to ``hu``
    (in place), blurred by the PSF and averaged over each voxel."""
    box = local_box(grid, centre_mm, radius_mm + 5.0 * psf_sigma_mm + max(grid.spacing_mm))
    if box is None:
        return
    idx = box_index_points(box)
    offsets = _subsample_offsets(grid)
    frac = np.zeros(idx.shape[:3])
    for off in offsets:
        rho = np.linalg.norm(grid.to_lps(idx + off) - centre_mm, axis=-1)
        frac += blurred_ball(rho, radius_mm, psf_sigma_mm)
    hu[box] += (contrast_hu / len(offsets)) * frac.astype(hu.dtype)


def add_rod(
    hu: np.ndarray,
    grid: Grid,
    tip_mm: np.ndarray,
    axis: np.ndarray,
    length_mm: float,
    radius_mm: float,
    contrast_hu: float,
    blur_sigma_mm: float,
) -> None:
    """Add a straight rod (a needle) from ``tip_mm`` (LPS) along the unit ``axis`` for
    ``length_mm``, of ``radius_mm``, averaged over each voxel and blurred by ``blur_sigma_mm``
    (the metal's blooming), to the whole of ``hu``."""
    idx = box_index_points(
        (slice(0, grid.shape[0]), slice(0, grid.shape[1]), slice(0, grid.shape[2]))
    )
    rel = grid.to_lps(idx) - tip_mm
    s = rel @ axis
    r = np.linalg.norm(rel - s[..., None] * axis, axis=-1)
    half_diagonal = 0.5 * float(np.linalg.norm(grid.spacing_mm))
    near = (
        (r <= radius_mm + half_diagonal) & (s >= -half_diagonal) & (s <= length_mm + half_diagonal)
    )
    inner = (r < radius_mm - half_diagonal) & (s > half_diagonal) & (s < length_mm - half_diagonal)
    frac = inner.astype(float)
    edge = near & ~inner
    pts = idx[edge]
    hits = np.zeros(len(pts))
    offsets = _subsample_offsets(grid)
    for off in offsets:
        rel_e = grid.to_lps(pts + off) - tip_mm
        se = rel_e @ axis
        re = np.linalg.norm(rel_e - se[:, None] * axis, axis=-1)
        hits += (re <= radius_mm) & (se >= 0.0) & (se <= length_mm)
    frac[edge] = hits / len(offsets)
    sigma_vox = [blur_sigma_mm / s for s in grid.spacing_mm[::-1]]
    hu += (contrast_hu * ndimage.gaussian_filter(frac, sigma_vox, mode="constant")).astype(hu.dtype)


def noise_volume(
    shape: tuple[int, int, int], level_hu: float, sigma_hu: float, rng: np.random.Generator
) -> np.ndarray:
    """A float32 volume of ``level_hu`` plus white Gaussian noise of ``sigma_hu`` (one pass:
    the noise array is the volume)."""
    if sigma_hu <= 0:
        return np.full(shape, level_hu, dtype=np.float32)
    hu = rng.standard_normal(shape, dtype=np.float32)
    hu *= np.float32(sigma_hu)
    hu += np.float32(level_hu)
    return hu
