"""Fiducial markers found in a CT volume: threshold, connected components, and each marker's
intensity-weighted centroid to sub-voxel precision.

A candidate is a connected set of voxels above ``threshold_hu`` whose volume is that of a
marker (within ``volume_range``) and that does not touch the volume's edge. Its centre is the
centroid of (HU - local background) over a box around it wide enough to hold the marker's blurred
edge; the background is the median of the box's outer shell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from needlebot.ct.grid import Volume
from needlebot.ct.markers import MARKER_DIAMETER_MM


@dataclass(frozen=True)
class FinderParams:
    """How markers are found: threshold (HU), accepted volume as a fraction of a marker's,
    extra reach of the centroid box beyond the marker's radius (mm)."""

    threshold_hu: float = 1000.0
    volume_range: tuple[float, float] = (0.3, 3.0)
    box_reach_mm: float = 3.0


@dataclass(frozen=True)
class Candidate:
    """A marker candidate: LPS centre (mm), thresholded volume (mm^3), peak HU."""

    lps_mm: np.ndarray
    volume_mm3: float
    peak_hu: float


def find_markers(volume: Volume, params: FinderParams = FinderParams()) -> list[Candidate]:
    """Marker candidates in ``volume``, in no particular order."""
    grid = volume.grid
    voxel_mm3 = float(np.prod(grid.spacing_mm))
    marker_mm3 = math.pi / 6 * MARKER_DIAMETER_MM**3
    mask = volume.hu > params.threshold_hu
    labels, n = ndimage.label(mask)
    if n == 0:
        return []
    found = []
    shape = np.asarray(volume.hu.shape)
    for index, box in enumerate(ndimage.find_objects(labels), start=1):
        if box is None:
            continue
        lo = np.array([s.start for s in box])
        hi = np.array([s.stop for s in box])
        if np.any(lo == 0) or np.any(hi == shape):
            continue  # cut by the edge of the scan: its centroid would be biased
        size_mm3 = float(np.count_nonzero(labels[box] == index)) * voxel_mm3
        if not params.volume_range[0] <= size_mm3 / marker_mm3 <= params.volume_range[1]:
            continue
        peak = float(volume.hu[box].max())
        centre = _weighted_centre(volume, labels, index, box, params)
        if centre is not None:
            found.append(Candidate(centre, size_mm3, peak))
    return found


def _weighted_centre(
    volume: Volume, labels: np.ndarray, index: int, box: tuple[slice, ...], params: FinderParams
) -> np.ndarray | None:
    """Intensity-weighted centroid (LPS mm) over a box centred on the component's peak region."""
    grid = volume.grid
    sub = volume.hu[box]
    kji = np.argwhere(labels[box] == index)
    w = sub[tuple(kji.T)] - params.threshold_hu
    seed = box_start(box) + (kji * w[:, None]).sum(axis=0) / w.sum()  # k, j, i
    reach = MARKER_DIAMETER_MM / 2 + params.box_reach_mm
    half = np.ceil(reach / np.asarray(grid.spacing_mm)[::-1]).astype(int)
    centre = np.rint(seed).astype(int)
    lo, hi = centre - half, centre + half + 1
    if np.any(lo < 0) or np.any(hi > np.asarray(volume.hu.shape)):
        return None
    win = volume.hu[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]].astype(np.float64)
    shell = np.ones(win.shape, dtype=bool)
    shell[1:-1, 1:-1, 1:-1] = False
    weights = win - np.median(win[shell])
    total = weights.sum()
    if total <= 0:
        return None
    k, j, i = (np.arange(lo[a], hi[a]) for a in range(3))
    ck = (weights.sum(axis=(1, 2)) @ k) / total
    cj = (weights.sum(axis=(0, 2)) @ j) / total
    ci = (weights.sum(axis=(0, 1)) @ i) / total
    return grid.to_lps([ci, cj, ck])


def box_start(box: tuple[slice, ...]) -> np.ndarray:
    return np.array([s.start for s in box], dtype=float)
