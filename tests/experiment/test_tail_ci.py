"""The tail percentiles of the robustness summary and their bootstrap confidence intervals."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.experiment.result import CaseResult
from needlebot.experiment.robustness import _ci
from needlebot.experiment.summary import YA_STD, percentile_ci, summary_rows, tail_figures


def test_interval_covers_the_true_percentile_and_narrows_with_more_runs() -> None:
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(40):
        low, high = percentile_ci(rng.uniform(0, 1, 300), 95)
        hits += low <= 0.95 <= high
    assert (
        hits >= 32
    )  # a 95 % interval: about 38 of 40 (the percentile bootstrap runs a little low)
    few = percentile_ci(rng.normal(size=60), 95)
    many = percentile_ci(rng.normal(size=1500), 95)
    assert few[1] - few[0] > 2.5 * (many[1] - many[0])  # the width goes as 1 / sqrt(n)
    assert many[0] < 1.645 < many[1]  # the normal's p95


def test_interval_is_reproducible_and_brackets_the_estimate() -> None:
    x = np.random.default_rng(2).gamma(2.0, size=200)
    assert percentile_ci(x, 99) == percentile_ci(x.copy(), 99)
    figures = tail_figures(list(x))
    assert figures["p99"] == pytest.approx(np.percentile(x, 99))
    assert figures["p95_ci_low"] <= np.percentile(x, 95) <= figures["p95_ci_high"]
    assert figures["p99_ci_low"] <= figures["p99"] <= figures["p99_ci_high"]
    assert figures["p95_ci_high"] < figures["p99_ci_high"]
    assert percentile_ci(np.array([1.0]), 95) == (None, None)
    assert tail_figures([None, float("nan")])["p99"] is None


def _result(seed: int, ya: float) -> CaseResult:
    return CaseResult(
        controller="mpc",
        registry_name="mpc",
        delay_ms=250.0,
        error=None,
        samples=10,
        scenario="jittery-250",
        seed=seed,
        metrics={YA_STD: ya},
    )


def test_summary_rows_and_the_table_carry_the_intervals() -> None:
    values = np.random.default_rng(3).lognormal(size=50)
    (row,) = summary_rows([_result(i, float(v)) for i, v in enumerate(values)])
    assert row[f"{YA_STD}_p99"] == pytest.approx(np.percentile(values, 99))
    low, high = row[f"{YA_STD}_p95_ci_low"], row[f"{YA_STD}_p95_ci_high"]
    assert low < row[f"{YA_STD}_p95"] < high
    assert _ci(row, YA_STD, 95) == f"{row[f'{YA_STD}_p95']:.4f} [{low:.4f}, {high:.4f}]"
