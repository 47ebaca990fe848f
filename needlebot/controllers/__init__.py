"""Controllers: the plug-in interface (:mod:`.base`), the registry (:mod:`.registry`), MPC
(:mod:`.mpc`), PID (:mod:`.pid`) and the MPC's QP back ends (:mod:`.qp`).

>>> from needlebot.controllers import create, available
>>> ctrl = create("mpc", context)          # or "mpc-paper", "pid", "pid-paper", a plug-in name
"""

from needlebot.controllers import builtins  # noqa: F401 - registers the built-ins
from needlebot.controllers.base import ControlContext, Controller, Measurement
from needlebot.controllers.registry import (
    ENTRY_POINT_GROUP,
    ControllerInfo,
    SearchParam,
    UnknownControllerError,
    available,
    create,
    get_factory,
    info,
    register,
    unregister,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "ControlContext",
    "Controller",
    "ControllerInfo",
    "Measurement",
    "SearchParam",
    "UnknownControllerError",
    "available",
    "create",
    "get_factory",
    "info",
    "register",
    "unregister",
]
