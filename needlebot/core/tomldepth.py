"""How deep a parsed TOML document nests, measured without recursion (Python's own parsers
recurse once per level and run out of stack on a file nested thousands deep)."""

from __future__ import annotations

from typing import Any

#: Deepest nesting of arrays and tables an experiment file may have (none needs more than a
#: few levels; Python's parsers recurse once per level).
MAX_DEPTH = 32


def too_deep(data: Any) -> str | None:
    """The dotted key of the first value nested deeper than :data:`MAX_DEPTH`, or None
    (iterative, so any depth is measured without recursing)."""
    stack: list[tuple[Any, str, int]] = [(data, "", 0)]
    while stack:
        value, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            return key or "(top)"
        if isinstance(value, dict):
            stack.extend((v, f"{key}.{k}" if key else str(k), depth + 1) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, key, depth + 1) for v in value)
    return None
