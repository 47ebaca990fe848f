"""The one checker of numeric settings: ranges and units declared next to each setting.

A dataclass declares each numeric field's range in its metadata and checks them all in
``__post_init__``::

    @dataclass(frozen=True)
    class Timing:
        delay_ms: float = field(default=0.0, metadata=bounds(0, MAX_DELAY_MS, "ms"))
        gain: float = field(default=0.5, metadata=bounds(0, 1, low_open=True))

        def __post_init__(self) -> None:
            check_fields(self, "timing")

A value outside its range raises :class:`BoundError`, a :class:`~needlebot.core.errors.UserError`
whose ``key`` is the field's name, so that :func:`needlebot.core.config.build` points at the
key's line in the file and names the key's full dotted path. Tuples (and tuples of tuples) are
checked item by item; None (an optional setting left out) is not checked. NaN is never accepted;
an infinite value only when the bound itself is infinite.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from needlebot.core.errors import UserError

_METADATA_KEY = "needlebot.bounds"


@dataclass(frozen=True)
class Bound:
    """The range of one numeric setting: ``low``..``high`` in ``unit`` (either end may be
    excluded); ``integer``: whole numbers only."""

    low: float
    high: float
    unit: str = ""
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def accepts(self, value: float) -> bool:
        if math.isnan(value) or (math.isinf(value) and value not in (self.low, self.high)):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    @property
    def closed(self) -> bool:
        """Both ends finite and included: the range reads ``low..high``."""
        finite = math.isfinite(self.low) and math.isfinite(self.high)
        return finite and not (self.low_open or self.high_open)

    def describe(self) -> str:
        """The range as text, e.g. ``0..1000 ms``, ``> 0 and <= 1``, ``>= 0 s``."""
        unit = f" {self.unit}" if self.unit else ""
        lo_op = ">" if self.low_open else ">="
        hi_op = "<" if self.high_open else "<="
        if math.isinf(self.high) and not math.isinf(self.low):
            return f"{lo_op} {self.low:g}{unit}"
        if self.low_open or self.high_open:
            return f"{lo_op} {self.low:g} and {hi_op} {self.high:g}{unit}"
        return f"{self.low:g}..{self.high:g}{unit}"


def bounds(
    low: float,
    high: float = math.inf,
    unit: str = "",
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> dict[str, Bound]:
    """Field metadata declaring a setting's range (``field(default=..., metadata=bounds(...))``)."""
    if not low <= high:
        raise ValueError(f"bounds({low}, {high}): low must not exceed high")
    return {_METADATA_KEY: Bound(float(low), float(high), unit, low_open, high_open, integer)}


def field_bound(f: dataclasses.Field) -> Bound | None:
    """The :class:`Bound` a dataclass field declares, or None."""
    metadata: Mapping[str, Any] = f.metadata
    return metadata.get(_METADATA_KEY)


class BoundError(UserError):
    """A setting outside its declared range.

    Attributes:
        key: the field's name (relative to the dataclass checked).
        value: the offending number.
        bound: its range.
    """

    def __init__(
        self, where: str, key: str, value: Any, bound: Bound | None, index: str = ""
    ) -> None:
        self.key = key
        self.value = value
        self.bound = bound
        self.index = index
        super().__init__(self.message_at(f"{where}.{key}" if where else key))

    def message_at(self, path: str) -> str:
        """The message naming the setting by ``path`` (e.g. the dotted key in a file); an item
        of an array setting is named with its index (``delays_ms[1]``)."""
        path += self.index
        if self.bound is None:
            return f"{path} must be a finite number, got {self.value!r}"
        need = self.bound.describe()
        if _is_number(self.value) and not math.isfinite(self.value):
            return f"{path} = {self.value!r} is not finite; need {need}"
        if self.bound.integer and _is_number(self.value) and self.value != int(self.value):
            return f"{path} = {self.value!r} must be a whole number in {need}"
        if self.bound.closed:
            return f"{path} = {self.value!r} is outside {need}"
        return f"{path} = {self.value!r} must be {need}"


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_value(where: str, key: str, value: Any, bound: Bound, index: str = "") -> None:
    if value is None:
        return
    if isinstance(value, (tuple, list)):
        for i, item in enumerate(value):
            _check_value(where, key, item, bound, f"{index}[{i}]")
        return
    if not _is_number(value):
        raise BoundError(where, key, value, None, index)
    if not bound.accepts(float(value)) or (bound.integer and value != int(value)):
        raise BoundError(where, key, value, bound, index)


def check_fields(obj: Any, where: str | None = None) -> None:
    """Check every field of dataclass instance ``obj`` that declares :func:`bounds`.

    ``where`` names the object in messages (``"drive"`` gives ``drive.backlash_m = ...``);
    default: its class name.

    Raises:
        BoundError: the first field out of range, naming it, its value and its range.
    """
    prefix = type(obj).__name__ if where is None else where
    for f in dataclasses.fields(obj):
        bound = field_bound(f)
        if bound is not None:
            _check_value(prefix, f.name, getattr(obj, f.name), bound)


def declared_bounds(cls: type) -> dict[str, Bound]:
    """Field name -> :class:`Bound` of every bounded field of dataclass ``cls``."""
    return {f.name: b for f in dataclasses.fields(cls) if (b := field_bound(f)) is not None}


def check_range(what: str, value: Any, low: float, high: float) -> None:
    """Refuse ``value`` unless it is a finite number in ``low..high``; ``what`` names it in the
    message. For values that are not dataclass fields (a command-line number, a computed one)."""
    _check_value("", what, value, Bound(float(low), float(high)))


def whole_steps(value_s: float, step_s: float, what: str, allow_zero: bool = False) -> int:
    """``value_s`` as a whole number of ``step_s`` steps (s), e.g. the control period in physics
    steps; refuses a value that is not (within 1e-6 of a step), or 0 unless ``allow_zero``.

    Raises:
        UserError: naming ``what``, the value and the step, in ms.
    """
    steps = value_s / step_s
    n = int(round(steps)) if math.isfinite(steps) else -1
    if n < 0 or abs(steps - n) > 1e-6 or (n == 0 and not allow_zero):
        need = "a whole number" if allow_zero else "a positive whole number"
        raise UserError(
            f"{what} = {value_s * 1e3:g} ms must be {need} of physics steps "
            f"(plant.timestep_s = {step_s * 1e3:g} ms)"
        )
    return n


__all__ = [
    "Bound",
    "BoundError",
    "bounds",
    "check_fields",
    "check_range",
    "declared_bounds",
    "field_bound",
    "whole_steps",
]
