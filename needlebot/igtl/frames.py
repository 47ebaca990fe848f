"""Image and robot frames: the robot-to-RAS calibration (mm), its rigidity check, LPS <-> RAS,
and the needle pose as a 4 x 4 matrix in image coordinates.

The robot frame is the kinematics' world frame (origin at block b's pivot, z up), here in mm. A
calibration ``M`` maps robot mm to RAS mm: ``p_ras = M @ [p_robot, 1]``. DICOM (and ``needlebot
ct register``) use LPS: ``robot_to_ras = diag(-1, -1, 1, 1) @ robot_to_lps``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: LPS <-> RAS (its own inverse).
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])
#: Largest deviation of R^T R from I accepted as rigid: a float32 matrix (as sent) is within
#: 1e-6 of orthonormal; a scaled or sheared one is far beyond.
RIGID_TOL = 1e-4


def rigid_problem(matrix: ArrayLike, tol: float = RIGID_TOL) -> str | None:
    """Why ``matrix`` (4, 4) is not a rigid transform (rotation + translation, mm), or None."""
    m = np.asarray(matrix, dtype=float)
    if m.shape != (4, 4):
        return f"the matrix has shape {m.shape}, not (4, 4)"
    if not np.isfinite(m).all():
        return "the matrix has NaN or inf entries"
    if np.abs(m[3] - [0.0, 0.0, 0.0, 1.0]).max() > tol:
        return f"its last row is {m[3].tolist()}, not [0, 0, 0, 1]"
    r = m[:3, :3]
    dev = float(np.abs(r.T @ r - np.eye(3)).max())
    if dev > tol:
        return f"its rotation is not orthonormal: |R^T R - I| = {dev:.3g} (limit {tol:g})"
    if np.linalg.det(r) < 0:
        return "its rotation is a reflection (det R = -1)"
    return None


def lps_to_ras_matrix(robot_to_lps_mm: ArrayLike) -> np.ndarray:
    """robot-to-RAS (4, 4) from robot-to-LPS (4, 4), both in mm."""
    return LPS_TO_RAS @ np.asarray(robot_to_lps_mm, dtype=float)


def lps_to_ras_point(p_mm: ArrayLike) -> np.ndarray:
    """A point (3,) LPS -> RAS (or RAS -> LPS), mm."""
    p = np.asarray(p_mm, dtype=float)
    return np.array([-p[0], -p[1], p[2]])


def apply(matrix: np.ndarray, p: ArrayLike) -> np.ndarray:
    """``matrix`` (4, 4) applied to the point ``p`` (3,)."""
    return matrix[:3, :3] @ np.asarray(p, dtype=float) + matrix[:3, 3]


def needle_pose(robot_to_ras_mm: np.ndarray, tip_m: ArrayLike, direction: ArrayLike) -> np.ndarray:
    """The needle pose (4, 4) in RAS mm: translation the tip, z axis the needle's direction
    (insertion, from block a towards the tip), x axis the robot's x made orthogonal to it."""
    z = np.asarray(direction, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-9:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = np.asarray(tip_m, dtype=float) * 1e3
    return robot_to_ras_mm @ pose
