"""Figures over seeds: each controller × condition (a constant delay or a link scenario) of an
experiment summarised over its seeds (mean ± sd for Table 1, median / p95 / max for the
robustness study). Percentiles are numpy's default (linear interpolation between order
statistics)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from needlebot.experiment.result import CaseResult

#: Table 1's figure, summarised in every row (over the sines only when the runs end in a hold).
YA_STD = "ya_error_std_cm"
#: The largest tip error over the final hold's second half (``reference.hold_s``), when the
#: runs have one: the tail of the transient after the sines stop, not a static error.
TIP_SETTLING = "tip_settling_error_mm"
#: The tail percentiles given with a confidence interval, its level, and the bootstrap's
#: resamples and seed (fixed: results.json is reproduced byte for byte).
TAIL_PERCENTILES = (95, 99)
CI_LEVEL = 0.95
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0


def percentile_ci(
    x: np.ndarray, q: float, level: float = CI_LEVEL, resamples: int = BOOTSTRAP_RESAMPLES
) -> tuple[float, float] | tuple[None, None]:
    """Percentile bootstrap interval (low, high) of the ``q``-th percentile of ``x`` (n,) at
    ``level``: the percentile recomputed on ``resamples`` resamples of ``x`` with replacement
    (seeded), and the ``(1 - level) / 2`` quantiles of those. (None, None) for fewer than two
    values. With few runs the interval is unreliable: a p95 over 16 runs is about the
    second-worst, and no resample goes beyond the worst."""
    if len(x) < 2:
        return None, None
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    draws = np.percentile(x[rng.integers(0, len(x), (resamples, len(x)))], q, axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.percentile(draws, [tail, 100.0 - tail])
    return float(low), float(high)


def tail_figures(values: Sequence[float | None]) -> dict[str, float | None]:
    """``p99`` and, per tail percentile p, ``p{p}_ci_low`` and ``p{p}_ci_high`` of the finite
    ``values`` (:func:`percentile_ci`; None for none)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    out: dict[str, float | None] = {"p99": float(np.percentile(x, 99)) if len(x) else None}
    for q in TAIL_PERCENTILES:
        out[f"p{q}_ci_low"], out[f"p{q}_ci_high"] = percentile_ci(x, q)
    return out


def spread(values: Sequence[float | None]) -> dict[str, float | int | None]:
    """n, mean, sd (N - 1; None for one value), median, p95 and max of ``values`` (finite ones;
    all None for none)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if len(x) == 0:
        return {"n": 0, "mean": None, "sd": None, "median": None, "p95": None, "max": None}
    return {
        "n": len(x),
        "mean": float(np.mean(x)),
        "sd": float(np.std(x, ddof=1)) if len(x) > 1 else None,
        "median": float(np.median(x)),
        "p95": float(np.percentile(x, 95)),
        "max": float(np.max(x)),
    }


def groups(results: Sequence[CaseResult]) -> dict[tuple[str, str], list[CaseResult]]:
    """Results by (controller, condition), in first-seen order (every result, complete or not)."""
    out: dict[tuple[str, str], list[CaseResult]] = {}
    for r in results:
        out.setdefault((r.controller, r.condition), []).append(r)
    return out


def summary_rows(results: Sequence[CaseResult]) -> list[dict[str, Any]]:
    """One row per controller × condition over the complete runs (results.json's ``summary``):
    ``controller``, ``scenario`` (None for a constant delay), ``delay_ms``, ``n`` (complete
    runs), ``failed``, then ``ya_error_std_cm_{mean,sd,median,p95,max}`` and, when the runs
    measured it, ``tip_settling_error_mm_{median,p95,max}``; each of the two also with ``_p99``
    and the bootstrap intervals ``_p95_ci_low``, ``_p95_ci_high``, ``_p99_ci_low``,
    ``_p99_ci_high`` (:func:`tail_figures`)."""
    rows = []
    for (label, _), rs in groups(results).items():
        done = [r for r in rs if r.complete]
        ya_values = [r.metrics.get(YA_STD) for r in done]
        ya = spread(ya_values)
        row: dict[str, Any] = {
            "controller": label,
            "scenario": rs[0].scenario,
            "delay_ms": rs[0].delay_ms,
            "n": ya["n"],
            "failed": len(rs) - len(done),
        }
        row.update({f"{YA_STD}_{k}": ya[k] for k in ("mean", "sd", "median", "p95", "max")})
        row.update({f"{YA_STD}_{k}": v for k, v in tail_figures(ya_values).items()})
        if any(TIP_SETTLING in r.metrics for r in done):
            tip_values = [r.metrics.get(TIP_SETTLING) for r in done]
            tip = spread(tip_values)
            row.update({f"{TIP_SETTLING}_{k}": tip[k] for k in ("median", "p95", "max")})
            row.update({f"{TIP_SETTLING}_{k}": v for k, v in tail_figures(tip_values).items()})
        rows.append(row)
    return rows


def metric_spread(rs: Sequence[CaseResult], name: str) -> dict[str, float | int | None]:
    """:func:`spread` of metric ``name`` over the complete runs of ``rs``."""
    return spread([r.metrics.get(name) for r in rs if r.complete])


def mean_sd_text(s: dict[str, Any], spec: str = ".4f") -> str:
    """``"mean ± sd"`` (``"mean"`` for one run, ``"—"`` for none): the mean in ``spec``, the sd
    to two significant digits (so a small spread shows instead of rounding to zero)."""
    if s["mean"] is None:
        return "—"
    if s["sd"] is None:
        return format(s["mean"], spec)
    return f"{format(s['mean'], spec)} ± {s['sd']:.2g}"
