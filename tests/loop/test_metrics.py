"""Figures of merit and reference trajectories."""

import numpy as np
import pytest

from needlebot.kinematics import Geometry
from needlebot.loop.metrics import settling_time_s, step_metrics, tracking_metrics
from needlebot.loop.reference import check_reference, hold, paper_sines, sample_times


class FakeLog:
    def __init__(self, t, ref, blocks, tip):
        self.t_s, self.reference_m, self.blocks_m, self.tip_m = t, ref, blocks, tip
        self.solve_time_s = np.full(len(t), 1e-4)


def test_paper_references_match_spec_section_6():
    t = sample_times(10.0, 0.01)
    assert len(t) == 1001
    ref = paper_sines(t)
    np.testing.assert_allclose(ref[:, 1], 0.0185 * np.sin(2 * t))
    np.testing.assert_allclose(ref[:, 3], 0.0185 * np.sin(2 * t + np.pi))
    assert np.abs(ref).max() <= 0.02
    clipped = paper_sines(t, amplitude_m=0.03)
    assert np.abs(clipped).max() == pytest.approx(0.02)


def test_tracking_metrics_are_table1s_figure():
    g = Geometry()
    t = sample_times(1.0, 0.01)
    ref = paper_sines(t)
    err = 1e-4 * np.sin(7 * t)
    blocks = ref.copy()
    blocks[:, 1] -= err
    log = FakeLog(t, ref, blocks, g.forward(ref))
    m = tracking_metrics(log, g)
    assert m["ya_error_std_cm"] == pytest.approx(np.std(err, ddof=1) * 100)
    assert m["ya_error_var_cm2"] == pytest.approx(np.var(err, ddof=1) * 1e4)
    assert m["x_a_rms_mm"] == 0.0 and m["tip_max_mm"] == 0.0
    assert m["y_a_max_mm"] == pytest.approx(np.abs(err).max() * 1e3)


def test_settling_and_overshoot():
    t = np.arange(6) * 0.1
    assert settling_time_s(t, np.array([5, 3, 0.5, 2, 0.1, 0.0]), 1.0) == pytest.approx(0.4)
    assert np.isnan(settling_time_s(t, np.array([5, 3, 0.5, 2, 0.1, 3.0]), 1.0))
    target = np.array([0.01, 0.0, -0.05])
    tips = np.array([[0, 0, -0.05], [0.006, 0, -0.05], [0.011, 0, -0.05], [0.01, 0, -0.05]])
    log = FakeLog(np.arange(4) * 0.1, np.zeros((4, 4)), np.zeros((4, 4)), tips)
    m = step_metrics(log, target, settle_tolerance_m=0.5e-3)
    assert m["overshoot_pct"] == pytest.approx(10.0)
    assert m["settle_time_s"] == pytest.approx(0.3)
    assert m["static_tip_error_mm"] == pytest.approx(0.0)


def test_reference_checks():
    g = Geometry()
    with pytest.raises(ValueError, match="shape"):
        check_reference(np.zeros((5, 3)), g)
    with pytest.raises(ValueError, match="not finite at sample 2"):
        check_reference(np.vstack([np.zeros((2, 4)), [[np.nan, 0, 0, 0]]]), g)
    with pytest.raises(ValueError, match="travel"):
        check_reference(hold([0.03, 0, 0, 0], 3), g)
    with pytest.raises(ValueError, match="positive"):
        sample_times(-1.0, 0.01)
