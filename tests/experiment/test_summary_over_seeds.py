"""Figures over seeds: the robustness summary (n, median, p95, max), mean ± sd for Table 1, and
the cold-start floor, each against an independent computation."""

import math
import statistics

import numpy as np
import pytest

from needlebot.experiment.result import CaseResult
from needlebot.experiment.summary import mean_sd_text, spread, summary_rows
from needlebot.loop.metrics import cold_start_floor_std_cm
from needlebot.loop.reference import paper_sines, sample_times


def result(label, value, scenario=None, delay=250.0, seed=0, error=None, tip=None):
    metrics = {"ya_error_std_cm": value, "tip_rms_mm": 10 * value}
    if tip is not None:
        metrics["tip_settling_error_mm"] = tip
    return CaseResult(
        controller=label,
        registry_name="mpc",
        delay_ms=delay,
        scenario=scenario,
        seed=seed,
        error=error,
        samples=11,
        metrics=metrics,
    )


def test_spread_of_known_values():
    s = spread([0.1, 0.5, 0.2, 0.9, 0.3])
    assert s["n"] == 5
    assert s["median"] == pytest.approx(0.3)
    # linear interpolation between order statistics: rank 0.95 * 4 = 3.8 -> 0.5 + 0.8 * 0.4
    assert s["p95"] == pytest.approx(0.82)
    assert s["max"] == pytest.approx(0.9)
    assert s["mean"] == pytest.approx(0.4)
    assert s["sd"] == pytest.approx(statistics.stdev([0.1, 0.5, 0.2, 0.9, 0.3]))


def test_spread_of_one_value_and_of_none():
    assert spread([0.2])["sd"] is None and spread([0.2])["p95"] == pytest.approx(0.2)
    assert spread([])["n"] == 0 and spread([None, float("nan")])["mean"] is None


def test_summary_rows_per_controller_and_scenario_match_numpy():
    rng = np.random.default_rng(5)
    values = {(c, s): rng.uniform(0.001, 0.02, 7) for c in ("mpc", "pid") for s in ("a", "b")}
    tips = {k: rng.uniform(0.01, 0.1, 7) for k in values}
    results = [
        result(c, float(v), scenario=s, seed=i, tip=float(tips[(c, s)][i]))
        for (c, s), vs in values.items()
        for i, v in enumerate(vs)
    ]
    results.append(result("pid", 5.0, scenario="b", seed=99, error="diverged"))  # not counted
    rows = summary_rows(results)
    assert [(r["controller"], r["scenario"]) for r in rows] == list(values)
    for r in rows:
        v, t = values[(r["controller"], r["scenario"])], tips[(r["controller"], r["scenario"])]
        assert r["n"] == 7
        assert r["ya_error_std_cm_median"] == pytest.approx(np.median(v))
        assert r["ya_error_std_cm_p95"] == pytest.approx(np.percentile(v, 95))
        assert r["ya_error_std_cm_max"] == pytest.approx(v.max())
        assert r["tip_settling_error_mm_p95"] == pytest.approx(np.percentile(t, 95))
    assert rows[-1]["failed"] == 1 and rows[0]["failed"] == 0


def test_constant_delay_rows_have_no_scenario_and_no_static_error_without_a_hold():
    rows = summary_rows([result("pid", 0.3, delay=50.0, seed=s) for s in range(3)])
    assert rows[0]["scenario"] is None and rows[0]["delay_ms"] == 50.0
    assert "tip_settling_error_mm_p95" not in rows[0]


def test_mean_sd_text_over_seeds():
    values = [0.0123, 0.0150, 0.0101, 0.0177, 0.0139]
    mean, sd = statistics.mean(values), statistics.stdev(values)
    assert mean_sd_text(spread(values)) == f"{mean:.4f} ± {sd:.2g}"
    assert mean_sd_text(spread([0.0079, 0.00792])) == "0.0079 ± 1.4e-05"
    assert mean_sd_text(spread([0.5])) == "0.5000"
    assert mean_sd_text(spread([])) == "—"


def _floor_by_hand(delay_ms, ts_ms=10, duration_s=10.0, amplitude_m=0.0185):
    """The y_a sine A sin 2t; the block at y_a(0) = 0 at the samples up to t = TD (the first
    command acts at TD), exact tracking after."""
    n = int(round(duration_s * 1000 / ts_ms)) + 1
    still = delay_ms // ts_ms  # the last sample at which the block has not moved
    err = [amplitude_m * math.sin(2 * k * ts_ms / 1000) if k <= still else 0.0 for k in range(n)]
    return statistics.stdev(err) * 100.0


def _continuous_floor_cm(delay_s, duration_s=10.0, amplitude_m=0.0185):
    """The continuous-time approximation: error 2 A t for t < TD, so std ~ 2A sqrt(TD^3 / 3T)."""
    return 2 * amplitude_m * math.sqrt(delay_s**3 / 3 / duration_s) * 100


@pytest.mark.parametrize("delay_ms", [250, 150, 50])
def test_cold_start_floor(delay_ms):
    ref = paper_sines(sample_times(10.0, 0.01))
    floor = cold_start_floor_std_cm(ref, 0.01, delay_ms * 1e-3)
    assert floor == pytest.approx(_floor_by_hand(delay_ms), rel=1e-9)
    # about 0.082 / 0.039 / 0.0075 cm: the sampled floor is within the sampling's share of it
    assert floor == pytest.approx(_continuous_floor_cm(delay_ms * 1e-3), rel=0.2)


def test_cold_start_floor_without_delay_is_zero():
    ref = paper_sines(sample_times(10.0, 0.01))
    assert cold_start_floor_std_cm(ref, 0.01, 0.0) == 0.0
