"""Numbers typed on the command line, checked: one line naming the option when they are not."""

from __future__ import annotations

import math

from needlebot.core.errors import UserError


def number(text: str | float, what: str, *, integer: bool = False) -> float:
    """``text`` as a finite float (or int), else a UserError naming the option ``what``."""
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise UserError(f"{what} must be {kind}, got {text!r}") from None
    if not math.isfinite(value):
        raise UserError(f"{what} must be finite, got {text!r}")
    return value
