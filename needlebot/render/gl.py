"""The OpenGL back end for off-screen rendering: EGL, else OSMesa, unless ``MUJOCO_GL`` says.

The choice is made once per process, before any GL library is loaded: a back end counts as
available when the dynamic loader finds its libraries. The chosen name goes into ``MUJOCO_GL``
and ``PYOPENGL_PLATFORM`` (PyOpenGL binds its platform once per process, and child processes
inherit the choice). Contexts are created from MuJoCo's public ``mujoco.egl`` / ``mujoco.osmesa``
/ ``mujoco.glfw`` modules, so it does not matter which back end :mod:`mujoco` picked on import.
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
from typing import Any

from needlebot.core.errors import RunError

#: Back ends tried, in this order, when ``MUJOCO_GL`` is not set.
AUTO_BACKENDS: tuple[str, ...] = ("egl", "osmesa")

#: The Debian packages each headless back end needs.
DEBIAN_PACKAGES: dict[str, tuple[str, ...]] = {
    "egl": ("libegl1", "libopengl0", "libgl1-mesa-dri"),
    "osmesa": ("libosmesa6",),
}

#: The shared library (ctypes name) whose presence marks a back end as installed.
_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa"}
_MODULE = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glx": "mujoco.glfw"}
_USER_VALUES = ("egl", "osmesa", "glfw", "glx")
_DISABLED = ("disable", "disabled", "off", "false", "0")

_selected: str | None = None


class GLBackendError(RunError):
    """No usable OpenGL back end for off-screen rendering; the message names what to install."""


def install_hint() -> str:
    """One line naming the Debian packages of both headless back ends."""
    return "; ".join(
        f"MUJOCO_GL={name}: apt-get install --no-install-recommends {' '.join(pkgs)}"
        for name, pkgs in DEBIAN_PACKAGES.items()
    )


def select_backend() -> str:
    """The back end for this process (``egl``, ``osmesa``, ``glfw`` or ``glx``), chosen once.

    A non-empty ``MUJOCO_GL`` is used as it is; otherwise the first of :data:`AUTO_BACKENDS`
    whose library the loader finds (only the one ``PYOPENGL_PLATFORM`` names, if it is set).

    Raises:
        GLBackendError: rendering disabled or an unknown value in ``MUJOCO_GL``, or no back end
            installed (the message names the Debian packages).
    """
    global _selected
    if _selected is not None:
        return _selected
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user in _DISABLED:
        raise GLBackendError(f"rendering is disabled by MUJOCO_GL={user!r}; unset it or use egl")
    if user and user not in _USER_VALUES:
        raise GLBackendError(
            f"MUJOCO_GL={user!r} is not a back end MuJoCo knows; use one of "
            f"{', '.join(_USER_VALUES)}, or leave it unset to choose automatically"
        )
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    candidates = [b for b in AUTO_BACKENDS if not platform or b == platform]
    backend = user or next(
        (b for b in candidates if ctypes.util.find_library(_LIBRARY[b]) is not None), ""
    )
    if not backend:
        raise GLBackendError(
            f"no OpenGL back end for headless rendering is installed (tried "
            f"{', '.join(candidates) or f'none: PYOPENGL_PLATFORM={platform!r}'}); {install_hint()}"
        )
    os.environ["MUJOCO_GL"] = backend
    if backend in AUTO_BACKENDS:
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    _selected = backend
    return backend


def create_context(width: int, height: int) -> tuple[str, Any]:
    """A current GL context of at least ``width`` x ``height`` px: (back end name, context).

    Raises:
        GLBackendError: the back end's libraries are there but no context can be made (e.g.
            PyOpenGL was bound to another platform earlier in this process).
    """
    backend = select_backend()
    try:
        module = importlib.import_module(_MODULE.get(backend, "mujoco.glfw"))
        context = module.GLContext(width, height)
        context.make_current()
    except Exception as exc:  # ImportError, PyOpenGL's GLError, mujoco.FatalError ...
        other = [b for b in AUTO_BACKENDS if b != backend]
        raise GLBackendError(
            f"cannot create an OpenGL context with MUJOCO_GL={backend}: {exc}; "
            f"try MUJOCO_GL={' or '.join(other) or 'egl'}, or install: {install_hint()}"
        ) from exc
    return backend, context
