"""Rigid fit, matching by distances, Fitzpatrick's TRE."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.ct import rigid
from needlebot.ct.markers import MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM
from needlebot.ct.match import match_by_distances
from needlebot.ct.phantom import placement
from needlebot.ct.register import register_points
from needlebot.ct.registration import fitzpatrick_tre, fle_from_fre, rigid_fit


def test_rigid_fit_recovers_a_transform_exactly():
    truth = placement([7.0, -4.0, 12.0], [10.0, -120.0, 33.0])
    fit = rigid_fit(MARKERS_ROBOT_MM, rigid.apply(truth, MARKERS_ROBOT_MM))
    assert np.allclose(fit, truth, atol=1e-9)
    assert np.linalg.det(fit[:3, :3]) == pytest.approx(1.0)


def test_fitzpatrick_matches_the_spec_figures():
    # SPEC §8: FLE 0.25 mm -> about 0.10 mm at the workspace centre; 0.5 mm -> 0.19 mm
    assert fitzpatrick_tre(MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM, 0.25) == pytest.approx(
        0.10, abs=0.005
    )
    assert fitzpatrick_tre(MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM, 0.5) == pytest.approx(
        0.19, abs=0.01
    )


def test_fitzpatrick_predicts_monte_carlo_tre_and_fre_estimates_fle():
    rng = np.random.default_rng(0)
    truth = placement([3.0, 2.0, -5.0], [0.0, -120.0, 0.0])
    fle = 0.3  # RMS 3-D: per axis fle / sqrt(3)
    tre, fre2 = [], []
    for _ in range(1500):
        img = rigid.apply(truth, MARKERS_ROBOT_MM) + rng.normal(0, fle / np.sqrt(3), (7, 3))
        fit = rigid_fit(MARKERS_ROBOT_MM, img)
        tre.append(rigid.discrepancy_mm(fit, truth, WORKSPACE_CENTRE_MM[None]))
        fre2.append(np.mean(np.sum((rigid.apply(fit, MARKERS_ROBOT_MM) - img) ** 2, axis=1)))
    predicted = fitzpatrick_tre(MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM, fle)
    assert np.sqrt(np.mean(np.square(tre))) == pytest.approx(predicted, rel=0.08)
    assert fle_from_fre(np.sqrt(np.mean(fre2)), 7) == pytest.approx(fle, rel=0.05)


def test_match_finds_permuted_markers_among_spurious_blobs():
    truth = placement([5.0, -8.0, 3.0], [20.0, -110.0, -30.0])
    img = rigid.apply(truth, MARKERS_ROBOT_MM)
    order = np.array([4, 0, 6, 2, 5, 1, 3])
    spurious = np.array([[0.0, -150.0, 10.0], [50.0, -90.0, 80.0]])
    found = np.vstack([img[order][:3], spurious[:1], img[order][3:], spurious[1:]])
    pairs = match_by_distances(found, MARKERS_ROBOT_MM)
    found_idx = [0, 1, 2, 4, 5, 6, 7]
    assert {f: pairs[f] for f in found_idx} == dict(zip(found_idx, order.tolist(), strict=True))
    assert 3 not in pairs and 8 not in pairs


def test_ambiguous_match_is_refused():
    square = np.array([[0.0, 0, 0], [40, 0, 0], [40, 40, 0], [0, 40, 0]])
    with pytest.raises(UserError, match="ambiguous"):
        match_by_distances(square[:3] + 1.0, square)


def test_too_few_markers_is_refused():
    truth = placement([0.0, 0.0, 0.0], [0.0, -120.0, 0.0])
    img = rigid.apply(truth, MARKERS_ROBOT_MM[:2])
    with pytest.raises(UserError, match="at least 3"):
        register_points(np.vstack([img, [[300.0, 0, 0]]]))


def test_a_displaced_marker_is_refused_not_fitted():
    truth = placement([0.0, 4.0, 0.0], [0.0, -120.0, 0.0])
    img = rigid.apply(truth, MARKERS_ROBOT_MM)
    img[2] += [1.45, 0.0, 0.0]  # within the match tolerance, beyond the residual limit
    with pytest.raises(UserError, match="F3|inconsistent"):
        register_points(img)


def test_three_markers_register():
    truth = placement([2.0, 1.0, -3.0], [5.0, -100.0, 0.0])
    reg = register_points(rigid.apply(truth, MARKERS_ROBOT_MM[[0, 3, 5]]))
    assert reg.names == ("F1", "F4", "F6")
    assert rigid.discrepancy_mm(reg.robot_to_lps_mm, truth, MARKERS_ROBOT_MM) < 1e-9
