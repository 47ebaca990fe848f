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
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from needlebot.ct.grid import Volume
from needlebot.ct.markers import MARKER_DIAMETER_MM

#: Above this many bright voxels they are labelled in the volume instead of clustered as points.
_MAX_POINT_CLUSTERING = 200_000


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
    found = []
    shape = np.asarray(volume.hu.shape)
    for kji in bright_clusters(volume.hu, params.threshold_hu):
        lo, hi = kji.min(axis=0), kji.max(axis=0) + 1
        if np.any(lo == 0) or np.any(hi == shape):
            continue  # cut by the edge of the scan: its centroid would be biased
        size_mm3 = len(kji) * voxel_mm3
        if not params.volume_range[0] <= size_mm3 / marker_mm3 <= params.volume_range[1]:
            continue
        peak = float(volume.hu[tuple(kji.T)].max())
        centre = _weighted_centre(volume, kji, params)
        if centre is not None:
            found.append(Candidate(centre, size_mm3, peak))
    return found


def bright_clusters(hu: np.ndarray, threshold_hu: float) -> list[np.ndarray]:
    """The 26-connected clusters of voxels above ``threshold_hu``, each as (M, 3) indices
    (k, j, i). The bright voxels are few, so they are clustered as points, not labelled in the
    whole volume."""
    mask = hu > threshold_hu
    flat = np.flatnonzero(mask)
    if flat.size == 0:
        return []
    if flat.size > _MAX_POINT_CLUSTERING:
        labels, n = ndimage.label(mask, structure=np.ones((3, 3, 3)))
        return [
            np.argwhere(labels[box] == i + 1) + [s.start for s in box]
            for i, box in enumerate(ndimage.find_objects(labels))
            if box is not None
        ]
    kji = np.column_stack(np.unravel_index(flat, hu.shape))
    pairs = cKDTree(kji).query_pairs(r=1.75, output_type="ndarray")  # sqrt(3): 26 neighbours
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(kji),) * 2)
    n, which = connected_components(graph, directed=False)
    order = np.argsort(which, kind="stable")
    splits = np.cumsum(np.bincount(which, minlength=n))[:-1]
    return np.split(kji[order], splits)


def _weighted_centre(volume: Volume, kji: np.ndarray, params: FinderParams) -> np.ndarray | None:
    """Intensity-weighted centroid (LPS mm) over a box centred on a cluster of bright voxels
    (k, j, i), or None when the box leaves the volume."""
    grid = volume.grid
    w = volume.hu[tuple(kji.T)].astype(float) - params.threshold_hu
    seed = (kji * w[:, None]).sum(axis=0) / w.sum()  # k, j, i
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
