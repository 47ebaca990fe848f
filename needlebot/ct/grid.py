"""A CT volume's voxel grid in patient coordinates (LPS, mm) and the volume itself.

Arrays are indexed ``[k, j, i]`` (slice, row, column), as DICOM stores them and SimpleITK's
``GetArrayFromImage`` returns them. Voxel (i, j, k) has its centre at
``origin + i * s_i * u + j * s_j * v + k * s_k * w`` where ``u, v, w`` are the columns of
``direction`` (u: along a row, DICOM's first orientation triplet; v: down a column; w: from slice
to slice, either sense).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Grid:
    """Voxel grid: ``origin_mm`` (3,) LPS centre of voxel 0, ``direction`` (3, 3) orthonormal
    columns u, v, w, ``spacing_mm`` (3,) along u, v, w, ``shape`` (n_k, n_j, n_i)."""

    origin_mm: tuple[float, float, float]
    direction: tuple[tuple[float, float, float], ...]
    spacing_mm: tuple[float, float, float]
    shape: tuple[int, int, int]

    @staticmethod
    def make(
        origin_mm: ArrayLike, direction: ArrayLike, spacing_mm: ArrayLike, shape: ArrayLike
    ) -> Grid:
        d = np.asarray(direction, dtype=float)
        if d.shape != (3, 3) or not np.allclose(d.T @ d, np.eye(3), atol=1e-6):
            raise ValueError("grid direction must be a 3 x 3 matrix of orthonormal columns")
        s = np.asarray(spacing_mm, dtype=float)
        if s.shape != (3,) or not np.all(s > 0):
            raise ValueError(f"grid spacing must be 3 positive lengths (mm), got {s}")
        o = [float(x) for x in np.asarray(origin_mm, dtype=float)]
        n = [int(x) for x in np.asarray(shape)]
        rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in d)
        return Grid(
            (o[0], o[1], o[2]), rows, (float(s[0]), float(s[1]), float(s[2])), (n[0], n[1], n[2])
        )

    @property
    def axes(self) -> np.ndarray:
        """(3, 3) matrix whose columns are the voxel steps along i, j, k (mm, LPS)."""
        return np.asarray(self.direction) * np.asarray(self.spacing_mm)

    def to_lps(self, ijk: ArrayLike) -> np.ndarray:
        """Continuous voxel indices (i, j, k) (..., 3) -> LPS points (mm) (..., 3)."""
        return np.asarray(ijk, dtype=float) @ self.axes.T + np.asarray(self.origin_mm)

    def to_index(self, lps_mm: ArrayLike) -> np.ndarray:
        """LPS points (mm) (..., 3) -> continuous voxel indices (i, j, k) (..., 3)."""
        rel = np.asarray(lps_mm, dtype=float) - np.asarray(self.origin_mm)
        return (rel @ np.asarray(self.direction)) / np.asarray(self.spacing_mm)


def axial_grid(lo_mm: ArrayLike, hi_mm: ArrayLike, spacing_mm: ArrayLike) -> Grid:
    """Axial grid (u = L, v = P, w = S) covering the LPS box [lo, hi] (mm) at ``spacing_mm``."""
    lo = np.asarray(lo_mm, dtype=float)
    hi = np.asarray(hi_mm, dtype=float)
    s = np.asarray(spacing_mm, dtype=float)
    n = np.ceil((hi - lo) / s).astype(int) + 1
    return Grid.make(lo, np.eye(3), s, (n[2], n[1], n[0]))


@dataclass(frozen=True)
class Volume:
    """A CT volume: ``hu`` (n_k, n_j, n_i) float32 Hounsfield units on ``grid``."""

    hu: np.ndarray
    grid: Grid

    def __post_init__(self) -> None:
        if self.hu.shape != self.grid.shape:
            raise ValueError(
                f"volume shape {self.hu.shape} differs from its grid's {self.grid.shape}"
            )
