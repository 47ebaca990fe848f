"""The closed loop: the plant and a controller stepped together at the control period
(:mod:`.closed_loop`), its parameters (:mod:`.params`), its log (:mod:`.log`), reference
trajectories (:mod:`.reference`) and figures of merit (:mod:`.metrics`)."""

from needlebot.loop.closed_loop import (
    ABSURD_COMMAND_FACTOR,
    MAX_BAD_MEASUREMENTS,
    Observer,
    run_loop,
)
from needlebot.loop.log import LoopError, LoopLog
from needlebot.loop.params import MAX_DELAY_MS, ImagingParams, LoopParams

__all__ = [
    "ABSURD_COMMAND_FACTOR",
    "MAX_BAD_MEASUREMENTS",
    "MAX_DELAY_MS",
    "ImagingParams",
    "LoopError",
    "LoopLog",
    "LoopParams",
    "Observer",
    "run_loop",
]
