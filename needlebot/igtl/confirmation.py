"""The confirmation scan as an OpenIGTLink IMAGE: after a move, the CT of the needle where it
physically is in the phantom (``needlebot.ct``'s confirmation scan, from the scene's truth), in
LPS with its ijk-to-world matrix, so that 3D Slicer shows the needle in the scan.

The truth (``truth.json`` of ``needlebot ct phantom``) is the simulator's: the robot's real
placement, which the calibration only estimates. The scan therefore shows where the needle went,
registration error included.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from types import ModuleType

import numpy as np
from pyigtl import ImageMessage

from needlebot.core.errors import UserError

#: Voxel spacing of the confirmation scan (mm): i, j, k.
DEFAULT_SPACING_MM = (0.5, 0.5, 1.0)


def _ct(name: str) -> ModuleType:
    try:  # by name: needlebot.ct is another stage, absent from some installations
        return importlib.import_module(f"needlebot.ct.{name}")
    except ImportError:
        raise UserError(
            "a confirmation scan needs needlebot.ct (CT targeting), not in this installation"
        ) from None


def ijk_to_lps(grid: object) -> np.ndarray:
    """The (4, 4) voxel-index-to-LPS (mm) matrix of a ``needlebot.ct`` grid."""
    m = np.eye(4)
    m[:3, :3] = grid.axes  # type: ignore[attr-defined]
    m[:3, 3] = grid.origin_mm  # type: ignore[attr-defined]
    return m


class ConfirmationScan:
    """Renders the confirmation IMAGE for a needle pose, from the scene truth at ``truth_path``."""

    def __init__(
        self,
        truth_path: Path,
        spacing_mm: tuple[float, float, float] = DEFAULT_SPACING_MM,
        seed: int = 0,
    ) -> None:
        phantom = _ct("phantom")
        self._confirm = _ct("confirm")
        try:
            truth = json.loads(Path(truth_path).read_text())
        except OSError as exc:
            raise UserError(f"--truth {truth_path}: cannot read it: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise UserError(f"--truth {truth_path}: not JSON ({exc.msg})") from None
        self.scene, self.params = phantom.scene_from_truth(truth)
        self.spacing_mm, self.seed = spacing_mm, seed

    def message(self, blocks_m: np.ndarray, tip_m: np.ndarray) -> ImageMessage:
        """IMAGE ``CONFIRMATION`` of the needle with its tip at ``tip_m`` (3,) and block b's
        pivot at ``blocks_m[2:4]`` (robot frame, m): HU as int16, LPS."""
        c = self._confirm
        pivot_b = np.array([blocks_m[2], blocks_m[3], 0.0])
        tip, axis = c.needle_pose_lps(self.scene, np.asarray(tip_m, dtype=float), pivot_b)
        grid = c.confirmation_grid(tip, axis, self.spacing_mm)
        volume = c.render_confirmation(self.scene, tip, axis, grid, self.params, seed=self.seed)
        hu = np.rint(np.clip(volume.hu, -32768, 32767)).astype(np.int16)
        return ImageMessage(
            hu,
            ijk_to_world_matrix=ijk_to_lps(grid),
            world_coordinate_system="lps",
            device_name="CONFIRMATION",
        )
