"""Model predictive control of the four axes: :mod:`.settings` (``MPCSettings``),
:mod:`.prediction` (the per-axis prediction matrices), :mod:`.controller` (``MPC``, its fast
path and QP groups), :mod:`.naive` (the rebuild-every-step path of the benchmark) and
:mod:`.corecache` (each kind of core built once per process, handed out as copies). The
formulation is in ``docs/controllers.md``."""

from needlebot.controllers.mpc.controller import MPC
from needlebot.controllers.mpc.delay import LinkMPC, make_mpc
from needlebot.controllers.mpc.prediction import (
    AxisPrediction,
    build_axis,
    condensed_prediction,
    effective_arx,
    tail_response,
)
from needlebot.controllers.mpc.settings import (
    MAX_HORIZON_STEPS,
    PAPER_MPC_SETTINGS,
    MPCConfigError,
    MPCSettings,
)

__all__ = [
    "MAX_HORIZON_STEPS",
    "MPC",
    "LinkMPC",
    "PAPER_MPC_SETTINGS",
    "AxisPrediction",
    "MPCConfigError",
    "MPCSettings",
    "build_axis",
    "condensed_prediction",
    "effective_arx",
    "make_mpc",
    "tail_response",
]
