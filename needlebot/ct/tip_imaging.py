"""CT feedback that is an image: a small CT slab of the needle around its tip, the tip found
from the image with the confirmation scan's finder (:mod:`needlebot.ct.confirm`).

The scanner frame is the robot frame (``robot_to_lps_mm`` the identity): the loop's feedback has
the imaging error only, not the registration's (a fixed offset the planning handles). Voxels
lie on a fixed lattice of the scanner (the slab is cropped from it), so the tip's sub-voxel
position varies from image to image as it would in a real scanner; while the tip stays in the
same slab the tissue is rendered once and only the noise and the needle again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from needlebot.ct.confirm import NeedleParams, find_needle, render_confirmation
from needlebot.ct.grid import Grid
from needlebot.ct.phantom import PhantomParams, Scene, random_scene, render_tissue


@dataclass
class CtTipImaging:
    """Scans the needle in the default phantom; one :meth:`measure` per image."""

    scene: Scene
    needle: NeedleParams
    spacing_mm: np.ndarray  # (3,) pixel, pixel, slice
    seed: int
    phantom: PhantomParams = dataclasses.field(default_factory=PhantomParams)
    images: int = 0
    _tissue: tuple[Grid, np.ndarray] | None = None  # the last slab's tissue (the tip at rest)

    @staticmethod
    def make(
        slab_up_mm: float, slab_margin_mm: float, pixel_mm: float, slice_mm: float, seed: int
    ) -> CtTipImaging:
        """The scanner of ``[loop.imaging]``'s settings (mm); ``seed``: phantom and noise."""
        scene = dataclasses.replace(random_scene(seed), robot_to_lps_mm=np.eye(4))
        needle = NeedleParams(slab_up_mm=slab_up_mm, slab_margin_mm=slab_margin_mm)
        return CtTipImaging(scene, needle, np.array([pixel_mm, pixel_mm, slice_mm]), seed)

    def grid(self, tip_mm: np.ndarray, axis: np.ndarray) -> Grid:
        """The slab: the needle's last ``slab_up_mm`` plus the margin, on the scanner lattice."""
        pts = np.vstack([tip_mm, tip_mm - self.needle.slab_up_mm * axis])
        s = self.spacing_mm
        lo = np.floor((pts.min(axis=0) - self.needle.slab_margin_mm) / s) * s
        hi = np.ceil((pts.max(axis=0) + self.needle.slab_margin_mm) / s) * s
        n = np.round((hi - lo) / s).astype(int) + 1
        return Grid.make(lo, np.eye(3), s, (n[2], n[1], n[0]))

    def measure(self, tip_m: np.ndarray, blocks_m: np.ndarray) -> np.ndarray:
        """The tip (3,) m found in a scan of the needle (true tip ``tip_m`` (3,) m, block b's
        pivot at (``blocks_m[2]``, ``blocks_m[3]``, 0) m)."""
        tip = np.asarray(tip_m, dtype=float) * 1e3
        pivot = np.array([blocks_m[2], blocks_m[3], 0.0]) * 1e3
        axis = (tip - pivot) / np.linalg.norm(tip - pivot)
        grid = self.grid(tip, axis)
        if self._tissue is None or self._tissue[0] != grid:
            tissue = np.zeros(grid.shape, dtype=np.float32)
            render_tissue(tissue, grid, self.scene, self.phantom)
            self._tissue = (grid, tissue)
        volume = render_confirmation(
            self.scene,
            tip,
            axis,
            grid,
            self.phantom,
            self.needle,
            seed=self.seed + self.images,
            tissue_hu=self._tissue[1],
        )
        self.images += 1
        return find_needle(volume, axis).tip_lps_mm * 1e-3
