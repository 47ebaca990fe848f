"""Files shipped with the package: the MJCF robot model and the experiment definitions.

In a source checkout they are the repository's top-level ``models/`` and ``experiments/``; an
installed wheel carries copies under ``needlebot/_data/`` (see ``pyproject.toml``). Both are
found through :mod:`importlib.resources`, so commands work from any folder.
"""

from __future__ import annotations

import importlib.resources
import tomllib
from pathlib import Path
from typing import Literal

from needlebot.core.errors import RunError, UserError

_SOURCE_ROOT = Path(__file__).resolve().parents[2]


def _data_dir(kind: str) -> Path:
    """The folder ``kind`` ("models" or "experiments") of the installed package or checkout."""
    packaged = importlib.resources.files("needlebot") / "_data" / kind
    if packaged.is_dir():
        return Path(str(packaged))
    source = _SOURCE_ROOT / kind
    if source.is_dir():
        return source
    raise RunError(
        f"needlebot's {kind}/ folder is missing from the installation (looked in "
        f"{packaged} and {source}); reinstall the package"
    )


def model_file(name: str = "needlebot.xml") -> Path:
    """Path of a shipped MJCF model (its meshes are in ``meshes/`` beside it)."""
    path = _data_dir("models") / name
    if not path.is_file():
        raise RunError(f"the shipped robot model {path} is missing; reinstall the package")
    return path


#: Top-level tables that make a TOML file a tuning definition (``needlebot tune``); an
#: experiment (``needlebot experiment``) has none of them and a ``[[controllers]]`` list.
TUNING_TABLES = ("controller", "protocol", "space", "search")

Kind = Literal["experiment", "tuning", "unknown"]


def file_kind(path: Path) -> Kind:
    """What a TOML file is, read from its content (not its name): ``"tuning"`` with a
    ``[controller]``, ``[protocol]``, ``[space]`` or ``[search]`` table, ``"experiment"`` with
    a ``[[controllers]]`` list or ``kind = "ct-targeting"`` (a CT study), else ``"unknown"``
    (also unreadable or invalid TOML: its loader reports what is wrong)."""
    from needlebot.core.tomllines import MAX_FILE_BYTES

    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            return "unknown"  # its loader names the limit
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return "unknown"
    if any(isinstance(data.get(t), dict) for t in TUNING_TABLES):
        return "tuning"
    if "controllers" in data or data.get("kind") == "ct-targeting":
        return "experiment"
    return "unknown"


def _shipped(kind: Kind) -> list[Path]:
    return [p for p in sorted(_data_dir("experiments").glob("*.toml")) if file_kind(p) == kind]


def shipped_experiments() -> list[str]:
    """Names of the shipped experiment definitions (file stems), sorted; tuning definitions
    are not experiments (see :func:`shipped_tunings`)."""
    return [p.stem for p in _shipped("experiment")]


def shipped_tunings() -> list[str]:
    """Names of the shipped tuning definitions (``needlebot tune NAME``), sorted."""
    return [p.stem for p in _shipped("tuning")]


def _find(name_or_path: str | Path, what: str) -> Path:
    """An existing path as given, else a shipped file by name (with or without ``.toml``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    if path.is_dir():
        raise UserError(f"{what} file {path} is a folder, not a TOML file")
    if path.exists():  # a FIFO, socket or device: reading it could block or never end
        raise UserError(f"{what} file {path} is not a regular file (a FIFO, socket or device)")
    if len(path.parts) == 1 and path.suffix in ("", ".toml"):
        shipped = _data_dir("experiments") / (path.stem + ".toml")
        if shipped.is_file():
            return shipped
    return path


def experiment_file(name_or_path: str | Path) -> Path:
    """An experiment file: an existing path as given, else a shipped experiment by name
    (``"paper_table1"`` or ``"paper_table1.toml"``).

    Raises:
        UserError: neither a file nor a shipped name (the message lists the shipped
            experiments), or a tuning definition (the message says to run ``needlebot tune``).
    """
    path = _find(name_or_path, "experiment")
    if not path.is_file():
        raise UserError(
            f"experiment file {path} does not exist, and it is not a shipped experiment "
            f"(shipped: {', '.join(shipped_experiments())})"
        )
    if file_kind(path) == "tuning":
        raise UserError(f"{name_or_path} is a tuning definition: run needlebot tune {name_or_path}")
    return path


def tuning_file(name_or_path: str | Path) -> Path:
    """A tuning definition: an existing path as given, else a shipped one by name
    (``"tune_pid"`` or ``"tune_pid.toml"``).

    Raises:
        UserError: neither a file nor a shipped name (the message lists the shipped tuning
            definitions), or an experiment (the message says to run ``needlebot experiment``).
    """
    path = _find(name_or_path, "tuning")
    if not path.is_file():
        raise UserError(
            f"tuning definition {path} does not exist, and it is not a shipped one "
            f"(shipped: {', '.join(shipped_tunings())})"
        )
    if file_kind(path) == "experiment":
        raise UserError(
            f"{name_or_path} is an experiment, not a tuning definition: "
            f"run needlebot experiment {name_or_path}"
        )
    return path


__all__ = [
    "experiment_file",
    "file_kind",
    "model_file",
    "shipped_experiments",
    "shipped_tunings",
    "tuning_file",
]
