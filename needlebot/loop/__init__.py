"""The closed loop: the plant and a controller stepped together at the control period
(:mod:`.closed_loop`), its command path (:mod:`.command_path`), its parameters
(:mod:`.params`), its log (:mod:`.log`), reference trajectories (:mod:`.reference`) and
figures of merit (:mod:`.metrics`)."""

from needlebot.loop.closed_loop import (
    ABSURD_COMMAND_FACTOR,
    MAX_BAD_MEASUREMENTS,
    Hook,
    Loop,
    StepRecord,
    run_loop,
)
from needlebot.loop.command_path import effective_link
from needlebot.loop.log import LoopError, LoopLog
from needlebot.loop.params import MAX_DELAY_MS, ImagingParams, LoopParams

__all__ = [
    "ABSURD_COMMAND_FACTOR",
    "MAX_BAD_MEASUREMENTS",
    "MAX_DELAY_MS",
    "Hook",
    "ImagingParams",
    "Loop",
    "LoopError",
    "LoopLog",
    "LoopParams",
    "StepRecord",
    "effective_link",
    "run_loop",
]
