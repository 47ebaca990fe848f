"""Kinematics properties (Hypothesis): inverse then forward gives the tip back, the needle path's
joints put the needle on the line, and the travel check agrees with the limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from needlebot.kinematics import Geometry

G = Geometry()

unit = st.floats(-1.0, 1.0, allow_nan=False)
# Within the travel, 5 % short of its ends: near a corner of the travel the admissible
# headings of a tip can shrink to one point, which inverse's sampled search misses (see
# test_a_tip_from_a_corner_of_the_travel_inverts below).
q_in_travel = st.tuples(unit, unit, unit, unit).map(lambda u: 0.95 * np.array(u) * G.q_max)
geometries = st.builds(
    Geometry,
    d=st.floats(0.01, 0.08),
    h=st.floats(0.02, 0.1),
    travel_a=st.floats(0.005, 0.03),
    travel_b=st.floats(0.005, 0.03),
)


@given(q=q_in_travel)
def test_inverse_then_forward_gives_the_tip_back(q):
    tip = G.forward(q)
    q2 = G.inverse(tip)
    assert G.travel_violation(q2) is None
    np.testing.assert_allclose(G.forward(q2), tip, atol=1e-10)
    # the tip is a needle length from block b, below it
    p_b = np.array([q2[2], q2[3], 0.0])
    assert np.linalg.norm(tip - p_b) == pytest.approx(G.h, rel=1e-9)


@given(g=geometries, u=st.tuples(unit, unit, unit, unit))
def test_inverse_then_forward_for_any_geometry(g, u):
    q = np.array(u) * g.q_max  # corners included
    tip = g.forward(q)
    np.testing.assert_allclose(g.forward(g.inverse(tip)), tip, atol=1e-10)


@given(q=q_in_travel, depth=st.floats(0.005, 0.06), back=st.floats(0.005, 0.06))
def test_the_needle_path_puts_the_needle_on_the_line(q, depth, back):
    tip = G.forward(q)
    p_a = np.array([q[0], q[1], G.d])
    direction = G.direction(q)
    target = tip + depth * direction  # deeper along the needle
    entry = tip - back * direction
    q2 = G.inverse_line(entry, target)
    np.testing.assert_allclose(q2, q, atol=1e-12)
    # both points lie on the needle through the joints' pivots
    d2 = G.direction(q2)
    for point in (entry, target):
        v = point - p_a
        np.testing.assert_allclose(np.cross(v, d2), 0.0, atol=1e-12)


@given(q=q_in_travel, axis=st.integers(0, 3), over=st.floats(1e-6, 0.01))
def test_travel_violation_names_the_axis_past_its_limit(q, axis, over):
    assert G.travel_violation(q) is None
    bad = q.copy()
    bad[axis] = np.sign(q[axis] or 1.0) * (G.q_max[axis] + over)
    message = G.travel_violation(bad)
    assert message is not None
    assert ("x_a", "y_a", "x_b", "y_b")[axis] in message
    assert ("block a" if axis < 2 else "block b") in message


@given(q=q_in_travel)
def test_direction_is_a_unit_vector_and_tilt_its_angle_from_the_vertical(q):
    d = G.direction(q)
    assert np.linalg.norm(d) == pytest.approx(1.0, rel=1e-12)
    assert G.tilt(q) == pytest.approx(np.arccos(-d[2]), abs=1e-6)
    r = np.hypot(q[2] - q[0], q[3] - q[1])
    assert G.tilt(q) == pytest.approx(np.arctan(r / G.d), abs=1e-12)


@pytest.mark.parametrize("q", [(0.0, 0.02, 0.02, 0.02), (0.01998, 0.01998, 0.00999, 0.0)])
def test_a_tip_from_a_corner_of_the_travel_inverts(q):
    # the admissible headings there are narrower than inverse's samples: found exactly
    tip = G.forward(np.array(q))
    np.testing.assert_allclose(G.forward(G.inverse(tip)), tip, atol=1e-10)
