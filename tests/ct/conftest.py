"""Shared CT fixtures: one scene, coarse grids (fast), a noiseless and a noisy volume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from needlebot.ct import rigid
from needlebot.ct.grid import Grid
from needlebot.ct.markers import MARKER_DIAMETER_MM
from needlebot.ct.phantom import PhantomParams, Scene, random_scene, render_planning

#: Coarse spacing for fast tests (mm).
COARSE_MM = (1.5, 1.5, 2.0)

NOISELESS = PhantomParams(noise_hu=0.0, mounting_sigma_mm=0.0)


def grid_around(
    points_lps: np.ndarray, direction: np.ndarray, spacing_mm, margin_mm: float = 10.0
) -> Grid:
    """A grid of the given orientation covering ``points_lps`` (N, 3) plus a margin."""
    local = np.asarray(points_lps) @ direction  # coordinates along u, v, w
    lo = local.min(axis=0) - margin_mm
    hi = local.max(axis=0) + margin_mm
    n = np.ceil((hi - lo) / np.asarray(spacing_mm)).astype(int) + 1
    return Grid.make(direction @ lo, direction, spacing_mm, (n[2], n[1], n[0]))


def marker_grid(scene: Scene, direction: np.ndarray, spacing_mm) -> Grid:
    pts = rigid.apply(scene.robot_to_lps_mm, scene.markers_robot_mm)
    return grid_around(pts, direction, spacing_mm, MARKER_DIAMETER_MM + 6.0)


@pytest.fixture(scope="session")
def scene() -> Scene:
    return random_scene(5, NOISELESS)


@pytest.fixture(scope="session")
def noiseless_volume(scene):
    return render_planning(scene, marker_grid(scene, np.eye(3), COARSE_MM), NOISELESS)


@pytest.fixture(scope="session")
def noisy_scene_volume():
    params = dataclasses.replace(PhantomParams(), mounting_sigma_mm=0.1)
    scene = random_scene(11, params)
    return scene, render_planning(scene, marker_grid(scene, np.eye(3), COARSE_MM), params, seed=11)


@pytest.fixture(scope="session")
def noiseless_params() -> PhantomParams:
    return NOISELESS


@pytest.fixture(scope="session")
def grid_for_markers():
    """marker_grid(scene, direction, spacing_mm): a grid holding a scene's markers."""
    return marker_grid


@pytest.fixture(scope="session")
def small_volume():
    """A small oblique volume of random HU (for reader checks)."""
    from needlebot.ct.grid import Volume

    rng = np.random.default_rng(0)
    grid = Grid.make(
        [10.0, -20.0, 5.0], rigid.rotation_xyz_deg([20.0, 0.0, 10.0]), (0.7, 0.8, 1.5), (12, 16, 20)
    )
    return Volume(rng.uniform(-1024, 3071, grid.shape).astype(np.float32), grid)
