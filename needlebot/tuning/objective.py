"""One trial: run the protocol's cases with the trial's settings and aggregate a metric.

Each case is reported to Optuna as one step (its index in the protocol's case list), so the
Wilcoxon pruner can compare a trial with the best one case by case and stop it early. Cases run
hardest first (the order of the baseline's values, largest first): a poor trial then shows
itself in its first cases.
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna

from needlebot.controllers.registry import SearchParam
from needlebot.core.errors import RunError, UserError
from needlebot.tuning.definition import Objective
from needlebot.tuning.interrupt import checkpoint
from needlebot.tuning.protocol import CaseRunner, ProtocolCase, SettingsRefusedError
from needlebot.tuning.space import suggest


class CaseFailedError(RunError):
    """A case stopped early (the physics diverged or the controller gave a bad command) or gave
    a non-finite metric; the trial is recorded as failed and the study goes on."""


def aggregate(values: Sequence[float], how: str) -> float:
    """``mean``, ``median``, ``p95`` (linear interpolation) or ``max`` of ``values``."""
    arr = np.asarray(values, dtype=float)
    if how == "mean":
        return float(np.mean(arr))
    if how == "median":
        return float(np.median(arr))
    if how == "p95":
        return float(np.percentile(arr, 95.0))
    if how == "max":
        return float(np.max(arr))
    raise ValueError(f"unknown aggregate {how!r}")


@dataclass(frozen=True)
class Evaluation:
    """The objective of one set of settings: its value and each case's metric {case key: v}."""

    value: float
    cases: dict[str, float]


def case_value(
    runner: CaseRunner, case: ProtocolCase, settings: Mapping[str, Any], metric: str
) -> float:
    """The deterministic metric ``metric`` of one case run with ``settings``.

    Raises:
        CaseFailedError: the controller refused the settings, the run stopped early or the
            metric is not finite.
        UserError: ``metric`` is not one of the case's deterministic metrics.
    """
    try:
        result = runner.run(case, settings)
    except SettingsRefusedError as exc:
        raise CaseFailedError(f"case {case.key}: {exc}") from exc
    if result.error:
        raise CaseFailedError(f"case {case.key} stopped early: {result.error}")
    if metric not in result.metrics:
        raise UserError(
            f"objective.metric {metric!r} is not a deterministic case metric; "
            f"valid: {', '.join(result.metrics)}"
        )
    value = float(result.metrics[metric])
    if not math.isfinite(value):
        raise CaseFailedError(f"case {case.key}: {metric} = {value}")
    return value


def evaluate(
    runner: CaseRunner,
    cases: Sequence[ProtocolCase],
    settings: Mapping[str, Any],
    objective: Objective,
) -> Evaluation:
    """Every case with ``settings`` (no trial, no pruning): e.g. the controller's defaults."""
    values = [case_value(runner, c, settings, objective.metric) for c in cases]
    per_case = {c.key: v for c, v in zip(cases, values, strict=True)}
    return Evaluation(aggregate(values, objective.aggregate), per_case)


def hardest_first(cases: Sequence[ProtocolCase], baseline: Evaluation) -> tuple[int, ...]:
    """Case indices ordered by the baseline's value, largest first (ties: protocol order)."""
    return tuple(sorted(range(len(cases)), key=lambda i: (-baseline.cases[cases[i].key], i)))


class TrialObjective:
    """``objective(trial) -> value`` for ``study.optimize``.

    Args:
        runner: runs a case in this process.
        cases: the protocol's cases; a case's index is its step.
        order: the order the cases run in (indices into ``cases``).
        space: the tuned settings.
        fixed: settings applied to every trial.
        objective: the metric and its aggregate.
    """

    def __init__(
        self,
        runner: CaseRunner,
        cases: Sequence[ProtocolCase],
        order: Sequence[int],
        space: Mapping[str, SearchParam],
        fixed: Mapping[str, Any],
        objective: Objective,
    ) -> None:
        self.runner = runner
        self.cases = tuple(cases)
        self.order = tuple(order)
        self.space = dict(space)
        self.fixed = dict(fixed)
        self.objective = objective

    def __call__(self, trial: optuna.trial.Trial) -> float:
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        settings = {**self.fixed, **suggest(trial, self.space)}
        values: dict[int, float] = {}
        for idx in self.order:
            checkpoint()  # a requested interrupt, between cases (needlebot.tuning.interrupt)
            case = self.cases[idx]
            try:
                values[idx] = case_value(self.runner, case, settings, self.objective.metric)
            except CaseFailedError as exc:
                trial.set_user_attr("failure", str(exc))
                raise
            trial.report(values[idx], idx)
            if len(values) < len(self.cases) and trial.should_prune():
                trial.set_user_attr("cases", self._record(values))
                raise optuna.TrialPruned(f"pruned after {len(values)} of {len(self.cases)} cases")
        trial.set_user_attr("cases", self._record(values))
        return aggregate([values[i] for i in range(len(self.cases))], self.objective.aggregate)

    def _record(self, values: Mapping[int, float]) -> dict[str, float]:
        return {self.cases[i].key: values[i] for i in sorted(values)}
