"""Tuning definitions: a TOML file -> :class:`TuningDefinition` (see ``experiments/tune_pid.toml``).

Layout::

    name = "tune_pid"          # the study's default name
    trials = 100               # trials a run adds unless --trials says otherwise
    [protocol]                 # the experiment schema (plant, loop, reference, delays_ms, ...)
    seeds = [0]                # plus the noise seeds every delay is run at
    [controller]               # the registry name, the label of best.toml's block, fixed settings
    [space.kp]                 # one table per tuned setting: low/high (log, int) or choices
    [objective]                # metric of each case, aggregated over the cases; minimised
    [search]                   # sampler, pruner, seed

Every key is checked (unknown keys, wrong types, ranges) and errors name the key and its line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from needlebot.controllers.registry import SearchParam
from needlebot.core.checks import bounds, check_fields
from needlebot.core.config import ConfigError, TomlDocument, build, load_toml
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_TRIALS
from needlebot.tuning.protocol import Protocol, load_protocol

Aggregate = Literal["mean", "median", "p95", "max"]
SamplerName = Literal["tpe", "cmaes", "gp", "random"]
PrunerName = Literal["wilcoxon", "none"]

#: Keys of one ``[space.NAME]`` table.
SPACE_KEYS = ("low", "high", "log", "int", "choices")


@dataclass(frozen=True)
class ControllerChoice:
    """The controller to tune.

    Attributes:
        name: its registry name (``needlebot.controllers.registry``).
        label: the label of the ``[[controllers]]`` block in best.toml; default ``<name>-tuned``.
        settings: fixed settings (not tuned), applied to every trial and to the baseline.
    """

    name: str
    label: str = ""
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def block_label(self) -> str:
        return self.label or f"{self.name}-tuned"


@dataclass(frozen=True)
class Objective:
    """What a trial minimises: ``aggregate`` of ``metric`` over the protocol's cases.

    Attributes:
        metric: a case metric, e.g. ``ya_error_std_cm`` (the y_a error std, cm).
        aggregate: ``mean``, ``median``, ``p95`` (95th percentile, linear interpolation) or
            ``max`` over the cases.
    """

    metric: str = "ya_error_std_cm"
    aggregate: Aggregate = "mean"

    def describe(self, n_cases: int) -> str:
        """The objective in words, e.g. ``mean of ya_error_std_cm over 4 cases (minimised)``."""
        cases = "case" if n_cases == 1 else "cases"
        return f"{self.aggregate} of {self.metric} over {n_cases} {cases} (minimised)"


@dataclass(frozen=True)
class Search:
    """How the study searches.

    Attributes:
        sampler: ``tpe`` (default), ``cmaes``, ``gp`` (needs PyTorch) or ``random``.
        pruner: ``wilcoxon`` (each case is reported as one step; a trial stops once it is
            significantly worse than the best trial on the cases run so far) or ``none``.
        p_threshold: the Wilcoxon pruner's p-value threshold, in (0, 1).
        startup_trials: trials sampled at random before the model-based samplers start.
        seed: seeds the sampler and each trial's case order.
        heartbeat_s: RDB storages: heartbeat interval (s) after which, twice missed, a trial of
            a killed worker is marked failed.
    """

    sampler: SamplerName = "tpe"
    pruner: PrunerName = "wilcoxon"
    p_threshold: float = field(
        default=0.1, metadata=bounds(0.0, 1.0, low_open=True, high_open=True)
    )
    startup_trials: int = field(default=10, metadata=bounds(0, MAX_TRIALS, integer=True))
    seed: int = field(default=0, metadata=bounds(0, math.inf, integer=True))
    heartbeat_s: int = field(default=10, metadata=bounds(1, 3600, "s", integer=True))

    def __post_init__(self) -> None:
        check_fields(self, "search")


@dataclass(frozen=True)
class _Header:
    """The definition's top-level scalars and the tables read with ``config.build``."""

    name: str
    controller: ControllerChoice
    description: str = ""
    trials: int = field(default=100, metadata=bounds(1, MAX_TRIALS, integer=True))
    objective: Objective = field(default_factory=Objective)
    search: Search = field(default_factory=Search)

    def __post_init__(self) -> None:
        check_fields(self, "")


@dataclass(frozen=True)
class TuningDefinition:
    """A whole tuning definition (see the module docstring for the file layout)."""

    name: str
    description: str
    trials: int
    protocol: Protocol
    controller: ControllerChoice
    space: Mapping[str, SearchParam]
    objective: Objective
    search: Search
    source: str = "<dict>"


def load_definition(path: str | Path) -> TuningDefinition:
    """Read and check a tuning file (errors name the key and its line).

    Raises:
        UserError: a missing file, invalid TOML, an unknown key, a wrong type or value.
    """
    try:
        doc = load_toml(path)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    return definition_from_document(doc)


def definition_from_document(doc: TomlDocument) -> TuningDefinition:
    """A :class:`TuningDefinition` from a parsed TOML document."""
    data = dict(doc.data)
    protocol_table = data.pop("protocol", {})
    space_table = data.pop("space", None)
    if "search" not in data:
        data["search"] = {}
    try:
        header = build(_Header, data, source=doc.path, lines=doc.lines)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    if not isinstance(protocol_table, dict):
        raise UserError(_where(doc, "protocol") + "'protocol' must be a table")
    protocol = load_protocol(protocol_table, source=doc.path, lines=doc.lines)
    space = parse_space(space_table, doc)
    return TuningDefinition(
        name=header.name,
        description=header.description,
        trials=header.trials,
        protocol=protocol,
        controller=header.controller,
        space=space,
        objective=header.objective,
        search=header.search,
        source=doc.path,
    )


def parse_space(table: Any, doc: TomlDocument) -> dict[str, SearchParam]:
    """``[space.NAME]`` tables -> {setting: SearchParam}; None (no table): empty (the
    controller's declared default space is used)."""
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise UserError(_where(doc, "space") + "'space' must be a table of [space.SETTING] tables")
    out: dict[str, SearchParam] = {}
    for name, entry in table.items():
        key = f"space.{name}"
        if not isinstance(entry, dict):
            raise UserError(_where(doc, key) + f"'{key}' must be a table (low, high or choices)")
        unknown = sorted(set(entry) - set(SPACE_KEYS))
        if unknown:
            raise UserError(
                _where(doc, f"{key}.{unknown[0]}")
                + f"unknown key '{key}.{unknown[0]}'; valid: {', '.join(SPACE_KEYS)}"
            )
        out[name] = _search_param(entry, key, doc)
    return out


def _search_param(entry: dict[str, Any], key: str, doc: TomlDocument) -> SearchParam:
    for flag in ("log", "int"):
        if flag in entry and not isinstance(entry[flag], bool):
            raise UserError(_where(doc, f"{key}.{flag}") + f"'{key}.{flag}' must be true or false")
    for bound in ("low", "high"):
        v = entry.get(bound)
        if v is not None and (
            isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
        ):
            raise UserError(
                _where(doc, f"{key}.{bound}")
                + f"'{key}.{bound}' must be a finite number, got {v!r}"
            )
    choices = entry.get("choices", [])
    if not isinstance(choices, list):
        raise UserError(_where(doc, f"{key}.choices") + f"'{key}.choices' must be a list")
    if "choices" in entry and not choices:
        raise UserError(_where(doc, f"{key}.choices") + f"'{key}.choices' is empty")
    if entry.get("int") and any(
        isinstance(entry.get(b), float) and not float(entry[b]).is_integer()
        for b in ("low", "high")
    ):
        raise UserError(_where(doc, key) + f"'{key}': int = true needs whole low and high")
    try:
        return SearchParam(
            low=entry.get("low"),
            high=entry.get("high"),
            log=bool(entry.get("log", False)),
            integer=bool(entry.get("int", False)),
            choices=tuple(choices),
        )
    except UserError as exc:
        raise UserError(_where(doc, key) + f"'{key}': {exc}") from None


def _where(doc: TomlDocument, key: str) -> str:
    line = doc.line(key)
    return f"{doc.path}:{line}: " if line is not None else f"{doc.path}: "
