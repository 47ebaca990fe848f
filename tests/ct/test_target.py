"""Planning in image terms: a tip target, an entry -> target line, an unreachable point."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.ct import rigid
from needlebot.ct.markers import MARKERS_ROBOT_MM
from needlebot.ct.phantom import placement
from needlebot.ct.register import register_points
from needlebot.ct.target import plan
from needlebot.kinematics import Geometry

TRUTH = placement([4.0, -6.0, 9.0], [12.0, -115.0, -20.0])
REG = register_points(rigid.apply(TRUTH, MARKERS_ROBOT_MM))


def test_a_tip_target_in_lps_plans_the_robot_tip():
    tip_r = np.array([5.0, -3.0, -46.0])
    target_r, entry_r, q = plan(REG, rigid.apply(TRUTH, tip_r), None)
    assert entry_r is None and np.allclose(target_r, tip_r, atol=1e-9)
    assert np.allclose(Geometry().forward(q) * 1e3, tip_r, atol=1e-6)


def test_an_entry_line_puts_the_needle_on_the_line():
    target_r, entry_r = np.array([6.0, 2.0, -47.0]), np.array([3.0, 1.0, -30.0])
    _, _, q = plan(REG, rigid.apply(TRUTH, target_r), rigid.apply(TRUTH, entry_r))
    g = Geometry()
    tip = g.forward(q) * 1e3
    line = (target_r - entry_r) / np.linalg.norm(target_r - entry_r)
    off = (tip - entry_r) - ((tip - entry_r) @ line) * line
    assert np.linalg.norm(off) < 1e-6
    assert g.direction(q) @ line == pytest.approx(1.0)


def test_unreachable_names_the_image_point_robot_point_and_limit():
    with pytest.raises(UserError, match=r"LPS \(.*\) mm is robot \(.*\) mm: unreachable: .*z"):
        plan(REG, rigid.apply(TRUTH, np.array([0.0, 0.0, 10.0])), None)
