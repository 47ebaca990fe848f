"""Soft real time for the two processes: the SCHED_FIFO class where the system grants it, and
the garbage collector kept off the set-up's objects."""

from __future__ import annotations

import gc
import os


def enter_realtime(priority: int, want: bool = True) -> str:
    """SCHED_FIFO at ``priority`` (1..99) for this process when ``want`` and the system allows
    it; freezes the objects made so far out of the collector's way. The class in force."""
    gc.collect()
    gc.freeze()  # the set-up's objects are never collected again: shorter pauses
    if not want:
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return "SCHED_FIFO"
    except (AttributeError, OSError):
        return "SCHED_OTHER"
