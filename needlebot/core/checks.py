"""Range checks of parameter dataclasses, raising :class:`needlebot.core.errors.UserError`."""

from __future__ import annotations

import math
from typing import Any

from needlebot.core.errors import UserError


def check_range(what: str, value: Any, low: float, high: float) -> None:
    """Refuse ``value`` unless it is a finite number in ``low..high``; ``what`` names the field
    (e.g. ``"drive.backlash_m"``) in the message."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"{what} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise UserError(f"{what} = {value!r} is outside {low:g}..{high:g}")
