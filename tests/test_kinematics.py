"""Kinematics (SPEC §1): forward against the paper's angle form, inverse round trips, the needle
path, the Jacobian and the errors for unreachable targets."""

import numpy as np
import pytest

from needlebot.kinematics import Geometry, UnreachableError
from needlebot.workspace import sample_workspace

G = Geometry()


def paper_forward(q, g=G):
    """Paper eqs. 2-9 in angle form, with the sign that puts the tip opposite block a (SPEC §1)."""
    x_a, y_a, x_b, y_b = q
    theta = np.arctan(np.hypot(x_b - x_a, y_b - y_a) / g.d)
    alpha = np.arctan2(x_b - x_a, y_b - y_a)
    return np.array(
        [
            x_b + g.h * np.sin(theta) * np.sin(alpha),
            y_b + g.h * np.sin(theta) * np.cos(alpha),
            -g.h * np.cos(theta),
        ]
    )


def random_q(rng, n, g=G):
    return rng.uniform(-1, 1, size=(n, 4)) * g.q_max


def test_home_pose_is_vertical_needle():
    np.testing.assert_allclose(G.forward(np.zeros(4)), [0, 0, -G.h], atol=1e-15)
    assert G.tilt(np.zeros(4)) == 0.0


def test_forward_matches_paper_formula():
    rng = np.random.default_rng(0)
    for q in random_q(rng, 200):
        np.testing.assert_allclose(G.forward(q), paper_forward(q), atol=1e-12)


def test_forward_batch_shape_and_values():
    rng = np.random.default_rng(1)
    q = random_q(rng, 50)
    tips = G.forward(q)
    assert tips.shape == (50, 3)
    np.testing.assert_allclose(tips[7], G.forward(q[7]))
    with pytest.raises(ValueError, match="shape"):
        G.forward(np.zeros(3))


def test_tip_is_needle_length_from_block_b():
    rng = np.random.default_rng(2)
    q = random_q(rng, 100)
    tips = G.forward(q)
    p_b = np.column_stack([q[:, 2], q[:, 3], np.zeros(100)])
    np.testing.assert_allclose(np.linalg.norm(tips - p_b, axis=1), G.h, rtol=1e-12)


@pytest.mark.parametrize("g", [G, Geometry(d=0.04, h=0.08, travel_a=0.015, travel_b=0.025)])
def test_inverse_round_trip_on_reachable_tips(g):
    rng = np.random.default_rng(3)
    for q in random_q(rng, 300, g):
        tip = g.forward(q)
        q2 = g.inverse(tip)
        assert g.travel_violation(q2) is None
        np.testing.assert_allclose(g.forward(q2), tip, atol=1e-10)


def test_inverse_prefers_block_b_nearest_the_origin():
    rng = np.random.default_rng(4)
    lim = G.q_max + 1e-12
    phi = np.linspace(-np.pi, np.pi, 20000, endpoint=False)
    for q in random_q(rng, 40):
        tip = G.forward(q)
        q2 = G.inverse(tip)
        # brute force over the circle of block-b positions (written out, not through Geometry)
        rho = np.sqrt(G.h**2 - tip[2] ** 2)
        off = rho * np.column_stack([np.cos(phi), np.sin(phi)])
        p_b = tip[:2] - off
        p_a = p_b - (G.d / abs(tip[2])) * off
        cand = np.column_stack([p_a, p_b])
        ok = np.all(np.abs(cand) <= lim, axis=1)
        best = np.hypot(p_b[ok, 0], p_b[ok, 1]).min()
        assert np.hypot(q2[2], q2[3]) <= best + 1e-6


def test_inverse_moves_blocks_in_opposite_senses_when_b_is_off_centre():
    tip = G.forward(np.array([-0.012, -0.006, 0.015, 0.004]))
    q = G.inverse(tip)
    np.testing.assert_allclose(G.forward(q), tip, atol=1e-12)
    # block a sits on the far side of block b from the tip
    assert np.dot(q[:2] - q[2:], tip[:2] - q[2:]) < 0


@pytest.mark.parametrize("xy", [(0.0, 0.0), (0.012, -0.007), (-0.02, 0.02)])
def test_vertical_needle_is_handled(xy):
    q = G.inverse([xy[0], xy[1], -G.h])
    np.testing.assert_allclose(q, [xy[0], xy[1], xy[0], xy[1]], atol=1e-15)


def test_vertical_needle_within_rounding_of_h():
    tip = G.forward(np.array([0.001, 0.0, 0.001, 0.0]))  # |z| == h up to rounding
    np.testing.assert_allclose(G.forward(G.inverse(tip)), tip, atol=1e-12)


def test_inverse_line_is_exact():
    rng = np.random.default_rng(5)
    for q in random_q(rng, 100):
        tip = G.forward(q)
        entry = tip + rng.uniform(0.01, 0.05) * (tip - np.array([q[0], q[1], G.d]))
        np.testing.assert_allclose(G.inverse_line(entry, tip), q, atol=1e-12)
        # the same line given as two points in the other order
        np.testing.assert_allclose(G.inverse_line(tip, entry), q, atol=1e-12)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(6)
    eps = 1e-7
    for q in np.vstack([np.zeros(4), random_q(rng, 50)]):
        jac = G.jacobian(q)
        fd = np.column_stack(
            [(G.forward(q + eps * e) - G.forward(q - eps * e)) / (2 * eps) for e in np.eye(4)]
        )
        np.testing.assert_allclose(jac, fd, atol=1e-7)


@pytest.mark.parametrize(
    ("tip", "words"),
    [
        ((0.0, 0.0, 0.001), "below block b"),
        ((0.0, 0.0, 0.0), "below block b"),
        ((0.0, 0.0, -0.06), "needle length"),
        ((0.07, 0.0, -0.03), "travel"),
        ((0.0, 0.0, -0.0001), "travel"),
        ((np.nan, 0.0, -0.04), "not finite"),
        ((0.0, np.inf, -0.04), "not finite"),
        ((0.0, 0.0), "3 coordinates"),
    ],
)
def test_unreachable_targets_raise_with_the_limit_named(tip, words):
    with pytest.raises(UnreachableError, match=words):
        G.inverse(tip)


def test_unreachable_is_a_value_error():
    assert issubclass(UnreachableError, ValueError)


def test_inverse_line_errors():
    with pytest.raises(UnreachableError, match="horizontal"):
        G.inverse_line([0, 0, -0.01], [0.01, 0, -0.01])
    with pytest.raises(UnreachableError, match="travel"):
        G.inverse_line([0.1, 0, 0.05], [0, 0, -0.04])
    with pytest.raises(UnreachableError, match="not finite"):
        G.inverse_line([np.nan, 0, 0.05], [0, 0, -0.04])


def test_geometry_rejects_bad_dimensions():
    with pytest.raises(ValueError, match="h"):
        Geometry(h=-0.05)


def test_workspace_hull_and_reachability():
    ws = sample_workspace(G, n_samples=3000, seed=0)
    assert ws.hull.is_watertight
    assert ws.volume_m3 > 0
    assert ws.bounds_m[1, 2] < 0  # every tip below block b
    for tip in ws.tips[::100]:
        np.testing.assert_allclose(G.forward(G.inverse(tip)), tip, atol=1e-10)
    # deterministic for a seed
    assert sample_workspace(G, n_samples=3000, seed=0).volume_m3 == ws.volume_m3
