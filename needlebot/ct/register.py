"""Register a CT volume to the robot: find its markers, match them to the SPEC §8 model by
distances, fit ``robot_to_lps_mm``, report residuals, FRE and the predicted TRE."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from needlebot.core.errors import UserError
from needlebot.ct import rigid
from needlebot.ct.fiducials import FinderParams, find_markers
from needlebot.ct.grid import Volume
from needlebot.ct.markers import MARKER_NAMES, MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM
from needlebot.ct.match import DEFAULT_TOL_MM, match_by_distances
from needlebot.ct.registration import fitzpatrick_tre, fle_from_fre, fre_mm, rigid_fit

#: The default marker finder.
_FINDER = FinderParams()

#: Largest residual (mm) a matched marker may keep after the fit.
MAX_RESIDUAL_MM = 1.0


@dataclass(frozen=True)
class Registration:
    """A fitted registration: ``robot_to_lps_mm`` (4, 4); per matched marker its name, found
    LPS centre (mm) and residual (mm); FRE, estimated FLE and predicted TRE at the workspace
    centre (mm)."""

    robot_to_lps_mm: np.ndarray
    names: tuple[str, ...]
    found_lps_mm: np.ndarray
    residual_mm: np.ndarray
    fre_mm: float
    fle_mm: float
    tre_predicted_mm: float

    def to_lps(self, robot_mm: np.ndarray) -> np.ndarray:
        return rigid.apply(self.robot_to_lps_mm, robot_mm)

    def to_robot(self, lps_mm: np.ndarray) -> np.ndarray:
        return rigid.apply(rigid.invert(self.robot_to_lps_mm), lps_mm)

    def to_json(self) -> dict:
        return {
            "robot_to_lps_mm": self.robot_to_lps_mm.tolist(),
            "fre_mm": self.fre_mm,
            "fle_estimated_mm": self.fle_mm,
            "tre_predicted_mm": self.tre_predicted_mm,
            "tre_point_robot_mm": WORKSPACE_CENTRE_MM.tolist(),
            "fiducials": [
                {"name": n, "lps_mm": p.tolist(), "residual_mm": float(r)}
                for n, p, r in zip(self.names, self.found_lps_mm, self.residual_mm, strict=True)
            ],
        }


def register_points(found_lps_mm: np.ndarray, tol_mm: float = DEFAULT_TOL_MM) -> Registration:
    """Register found marker centres (N, 3) LPS mm to the model (SPEC §8).

    Raises:
        UserError: fewer than 3 markers match, the match is ambiguous, or a matched marker's
            residual exceeds ``MAX_RESIDUAL_MM``.
    """
    found = np.asarray(found_lps_mm, dtype=float).reshape(-1, 3)
    pairs = match_by_distances(found, MARKERS_ROBOT_MM, tol_mm)
    if len(pairs) < 3:
        raise UserError(
            f"only {len(pairs)} of the {len(found)} bright blobs found match the robot's "
            f"fiducials (at least 3 needed, of {len(MARKER_NAMES)})"
        )
    order = sorted(pairs, key=lambda i: pairs[i])
    labels = [pairs[i] for i in order]
    img = found[order]
    model = MARKERS_ROBOT_MM[labels]
    matrix = rigid_fit(model, img)
    residual = np.linalg.norm(rigid.apply(matrix, model) - img, axis=1)
    worst = int(np.argmax(residual))
    if residual[worst] > MAX_RESIDUAL_MM:
        raise UserError(
            f"fiducial {MARKER_NAMES[labels[worst]]} is {residual[worst]:.2f} mm from where the "
            f"others put it (limit {MAX_RESIDUAL_MM:g} mm): the markers are inconsistent"
        )
    fre = fre_mm(residual)
    fle = fle_from_fre(fre, len(labels))
    tre = fitzpatrick_tre(model, WORKSPACE_CENTRE_MM, fle) if len(labels) > 2 else float("nan")
    return Registration(
        matrix, tuple(MARKER_NAMES[i] for i in labels), img, residual, fre, fle, tre
    )


def register_volume(volume: Volume, finder: FinderParams = _FINDER) -> Registration:
    """Find the markers in ``volume`` and register them (see :func:`register_points`)."""
    found = find_markers(volume, finder)
    if len(found) < 3:
        raise UserError(
            f"only {len(found)} marker-sized bright blobs above {finder.threshold_hu:g} HU in the "
            "CT (at least 3 fiducials needed)"
        )
    return register_points(np.array([c.lps_mm for c in found]))
