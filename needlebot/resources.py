"""Files shipped with the package: the MJCF robot model and the experiment definitions.

In a source checkout they are the repository's top-level ``models/`` and ``experiments/``; an
installed wheel carries copies under ``needlebot/_data/`` (see ``pyproject.toml``). Both are
found through :mod:`importlib.resources`, so commands work from any folder.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from needlebot.errors import RunError, UserError

_SOURCE_ROOT = Path(__file__).resolve().parent.parent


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


def shipped_experiments() -> list[str]:
    """Names of the shipped experiment definitions (file stems), sorted."""
    return sorted(p.stem for p in _data_dir("experiments").glob("*.toml"))


def experiment_file(name_or_path: str | Path) -> Path:
    """An experiment file: an existing path as given, else a shipped experiment by name
    (``"paper_table1"`` or ``"paper_table1.toml"``).

    Raises:
        UserError: neither a file nor a shipped name; the message lists the shipped ones.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    if path.is_dir():
        raise UserError(f"experiment file {path} is a folder, not a TOML file")
    if len(path.parts) == 1:
        shipped = _data_dir("experiments") / (path.stem + ".toml")
        if shipped.is_file() and path.suffix in ("", ".toml"):
            return shipped
    raise UserError(
        f"experiment file {path} does not exist, and it is not a shipped experiment "
        f"(shipped: {', '.join(shipped_experiments())})"
    )


__all__ = ["experiment_file", "model_file", "shipped_experiments"]
