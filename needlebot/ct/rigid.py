"""4 x 4 rigid transforms (rotation in the upper 3 x 3, translation in mm in the last column)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def apply(matrix: ArrayLike, points: ArrayLike) -> np.ndarray:
    """Map points (3,) or (N, 3) through the 4 x 4 ``matrix``; same shape out."""
    m = np.asarray(matrix, dtype=float)
    p = np.asarray(points, dtype=float)
    return p @ m[:3, :3].T + m[:3, 3]


def invert(matrix: ArrayLike) -> np.ndarray:
    """Inverse of a rigid 4 x 4 transform."""
    m = np.asarray(matrix, dtype=float)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def compose(rotation: ArrayLike, translation_mm: ArrayLike) -> np.ndarray:
    """4 x 4 transform from a (3, 3) rotation and a (3,) translation (mm)."""
    out = np.eye(4)
    out[:3, :3] = np.asarray(rotation, dtype=float)
    out[:3, 3] = np.asarray(translation_mm, dtype=float)
    return out


def rotation_xyz_deg(angles_deg: ArrayLike) -> np.ndarray:
    """(3, 3) rotation R_x(a) R_y(b) R_z(c) for angles (a, b, c) in degrees."""
    a, b, c = np.radians(np.asarray(angles_deg, dtype=float))
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


def discrepancy_mm(a: ArrayLike, b: ArrayLike, points_mm: ArrayLike) -> float:
    """Largest distance (mm) between the images of ``points_mm`` (N, 3) under ``a`` and ``b``."""
    return float(np.max(np.linalg.norm(apply(a, points_mm) - apply(b, points_mm), axis=-1)))
