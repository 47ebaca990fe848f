"""Silence a solver's own prints for the duration of one call.

OSQP 1.x prints "Polishing not needed - no active set detected at optimal point" on every
polished solve whose optimum has no active constraint, whatever its ``verbose`` setting (the
print is not guarded by it; the Python build routes it to ``sys.stdout``), so that setting
cannot switch it off. The back ends that call OSQP wrap the solve in :func:`solver_output_silenced`.
"""

from __future__ import annotations

import contextlib
import io
import sys
from collections.abc import Iterator


class _Discard(io.TextIOBase):
    """A text stream that drops what is written to it."""

    def write(self, text: str) -> int:
        return len(text)


_DISCARD = _Discard()


@contextlib.contextmanager
def solver_output_silenced() -> Iterator[None]:
    """``sys.stdout`` discards what is written while the block runs."""
    saved = sys.stdout
    sys.stdout = _DISCARD
    try:
        yield
    finally:
        sys.stdout = saved
