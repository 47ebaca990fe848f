"""MuJoCo's warnings into the logging module, so that MuJoCo writes no MUJOCO_LOG.TXT into the
user's current folder. Instability itself is read from ``MjData.warning`` (``Plant.instability``).
"""

from __future__ import annotations

import logging

import mujoco

log = logging.getLogger(__name__)


def _mujoco_warning(message: str) -> None:
    """MuJoCo's warning callback."""
    log.debug("MuJoCo: %s", message)


def install_warning_handler() -> None:
    """Route MuJoCo's warnings to the logging module (idempotent)."""
    if mujoco.get_mju_user_warning() is not _mujoco_warning:
        mujoco.set_mju_user_warning(_mujoco_warning)
