"""The scene of a planning CT: the robot placed on a soft-tissue phantom with a lesion in reach,
its fiducial markers in air beside the phantom, and the scan that images them.

The robot is mounted needle-down on a supine patient: robot +z points anterior (LPS -y), robot
+x to the patient's left, robot +y superior, then turned by a small random rotation. The markers
sit where they were built, which is the SPEC §8 table plus a small mounting error
(``mounting_sigma_mm``, per axis): the registration only knows the table.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from needlebot.core.errors import UserError
from needlebot.ct import render, rigid
from needlebot.ct.grid import Grid, Volume, axial_grid
from needlebot.ct.markers import MARKER_DIAMETER_MM, MARKERS_ROBOT_MM

#: The robot's mounting on the patient before the placement's own rotation: robot -> LPS axes.
MOUNT_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: Default CT spacing (mm): in-plane 0.78 x 0.78, slices 1.0.
DEFAULT_SPACING_MM = (0.78, 0.78, 1.0)


@dataclass(frozen=True)
class PhantomParams:
    """What the synthetic scanner and phantom look like (HU, mm)."""

    noise_hu: float = 12.0  # white noise std per voxel
    psf_sigma_mm: float = 0.45  # scanner point-spread function (Gaussian std)
    mounting_sigma_mm: float = 0.1  # as-built marker centre minus the table, std per axis
    air_hu: float = -1000.0
    marker_hu: float = 3000.0
    tissue_hu: float = 40.0
    lesion_hu: float = 90.0  # an enhancing lesion
    lesion_radius_mm: float = 5.0
    tissue_half_width_mm: float = 130.0  # the phantom's half size along robot x and y
    tissue_top_mm: float = -30.0  # skin surface, robot z
    tissue_bottom_mm: float = -160.0  # robot z; the scan is cropped above it
    scan_bottom_mm: float = -90.0  # lowest robot z the planning scan covers
    margin_mm: float = 8.0  # scan margin around the markers
    max_rotation_deg: float = 10.0  # random placement: each angle within +- this
    seed_translation_mm: tuple[float, float, float] = (30.0, 20.0, 40.0)  # random +- per axis

    def __post_init__(self) -> None:
        for name in ("noise_hu", "psf_sigma_mm", "mounting_sigma_mm", "margin_mm"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise UserError(f"phantom {name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Scene:
    """One placement: ``robot_to_lps_mm`` (4, 4), as-built marker centres (7, 3) robot mm, the
    lesion centre (3,) robot mm."""

    robot_to_lps_mm: np.ndarray
    markers_robot_mm: np.ndarray
    lesion_robot_mm: np.ndarray

    @property
    def lesion_lps_mm(self) -> np.ndarray:
        return rigid.apply(self.robot_to_lps_mm, self.lesion_robot_mm)

    def truth(self, params: PhantomParams | None = None) -> dict:
        """The ``truth.json`` of the scene (known only to the simulator), with the phantom's
        parameters when given."""
        out = {
            "robot_to_lps_mm": self.robot_to_lps_mm.tolist(),
            "lesion_lps_mm": self.lesion_lps_mm.tolist(),
            "lesion_robot_mm": self.lesion_robot_mm.tolist(),
            "markers_lps_mm": rigid.apply(self.robot_to_lps_mm, self.markers_robot_mm).tolist(),
        }
        if params is not None:
            out["phantom"] = dataclasses.asdict(params)
        return out


def scene_from_truth(truth: dict) -> tuple[Scene, PhantomParams]:
    """The scene and phantom of a ``truth.json`` object.

    Raises:
        UserError: a key is missing or has the wrong shape.
    """
    try:
        matrix = np.asarray(truth["robot_to_lps_mm"], dtype=float)
        markers_lps = np.asarray(truth["markers_lps_mm"], dtype=float)
        lesion = np.asarray(truth["lesion_robot_mm"], dtype=float)
        fields = {f.name for f in dataclasses.fields(PhantomParams)}
        raw = {k: v for k, v in truth.get("phantom", {}).items() if k in fields}
        if "seed_translation_mm" in raw:
            raw["seed_translation_mm"] = tuple(raw["seed_translation_mm"])
        params = PhantomParams(**raw)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"truth file: missing or malformed {exc}") from None
    if matrix.shape != (4, 4) or markers_lps.shape != (7, 3) or lesion.shape != (3,):
        raise UserError("truth file: robot_to_lps_mm must be 4 x 4, markers_lps_mm 7 x 3")
    inv = rigid.invert(matrix)
    return Scene(matrix, rigid.apply(inv, markers_lps), lesion), params


def placement(pose_deg: ArrayLike, pose_mm: ArrayLike) -> np.ndarray:
    """``robot_to_lps_mm`` of the robot turned by R_x R_y R_z(pose_deg) after its mounting and
    shifted by ``pose_mm`` (LPS)."""
    return rigid.compose(MOUNT_ROTATION @ rigid.rotation_xyz_deg(pose_deg), pose_mm)


def random_scene(
    seed: int,
    params: PhantomParams = PhantomParams(),
    pose_deg: ArrayLike | None = None,
    pose_mm: ArrayLike | None = None,
) -> Scene:
    """A random placement, mounting error and lesion in reach for ``seed``; ``pose_deg`` /
    ``pose_mm`` fix the placement's rotation / translation instead."""
    from needlebot.kinematics import Geometry, UnreachableError

    rng = np.random.default_rng(seed)
    angles = rng.uniform(-1.0, 1.0, 3) * params.max_rotation_deg
    shift = rng.uniform(-1.0, 1.0, 3) * np.asarray(params.seed_translation_mm)
    shift += np.array([0.0, -120.0, 0.0])
    matrix = placement(
        angles if pose_deg is None else pose_deg, shift if pose_mm is None else pose_mm
    )
    markers = MARKERS_ROBOT_MM + rng.normal(0.0, params.mounting_sigma_mm, MARKERS_ROBOT_MM.shape)
    geometry = Geometry()
    for _ in range(1000):
        lesion = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-47.0, -40.0)])
        try:
            geometry.inverse(lesion * 1e-3)
        except UnreachableError:
            continue
        break
    return Scene(matrix, markers, lesion)


def planning_grid(
    scene: Scene,
    spacing_mm: ArrayLike = DEFAULT_SPACING_MM,
    params: PhantomParams = PhantomParams(),
) -> Grid:
    """Axial grid cropped to the markers (plus margin) and the phantom under the robot."""
    r = MARKER_DIAMETER_MM / 2 + params.margin_mm
    pts = [rigid.apply(scene.robot_to_lps_mm, scene.markers_robot_mm + d) for d in (-r, r)]
    w = params.tissue_half_width_mm
    corners = np.array(
        [
            [x, y, z]
            for x in (-w, w)
            for y in (-w, w)
            for z in (params.scan_bottom_mm, params.tissue_top_mm)
        ]
    )
    pts.append(rigid.apply(scene.robot_to_lps_mm, corners))
    allp = np.vstack(pts)
    return axial_grid(allp.min(axis=0), allp.max(axis=0), spacing_mm)


def _tissue_box(grid: Grid, scene: Scene, params: PhantomParams) -> tuple[np.ndarray, np.ndarray]:
    """Index bounds (i, j, k) [lo, hi) of the grid's voxels that may hold tissue."""
    w = params.tissue_half_width_mm + 2.0
    z = (params.tissue_bottom_mm - 2.0, params.tissue_top_mm + 2.0)
    corners = np.array([[x, y, zz] for x in (-w, w) for y in (-w, w) for zz in z])
    idx = grid.to_index(rigid.apply(scene.robot_to_lps_mm, corners))
    lo = np.maximum(np.floor(idx.min(axis=0)).astype(int), 0)
    hi = np.minimum(np.ceil(idx.max(axis=0)).astype(int) + 1, np.asarray(grid.shape)[::-1])
    return lo, np.maximum(hi, lo)


def render_tissue(hu: np.ndarray, grid: Grid, scene: Scene, params: PhantomParams) -> None:
    """Add the soft-tissue block (a box in the robot frame, with a partial-volume edge one voxel
    wide) and its lesion to ``hu`` (in place, on air)."""
    inv = rigid.invert(scene.robot_to_lps_mm)
    # robot-frame coordinates are affine in the voxel indices: p = origin + i a_i + j a_j + k a_k
    steps = inv[:3, :3] @ grid.axes  # columns: robot mm per step of i, j, k
    origin = rigid.apply(inv, np.asarray(grid.origin_mm))
    w, top, bottom = params.tissue_half_width_mm, params.tissue_top_mm, params.tissue_bottom_mm
    edge_mm = float(np.mean(grid.spacing_mm))
    lo, hi = _tissue_box(grid, scene, params)
    ii = np.arange(lo[0], hi[0], dtype=np.float32)
    jj = np.arange(lo[1], hi[1], dtype=np.float32)
    contrast = np.float32((params.tissue_hu - params.air_hu) / edge_mm)
    for k in range(lo[2], hi[2]):
        base = origin + k * steps[:, 2]
        x, y, z = (
            np.add.outer(jj * np.float32(steps[a, 1]), ii * np.float32(steps[a, 0]))
            + np.float32(base[a])
            for a in range(3)
        )
        sd = np.maximum(np.maximum(np.abs(x) - w, np.abs(y) - w), np.maximum(z - top, bottom - z))
        if sd.min() > edge_mm:
            continue
        hu[k, lo[1] : hi[1], lo[0] : hi[0]] += (
            np.clip(np.float32(0.5 * edge_mm) - sd, 0.0, np.float32(edge_mm)) * contrast
        )
    render.add_ball(
        hu,
        grid,
        scene.lesion_lps_mm,
        params.lesion_radius_mm,
        params.lesion_hu - params.tissue_hu,
        params.psf_sigma_mm,
    )


def render_planning(
    scene: Scene, grid: Grid, params: PhantomParams = PhantomParams(), seed: int = 0
) -> Volume:
    """The planning CT of ``scene`` on ``grid``: phantom, lesion, markers, noise (HU)."""
    hu = render.noise_volume(
        grid.shape, params.air_hu, params.noise_hu, np.random.default_rng([seed, 1])
    )
    render_tissue(hu, grid, scene, params)
    for centre in rigid.apply(scene.robot_to_lps_mm, scene.markers_robot_mm):
        render.add_ball(
            hu,
            grid,
            centre,
            MARKER_DIAMETER_MM / 2,
            params.marker_hu - params.air_hu,
            params.psf_sigma_mm,
        )
    return Volume(hu, grid)
