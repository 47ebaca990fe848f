"""The search space: checked against the controller's declared capabilities, then sampled.

What a controller can be tuned on is read from ``registry.info(name)``: its ``settings_type``
(a dataclass whose fields are the settings that exist) and its default ``search_space``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna

from needlebot.controllers.registry import ControllerInfo, SearchParam
from needlebot.core.errors import UserError


def resolve_space(space: Mapping[str, SearchParam], info: ControllerInfo) -> dict[str, SearchParam]:
    """The definition's space, or the controller's declared default when it gives none.

    Raises:
        UserError: no space at all, or a setting the controller's settings type does not have.
    """
    chosen = dict(space) if space else dict(info.search_space)
    if not chosen:
        raise UserError(
            f"controller {info.name!r} declares no default search space; "
            "give one [space.SETTING] table per setting to tune"
        )
    check_setting_names(chosen, info, what="space")
    return chosen


def check_setting_names(names: Mapping[str, Any], info: ControllerInfo, what: str) -> None:
    """Fail when the controller declares a settings type and ``names`` has a key outside it.

    (A controller without a declared settings type is checked by building it once.)
    """
    if info.settings_type is None or not dataclasses.is_dataclass(info.settings_type):
        return
    valid = sorted(f.name for f in dataclasses.fields(info.settings_type))
    unknown = sorted(set(names) - set(valid))
    if unknown:
        raise UserError(
            f"{what}: controller {info.name!r} has no setting {unknown[0]!r}; "
            f"valid: {', '.join(valid)}"
        )


def corner_settings(space: Mapping[str, SearchParam]) -> list[dict[str, Any]]:
    """Settings at the space's lower and upper corners (first and last choice), used to build
    the controller once with each before any trial runs."""
    low = {k: p.choices[0] if p.choices else _value(p, p.low) for k, p in space.items()}
    high = {k: p.choices[-1] if p.choices else _value(p, p.high) for k, p in space.items()}
    return [low, high]


def _value(p: SearchParam, v: float | None) -> Any:
    assert v is not None  # SearchParam guarantees low/high without choices
    return int(v) if p.integer else float(v)


def suggest(trial: optuna.trial.Trial, space: Mapping[str, SearchParam]) -> dict[str, Any]:
    """One trial's settings, {setting: value}, in the space's order."""
    out: dict[str, Any] = {}
    for name, p in space.items():
        if p.choices:
            out[name] = trial.suggest_categorical(name, list(p.choices))
        elif p.integer:
            assert p.low is not None and p.high is not None
            out[name] = trial.suggest_int(name, int(p.low), int(p.high), log=p.log)
        else:
            assert p.low is not None and p.high is not None
            out[name] = trial.suggest_float(name, float(p.low), float(p.high), log=p.log)
    return out


def describe_space(space: Mapping[str, SearchParam]) -> dict[str, dict[str, Any]]:
    """The space as plain data (for study.json and the definition's hash)."""
    out: dict[str, dict[str, Any]] = {}
    for name, p in space.items():
        if p.choices:
            out[name] = {"choices": list(p.choices)}
        else:
            out[name] = {"low": p.low, "high": p.high, "log": p.log, "int": p.integer}
    return out
