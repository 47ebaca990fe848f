"""needlebot: a MuJoCo physics testbed for a compact 4-DOF parallel biopsy-needle robot.

Data flows one way: experiment definition -> plant + controller -> loop -> results -> report/video.
All quantities are SI (m, rad, s) unless a name says otherwise (``_cm``, ``_mm``, ``_ms``).

The public names (:mod:`needlebot.api`: ``Plant``, ``Loop``, ``LoopParams``, ``ControlContext``,
``create_controller``, ``identify_plant``, ``paper_sines``, ``preset``, ...) are imported on first
use, so that ``import needlebot`` (and the command line's start) does not load MuJoCo.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

__version__ = "0.1.0"

#: Folder holding the MJCF model and generated meshes (``models/`` at the repository top).
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"

_API = (
    "ControlContext Controller LinkParams Loop LoopLog LoopParams Plant PlantModel PlantParams "
    "SensorParams StepRecord controllers_available create_controller hold identify_plant "
    "paper_sines preset run_loop sample_times"
).split()


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module("needlebot.api"), name)
    raise AttributeError(f"module 'needlebot' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])


__all__ = ["MODELS_DIR", "__version__", *_API]
