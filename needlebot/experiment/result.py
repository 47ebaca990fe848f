"""The typed result of one case, each figure declared deterministic or a timing.

``results.json`` holds only the deterministic part (what the seeds determine), so a rerun
reproduces it byte for byte; the timing part (wall-clock step times, run time) goes to
``results.csv`` and ``timing.json``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

#: Figures of :func:`needlebot.loop.metrics.tracking_metrics` and ``step_metrics`` that are
#: wall-clock measurements (the rest of those functions' figures are deterministic).
TIMING_METRICS = frozenset({"step_time_median_us", "step_time_p99_us", "step_time_max_us"})
#: Controller stats that are timings, for controllers that do not declare their own
#: ``timing_stats`` (a set of stat names) attribute.
DEFAULT_TIMING_STATS = frozenset(
    {"solve_time_median_s", "solve_time_p99_s", "solve_time_max_s", "last_solve_time_s"}
)


#: Prefix of the controller's timing stats in :attr:`CaseResult.timing`.
STATS_PREFIX = "stats_"


@dataclass(frozen=True)
class CaseResult:
    """What one case produced.

    Attributes:
        controller: the case's controller label.
        registry_name: the controller's registry name.
        delay_ms: command delay (ms); over a scenario, its nominal uplink delay.
        scenario: the link scenario's name, or None for a constant delay.
        seed: the case's seed.
        error: why the run stopped early, or None when it ran to the end.
        samples: logged samples.
        target_mm: the tip target (mm) of a step case, else None.
        metrics: deterministic figures (units in the names), in the order computed.
        controller_stats: the controller's deterministic counters.
        timing: wall-clock figures: the step-time metrics, the controller's timing stats
            (``stats_<name>``) and ``wall_time_s`` of the run.
    """

    controller: str
    registry_name: str
    delay_ms: float
    error: str | None
    samples: int
    target_mm: tuple[float, float, float] | None = None
    scenario: str | None = None
    seed: int | None = None
    metrics: Mapping[str, float] = field(default_factory=dict)
    controller_stats: Mapping[str, float] = field(default_factory=dict)
    timing: Mapping[str, float] = field(default_factory=dict)

    @property
    def condition(self) -> str:
        """The scenario's name, or the constant delay as ``"<delay>ms"``."""
        return self.scenario or f"{self.delay_ms:g}ms"

    @property
    def complete(self) -> bool:
        """The run went to its end (a case that stopped early gets no table row)."""
        return self.error is None

    @property
    def controller_timing(self) -> dict[str, float]:
        """The controller's own timing stats, under the names the controller gave them."""
        n = len(STATS_PREFIX)
        return {k[n:]: v for k, v in self.timing.items() if k.startswith(STATS_PREFIX)}

    def deterministic(self) -> dict[str, Any]:
        """The record written to ``results.json`` (key order fixed)."""
        row: dict[str, Any] = {
            "controller": self.controller,
            "registry_name": self.registry_name,
            "delay_ms": self.delay_ms,
            "scenario": self.scenario,
            "seed": self.seed,
            "error": self.error,
            "samples": self.samples,
        }
        if self.target_mm is not None:
            row["target_mm"] = list(self.target_mm)
        row.update(self.metrics)
        row["controller_stats"] = dict(self.controller_stats)
        return row

    def to_record(self) -> dict[str, Any]:
        """Everything, as plain data (the stored run file; :meth:`from_record` inverts it)."""
        return {**self.deterministic(), "timing": dict(self.timing)}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> CaseResult:
        """Rebuild from :meth:`to_record` output (stored files: NaN comes back as None)."""
        fixed = {
            "controller",
            "registry_name",
            "delay_ms",
            "scenario",
            "seed",
            "error",
            "samples",
            "target_mm",
            "controller_stats",
            "timing",
        }
        target = record.get("target_mm")
        return cls(
            controller=record["controller"],
            registry_name=record["registry_name"],
            delay_ms=float(record["delay_ms"]),
            error=record["error"],
            samples=int(record["samples"]),
            target_mm=None if target is None else tuple(float(v) for v in target),  # type: ignore[arg-type]
            scenario=record.get("scenario"),
            seed=None if record.get("seed") is None else int(record["seed"]),
            metrics={k: v for k, v in record.items() if k not in fixed},
            controller_stats=dict(record.get("controller_stats") or {}),
            timing=dict(record.get("timing") or {}),
        )

    def get(self, key: str, default: Any = None) -> Any:
        """A figure by name: a metric, a fixed field, or a timing."""
        if key in self.metrics:
            return self.metrics[key]
        if key in self.timing:
            return self.timing[key]
        return getattr(self, key, default)

    def __getitem__(self, key: str) -> Any:
        value = self.get(key, KeyError)
        if value is KeyError:
            raise KeyError(key)
        return value


def split_metrics(figures: Mapping[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """(deterministic, timing) parts of metric figures, by :data:`TIMING_METRICS`."""
    det = {k: v for k, v in figures.items() if k not in TIMING_METRICS}
    timing = {k: v for k, v in figures.items() if k in TIMING_METRICS}
    return det, timing


def split_stats(
    stats: Mapping[str, float], timing_names: frozenset[str]
) -> tuple[dict[str, float], dict[str, float]]:
    """(deterministic counters, timing stats as ``stats_<name>``) of a controller's stats."""
    det = {k: float(v) for k, v in stats.items() if k not in timing_names}
    timing = {STATS_PREFIX + k: float(v) for k, v in stats.items() if k in timing_names}
    return det, timing
