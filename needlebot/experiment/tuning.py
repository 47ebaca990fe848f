"""Tune controllers on the physics before the runs: a coordinate search over the settings a
controller declares tunable (``registry.info(name).search_space``).

Each setting in turn is multiplied and divided by a factor (kept inside its declared range); an
improvement is kept and the same direction tried again; when a whole sweep brings nothing, the
factor is square-rooted, until it is below ``min_factor`` or ``max_evaluations`` runs were
spent. The cost is the RMS block tracking error (m) over the four axes at delay 0.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needlebot import atomic
from needlebot.arx import PlantModel
from needlebot.config import build, stable_hash, to_dict
from needlebot.controllers import registry
from needlebot.controllers.registry import SearchParam
from needlebot.errors import UserError
from needlebot.experiment.assemble import run_case
from needlebot.experiment.spec import Case, ControllerSpec, ExperimentConfig, first_target
from needlebot.kinematics import AXIS_NAMES

TUNING_FILE = "tuning.json"
#: Runs spent on one controller at most.
MAX_EVALUATIONS = 40
#: Value probed for a setting at 0 whose range does not start above 0.
ZERO_PROBE = 1.0


@dataclass
class SearchResult:
    """The best settings found, their cost and every evaluation (settings, cost)."""

    settings: Any
    cost: float
    history: list[tuple[dict[str, float], float]]


def coordinate_search(
    cost: Callable[[Any], float],
    start: Any,
    space: Mapping[str, SearchParam],
    factor: float = 2.0,
    min_factor: float = 1.05,
    max_evaluations: int = 200,
) -> SearchResult:
    """Minimise ``cost(settings)`` over the numeric settings of ``space``, from ``start`` (a
    frozen settings dataclass). A failed or unstable run should return ``inf``."""
    if factor <= 1 or min_factor <= 1:
        raise ValueError("factor and min_factor must be > 1")
    names = [n for n, p in space.items() if not p.choices]
    best = start
    history: list[tuple[dict[str, float], float]] = []

    def evaluate(cand: Any) -> float:
        try:
            c = float(cost(cand))
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            c = math.inf
        if not math.isfinite(c):
            c = math.inf
        history.append(({n: getattr(cand, n) for n in names}, c))
        return c

    def clip(p: SearchParam, v: float) -> float:
        assert p.low is not None and p.high is not None
        return min(max(v, p.low), p.high)

    best_cost = evaluate(best)
    while factor >= min_factor and len(history) < max_evaluations:
        improved = False
        for n in names:
            p = space[n]
            value = getattr(best, n)
            if value > 0:
                candidates = [clip(p, value * factor), clip(p, value / factor)]
                if not p.log and p.low is not None and p.low <= 0:
                    candidates.append(0.0)
            else:
                candidates = [clip(p, p.low if p.low and p.low > 0 else ZERO_PROBE)]
            for c in candidates:
                if len(history) >= max_evaluations:
                    break
                if c == value:
                    continue
                cand = dataclasses.replace(best, **{n: int(round(c)) if p.integer else c})
                cand_cost = evaluate(cand)
                if cand_cost < best_cost:
                    best, best_cost, improved = cand, cand_cost, True
                    break
        if not improved:
            factor = math.sqrt(factor)
    return SearchResult(best, best_cost, history)


def tunable_info(spec: ControllerSpec) -> registry.ControllerInfo:
    """The registration of a controller marked ``tune``; an error when it declares nothing to
    tune or no settings type."""
    info = registry.info(spec.registry_name)
    if not info.search_space or info.settings_type is None:
        raise UserError(
            f"controller {spec.label!r}: tune = true, but controller {spec.registry_name!r} "
            "declares no search space and settings type (registry.register(..., "
            "settings_type=..., search_space=...))"
        )
    return info


def _key(cfg: ExperimentConfig, model: PlantModel | None) -> str:
    plain = to_dict(cfg)
    for unused in ("jobs", "description", "video", "name", "authors_reference"):
        plain.pop(unused, None)
    return stable_hash({"config": plain, "model": model.to_dict() if model else None})


def _stored(path: Path, key: str, log: Callable[[str], None]) -> dict[str, dict] | None:
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        if stored.get("key") != key:
            return None
        return {label: dict(entry["settings"]) for label, entry in stored["controllers"].items()}
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        log(f"warning: cannot read {path} ({type(exc).__name__}: {exc}); tuning again")
        return None


def tune(
    cfg: ExperimentConfig,
    model: PlantModel | None,
    out_dir: Path,
    resume: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, dict]:
    """Tune the controllers marked ``tune`` on the physics at delay 0.

    Returns {label: tuned settings}; the whole search goes to ``out_dir/tuning.json``.
    """
    specs = [s for s in cfg.controllers if s.tune]
    if not specs:
        return {}
    path = Path(out_dir) / TUNING_FILE
    key = _key(cfg, model)
    if resume:
        stored = _stored(path, key, log)
        if stored is not None:
            log("tuning: reusing the settings tuned before")
            return stored
    tuned: dict[str, dict] = {}
    record: dict[str, Any] = {}
    for spec in specs:
        info = tunable_info(spec)
        assert info.settings_type is not None
        names = list(info.search_space)
        log(
            f"tuning {spec.label}: coordinate search on {', '.join(names)} against the physics "
            "(delay 0) ..."
        )
        start: Any = build(info.settings_type, spec.settings, source=f"controller {spec.label!r}")

        def cost(settings: Any, spec: ControllerSpec = spec) -> float:
            full = {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)}
            result, _ = run_case(
                cfg, Case(spec.label, 0.0, first_target(cfg)), model, {spec.label: full}
            )
            if result.error:
                return math.inf
            rms = [result.metrics[f"{a}_rms_mm"] for a in AXIS_NAMES]
            return float(np.sqrt(np.mean(np.square(rms))) * 1e-3)

        found = coordinate_search(cost, start, info.search_space, max_evaluations=MAX_EVALUATIONS)
        values = {n: getattr(found.settings, n) for n in names}
        tuned[spec.label] = values
        record[spec.label] = {
            "settings": values,
            "cost_rms_m": found.cost,
            "start": {n: getattr(start, n) for n in names},
            "history": [{"settings": g, "cost_rms_m": c} for g, c in found.history],
        }
        shown = ", ".join(f"{n} = {v:.4g}" for n, v in values.items())
        log(
            f"  {spec.label}: {shown} (RMS block error {found.cost * 1e3:.4f} mm, "
            f"{len(found.history)} runs)"
        )
    atomic.write_json(path, {"key": key, "controllers": record})
    return tuned
