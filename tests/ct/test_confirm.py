"""The confirmation scan: the needle rendered in its physical pose and found again."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.core.errors import RunError
from needlebot.ct.confirm import (
    confirmation_grid,
    find_needle,
    needle_pose_lps,
    render_confirmation,
)
from needlebot.ct.grid import Volume
from needlebot.ct.phantom import PhantomParams, random_scene
from needlebot.kinematics import Geometry


@pytest.mark.parametrize("seed", [0, 4])
def test_needle_tip_and_axis_found_in_the_default_scan(seed):
    params = PhantomParams()
    scene = random_scene(seed, params)
    g = Geometry()
    q = g.inverse(scene.lesion_robot_mm * 1e-3)
    tip, axis = needle_pose_lps(scene, g.forward(q), np.array([q[2], q[3], 0.0]))
    grid = confirmation_grid(tip, axis, (0.78, 0.78, 1.0))
    volume = render_confirmation(scene, tip, axis, grid, params, seed=seed)
    assert volume.hu.max() == pytest.approx(3071.0)  # the steel saturates
    found = find_needle(volume, axis + 0.1)  # a rough hint of the insertion direction is enough
    assert np.linalg.norm(found.tip_lps_mm - tip) < 0.3
    assert np.degrees(np.arccos(found.axis_lps @ axis)) < 1.0


def test_pose_from_the_robot_frame(scene):
    tip, axis = needle_pose_lps(scene, np.array([0.0, 0.0, -0.05]), np.zeros(3))
    r = scene.robot_to_lps_mm
    assert np.allclose(tip, r[:3, :3] @ [0, 0, -50.0] + r[:3, 3])
    assert np.allclose(axis, -r[:3, 2])


def test_a_scan_without_metal_is_a_run_error(small_volume):
    empty = Volume(np.zeros_like(small_volume.hu), small_volume.grid)
    with pytest.raises(RunError, match="no metal"):
        find_needle(empty, np.array([0.0, 1.0, 0.0]))
