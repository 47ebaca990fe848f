"""``MUJOCO_GL`` checked before :mod:`mujoco` is imported (stdlib only, so the command line can
call it before any heavy import).

MuJoCo refuses to import at all when ``MUJOCO_GL`` holds a value it does not know, which would
break every command, ``--help`` included. A command that renders refuses such a value up front,
as it refuses ``glx``/``glfw`` without a display; a command that does not render ignores it with a
warning on stderr (the variable is removed from this process's environment, so that MuJoCo
imports here and in the worker processes).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

from needlebot.core.errors import UserError

#: Values that turn MuJoCo's rendering off (MuJoCo imports without any GL library).
DISABLED = ("disable", "disabled", "off", "false", "0")
#: Values ``import mujoco`` accepts on Linux besides :data:`DISABLED`.
MUJOCO_ACCEPTS = ("", "enable", "enabled", "on", "true", "1", "glfw", "glx", "egl", "osmesa")
#: Back ends needlebot renders with (``egl``/``osmesa`` headless, ``glx``/``glfw`` on a display).
RENDER_BACKENDS = ("egl", "osmesa", "glfw", "glx")
#: Back ends that need a window system.
_NEED_DISPLAY = ("glfw", "glx")


def mujoco_gl() -> str:
    """``MUJOCO_GL`` as MuJoCo reads it (lower case, stripped; ``""`` when unset)."""
    return os.environ.get("MUJOCO_GL", "").strip().lower()


def _warn(msg: str) -> None:
    print(msg, file=sys.stderr)


def prepare_gl_env(renders: bool, warn: Callable[[str], None] = _warn) -> None:
    """Check ``MUJOCO_GL`` for a command that ``renders`` (or not), before MuJoCo is imported.

    Raises:
        UserError: the command renders and ``MUJOCO_GL`` disables rendering, names no back end
            needlebot renders with, or names ``glx``/``glfw`` while no display is set.
    """
    value = mujoco_gl()
    if not renders:
        if value not in MUJOCO_ACCEPTS and value not in DISABLED:
            warn(
                f"warning: ignoring MUJOCO_GL={value!r} (not an OpenGL back end MuJoCo knows; "
                "this command does not render)"
            )
            del os.environ["MUJOCO_GL"]
        return
    if value in DISABLED:
        raise UserError(
            f"rendering is disabled by MUJOCO_GL={value!r}; unset it or use egl or osmesa"
        )
    if value and value not in RENDER_BACKENDS:
        raise UserError(
            f"MUJOCO_GL={value!r} is not an OpenGL back end; use egl or osmesa (headless), "
            "glx with a display, or leave it unset to choose automatically"
        )
    if value in _NEED_DISPLAY and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise UserError(
            f"MUJOCO_GL={value} needs a display and DISPLAY is not set; use MUJOCO_GL=egl or "
            "osmesa for headless rendering, or leave it unset"
        )


__all__ = ["DISABLED", "MUJOCO_ACCEPTS", "RENDER_BACKENDS", "mujoco_gl", "prepare_gl_env"]
