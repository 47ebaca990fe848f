"""Experiment files: TOML loaded into typed, nested, frozen dataclasses.

>>> doc = load_toml("experiments/paper_table1.toml")
>>> cfg = build(ExperimentConfig, doc.data, source=doc.path, lines=doc.lines)

``build`` checks every key and value against the dataclass's type hints and raises
:class:`ConfigError` naming the file, the dotted key and its line, e.g.
``experiments/x.toml:12: unknown key 'plant.leed_m_per_rev' (did you mean 'lead_m_per_rev'?)``.

Key paths are dotted, with array elements indexed: ``plant.lead_m_per_rev``, ``runs[2].delay_ms``.
A key that is not a bare TOML key (letters, digits, ``_``, ``-``) is written quoted: ``a."b.c"``.

Supported field types: nested dataclasses, ``bool``, ``int`` (bool and float rejected), ``float``
(int accepted and converted), ``str``, ``pathlib.Path`` (from a string), ``Literal[...]``,
``X | None``, other unions (first arm that fits), ``tuple[X, ...]``, ``tuple[X, Y]``,
``list[X]``, ``Sequence[X]`` (built as a tuple), ``dict[str, X]`` / ``Mapping[str, X]``, and
``Any`` (passed through untouched: free-form settings).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import difflib
import enum
import hashlib
import json
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

import numpy as np

from needlebot.core.checks import BoundError
from needlebot.core.tomllines import (
    ConfigError,
    TomlDocument,
    index_lines,
    key_path,
    load_toml,
    lookup_line,
)

T = TypeVar("T")

#: Longest value text quoted in an error message before it is cut.
_MAX_VALUE_REPR = 60
#: Similarity cutoff (difflib ratio) for "did you mean" suggestions.
_SUGGEST_CUTOFF = 0.6


# --------------------------------------------------------------------------------------------
# Building dataclasses
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Ctx:
    source: str
    lines: Mapping[str, int] | None

    def error(self, path: str, message: str) -> ConfigError:
        return ConfigError(self.source, path, lookup_line(self.lines, path), message)


def build(
    cls: type[T],
    data: Mapping[str, Any],
    *,
    source: str | Path = "<dict>",
    lines: Mapping[str, int] | None = None,
    prefix: str = "",
) -> T:
    """Construct dataclass ``cls`` from ``data`` (a TOML table), checking keys and types.

    Args:
        cls: a dataclass type (``from __future__ import annotations`` is fine).
        data: the table, e.g. ``TomlDocument.data`` or a sub-table of it.
        source: file name for error messages.
        lines: key path -> line map (``TomlDocument.lines``) for error messages.
        prefix: key path of ``data`` inside the document (e.g. ``"plant"``), so that messages
            and line look-ups use full paths.

    Raises:
        ConfigError: unknown or missing key, wrong type, or a ``ValueError`` raised by the
            dataclass itself (``__post_init__``), each naming the key and its line.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"build() needs a dataclass type, got {cls!r}")
    return _build_dataclass(cls, data, prefix, _Ctx(str(source), lines))


def load_config(cls: type[T], path: str | Path) -> T:
    """``load_toml`` then ``build`` the whole document as ``cls``."""
    doc = load_toml(path)
    return build(cls, doc.data, source=doc.path, lines=doc.lines)


def _type_hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except NameError as exc:  # a forward reference that cannot be resolved: a programming error
        raise TypeError(f"cannot resolve the type hints of {cls.__qualname__}: {exc}") from exc


def _build_dataclass(cls: type, data: Any, path: str, ctx: _Ctx) -> Any:
    if not isinstance(data, Mapping):
        what = f"'{path}'" if path else "the document"
        raise ctx.error(path, f"{what} must be a table, got {_describe_value(data)}")
    hints = _type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = [f.name for f in fields]
    for key in data:
        if key not in names:
            sub = key_path(path, str(key))
            close = difflib.get_close_matches(str(key), names, n=1, cutoff=_SUGGEST_CUTOFF)
            hint = f"did you mean '{close[0]}'?" if close else f"valid keys: {', '.join(names)}"
            raise ctx.error(sub, f"unknown key '{sub}' ({hint})")
    kwargs: dict[str, Any] = {}
    for f in fields:
        sub = key_path(path, f.name)
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ctx.error(sub, f"missing required key '{sub}'")
            continue
        kwargs[f.name] = _convert(hints[f.name], data[f.name], sub, ctx)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:
        # a check that names its key (``exc.key``, relative to ``cls``) points at that key's line
        key = getattr(exc, "key", None)
        at = path
        for part in key.split(".") if isinstance(key, str) and key else ():
            at = key_path(at, part)
        if at != path:
            message = exc.message_at(at) if isinstance(exc, BoundError) else str(exc)
            raise ctx.error(at, message) from exc
        what = f"'{path}'" if path else "the document"
        raise ctx.error(path, f"invalid {what}: {exc}") from exc


def _is_union(origin: Any) -> bool:
    return origin is Union or origin is types.UnionType


def _convert(tp: Any, value: Any, path: str, ctx: _Ctx) -> Any:
    """Check ``value`` against type ``tp`` and return it converted (tuples, floats, ...)."""
    if tp is Any or tp is object:
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build_dataclass(tp, value, path, ctx)
    origin = get_origin(tp)
    args = get_args(tp)
    if _is_union(origin):
        return _convert_union(tp, args, value, path, ctx)
    if origin is Literal:
        return _convert_literal(args, value, path, ctx)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif isinstance(tp, type) and issubclass(tp, PurePath):
        if isinstance(value, (str, PurePath)):
            return tp(value)
    elif isinstance(tp, type) and issubclass(tp, enum.Enum):
        for member in tp:
            if value == member.value or value == member.name:
                return member
        choices = ", ".join(repr(m.value) for m in tp)
        raise ctx.error(path, f"'{path}' must be one of {choices}, got {_describe_value(value)}")
    elif tp in (tuple, list) or origin in (tuple, list, Sequence):
        if isinstance(value, (list, tuple)):
            return _convert_sequence(tp, origin or tp, args, value, path, ctx)
    elif tp in (dict, Mapping) or origin in (dict, Mapping):
        if isinstance(value, Mapping):
            value_tp = args[1] if len(args) == 2 else Any
            return {
                str(k): _convert(value_tp, v, key_path(path, str(k)), ctx) for k, v in value.items()
            }
    elif isinstance(tp, type):
        if isinstance(value, tp):
            return value
    else:
        raise TypeError(f"config field '{path}' has an unsupported type {tp!r}")
    raise ctx.error(path, f"'{path}' must be {_describe_type(tp)}, got {_describe_value(value)}")


def _convert_union(tp: Any, args: tuple, value: Any, path: str, ctx: _Ctx) -> Any:
    if value is None and type(None) in args:
        return None
    arms = [a for a in args if a is not type(None)]
    if len(arms) == 1:
        return _convert(arms[0], value, path, ctx)
    errors: list[ConfigError] = []
    for arm in arms:
        try:
            return _convert(arm, value, path, ctx)
        except ConfigError as exc:
            errors.append(exc)
    # a table that failed inside a dataclass arm has a more useful message than "must be X or Y"
    for err in errors:
        if isinstance(value, Mapping) and err.key != path:
            raise err
    raise ctx.error(path, f"'{path}' must be {_describe_type(tp)}, got {_describe_value(value)}")


def _convert_literal(args: tuple, value: Any, path: str, ctx: _Ctx) -> Any:
    for choice in args:
        if type(value) is type(choice) and value == choice:
            return choice
        if (
            isinstance(choice, float)
            and isinstance(value, int)
            and not isinstance(value, bool)
            and value == choice
        ):
            return choice
    choices = ", ".join(_quote(a) for a in args)
    message = f"'{path}' must be one of {choices}, got {_describe_value(value)}"
    if isinstance(value, str):
        strings = [a for a in args if isinstance(a, str)]
        close = difflib.get_close_matches(value, strings, n=1, cutoff=_SUGGEST_CUTOFF)
        if close:
            message += f" (did you mean '{close[0]}'?)"
    raise ctx.error(path, message)


def _convert_sequence(
    tp: Any, origin: Any, args: tuple, value: Sequence, path: str, ctx: _Ctx
) -> Any:
    if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
        if len(value) != len(args):
            raise ctx.error(
                path, f"'{path}' must be an array of {len(args)} items, got {len(value)}"
            )
        item_types = list(args)
    else:
        item_types = [args[0] if args else Any] * len(value)
    items = [
        _convert(t, v, key_path(path, i), ctx)
        for i, (t, v) in enumerate(zip(item_types, value, strict=True))
    ]
    return items if origin is list else tuple(items)


def _quote(v: Any) -> str:
    return f"'{v}'" if isinstance(v, str) else repr(v)


_TYPE_NAMES: dict[Any, str] = {
    bool: "a boolean (true or false)",
    int: "an integer",
    float: "a float",
    str: "a string",
}
_ITEM_NAMES: dict[Any, str] = {bool: "booleans", int: "integers", float: "floats", str: "strings"}


def _describe_type(tp: Any) -> str:
    if tp in _TYPE_NAMES:
        return _TYPE_NAMES[tp]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return "a table"
    if isinstance(tp, type) and issubclass(tp, PurePath):
        return "a string (a path)"
    origin, args = get_origin(tp), get_args(tp)
    if _is_union(origin):
        arms = [a for a in args if a is not type(None)]
        return " or ".join(_describe_type(a) for a in arms)
    if origin is Literal:
        return "one of " + ", ".join(_quote(a) for a in args)
    if tp in (tuple, list) or origin in (tuple, list, Sequence):
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            return f"an array of {len(args)} items"
        if args and args[0] in _ITEM_NAMES:
            return f"an array of {_ITEM_NAMES[args[0]]}"
        return "an array"
    if tp in (dict, Mapping) or origin in (dict, Mapping):
        return "a table"
    return f"a {getattr(tp, '__name__', tp)}"


def _describe_value(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return f"boolean {str(v).lower()}"
    if isinstance(v, int):
        return f"integer {v}"
    if isinstance(v, float):
        return f"float {v!r}"
    if isinstance(v, str):
        text = v if len(v) <= _MAX_VALUE_REPR else v[:_MAX_VALUE_REPR] + "..."
        return f"string {text!r}"
    if isinstance(v, (list, tuple)):
        text = repr(list(v))
        if len(text) > _MAX_VALUE_REPR:
            text = text[:_MAX_VALUE_REPR] + "...]"
        return f"array {text}"
    if isinstance(v, Mapping):
        keys = ", ".join(f"'{k}'" for k in v)
        return f"table with keys {keys}" if v else "empty table"
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return f"datetime {v.isoformat()}"
    return f"{type(v).__name__} {v!r}"


# --------------------------------------------------------------------------------------------
# Back to plain data, and hashing
# --------------------------------------------------------------------------------------------


def to_plain(obj: Any) -> Any:
    """Convert a config object to JSON-like plain data.

    Dataclasses (their ``init`` fields) and mappings become dicts, tuples and lists become
    lists, paths strings, enums their values, numpy scalars/arrays Python numbers/lists,
    dates ISO strings. Floats are kept as they are (NaN included).

    Raises:
        TypeError: an object of another type.
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if isinstance(obj, Mapping):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, enum.Enum):
        return to_plain(obj.value)
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (_dt.datetime, _dt.date, _dt.time)):
        return obj.isoformat()
    raise TypeError(f"cannot convert {type(obj).__name__} to plain data: {obj!r}")


def to_dict(obj: Any) -> dict[str, Any]:
    """A dataclass instance as a plain dict (for writing the config used next to results).

    ``build(type(obj), to_dict(obj)) == obj`` for configs built by :func:`build`.
    """
    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        raise TypeError(f"to_dict() needs a dataclass instance, got {type(obj).__name__}")
    return to_plain(obj)


def canonical_json(obj: Any) -> str:
    """Compact JSON of ``to_plain(obj)`` with sorted keys: equal configs give equal text."""
    plain = to_plain(obj)
    return json.dumps(
        plain, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=True
    )


def stable_hash(obj: Any) -> str:
    """SHA-256 hex digest of :func:`canonical_json` — stable across processes and runs.

    A dataclass and its :func:`to_dict` hash alike (class names are not part of the hash).
    NaN is hashed as NaN; -0.0 and 0.0 differ, as do 1 and 1.0.
    """
    return hashlib.sha256(canonical_json(obj).encode("ascii")).hexdigest()


__all__ = [
    "ConfigError",
    "TomlDocument",
    "build",
    "canonical_json",
    "index_lines",
    "key_path",
    "load_config",
    "load_toml",
    "stable_hash",
    "to_dict",
    "to_plain",
]
