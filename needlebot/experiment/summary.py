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
    measured it, ``tip_settling_error_mm_{median,p95,max}``."""
    rows = []
    for (label, _), rs in groups(results).items():
        done = [r for r in rs if r.complete]
        ya = spread([r.metrics.get(YA_STD) for r in done])
        row: dict[str, Any] = {
            "controller": label,
            "scenario": rs[0].scenario,
            "delay_ms": rs[0].delay_ms,
            "n": ya["n"],
            "failed": len(rs) - len(done),
        }
        row.update({f"{YA_STD}_{k}": ya[k] for k in ("mean", "sd", "median", "p95", "max")})
        if any(TIP_SETTLING in r.metrics for r in done):
            tip = spread([r.metrics.get(TIP_SETTLING) for r in done])
            row.update({f"{TIP_SETTLING}_{k}": tip[k] for k in ("median", "p95", "max")})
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
