"""User plug-ins: modules imported before a command runs, in the command's process and in every
worker process, so that the controllers they register (``needlebot.controllers.register``) are
known everywhere.

A plug-in is named by ``--plugin MODULE`` (repeatable) or the environment variable
``NEEDLEBOT_PLUGINS`` (names separated by ``:`` or ``,``). A name is an importable module
(``my_pkg.controllers``) or the path of a Python file (``./my_controller.py``).
"""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import ModuleType

from needlebot.core.errors import UserError

#: The environment variable listing plug-ins to import.
ENV_VAR = "NEEDLEBOT_PLUGINS"

_SEPARATORS = re.compile(r"[:,]")
#: Plug-ins imported in this process, in import order (handed to worker processes).
_LOADED: list[str] = []


def names_from_env(value: str | None) -> list[str]:
    """The plug-in names of a ``NEEDLEBOT_PLUGINS`` value (``a.b:c,d`` -> ``[a.b, c, d]``)."""
    if not value:
        return []
    return [part.strip() for part in _SEPARATORS.split(value) if part.strip()]


def is_path(name: str) -> bool:
    """Whether the plug-in ``name`` is a file's path (else a module's name)."""
    return name.endswith(".py") or "/" in name or "\\" in name


def _import_file(name: str) -> ModuleType:
    path = Path(name).expanduser().resolve()
    if not path.is_file():
        raise UserError(f"plug-in {name!r}: no such file")
    module_name = f"needlebot_plugin_{path.stem}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise UserError(f"plug-in {name!r}: not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[module_name]
        raise
    return module


def load_plugin(name: str) -> ModuleType:
    """Import the plug-in ``name`` (a module or a ``.py`` file) once per process.

    Raises:
        UserError: it cannot be found or its import fails (the message names it and the cause).
    """
    try:
        module = _import_file(name) if is_path(name) else importlib.import_module(name)
    except UserError:
        raise
    except ModuleNotFoundError as exc:
        raise UserError(
            f"plug-in {name!r} not found ({exc}); give an importable module (on PYTHONPATH or "
            "installed) or the path of a .py file"
        ) from exc
    except Exception as exc:  # noqa: BLE001 - a broken plug-in is the user's to fix: one line
        raise UserError(f"plug-in {name!r} failed to import: {type(exc).__name__}: {exc}") from exc
    # a file by its absolute path: a worker process may start in another directory
    recorded = str(Path(name).expanduser().resolve()) if is_path(name) else name
    if recorded not in _LOADED:
        _LOADED.append(recorded)
    return module


def load_plugins(names: Iterable[str]) -> list[str]:
    """Import every plug-in of ``names`` in order (repeats once); returns the names imported."""
    done: list[str] = []
    for name in names:
        if name not in done:
            load_plugin(name)
            done.append(name)
    return done


def loaded() -> tuple[str, ...]:
    """The plug-ins imported in this process (what a worker process must import too)."""
    return tuple(_LOADED)


def take_plugin_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``--plugin MODULE`` / ``--plugin=MODULE`` out of a command line (anywhere in it).

    Returns:
        (the other arguments, the plug-in names in order).

    Raises:
        UserError: ``--plugin`` without a name.
    """
    rest: list[str] = []
    names: list[str] = []
    args = list(argv)
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == "--":
            rest.extend(args[i:])
            break
        if arg == "--plugin":
            if i + 1 >= len(args) or args[i + 1].startswith("-"):
                raise UserError("--plugin needs a module name or a .py file")
            names.append(args[i + 1])
            i += 2
            continue
        if arg.startswith("--plugin="):
            value = arg.split("=", 1)[1]
            if not value:
                raise UserError("--plugin needs a module name or a .py file")
            names.append(value)
        else:
            rest.append(arg)
        i += 1
    return rest, names


__all__ = [
    "ENV_VAR",
    "load_plugin",
    "load_plugins",
    "loaded",
    "names_from_env",
    "take_plugin_args",
]
