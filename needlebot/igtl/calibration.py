"""Where the session's robot-to-RAS calibration comes from: a CT series registered by
``needlebot.ct`` (when that package is present), a JSON file, or an example placement."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np

from needlebot.core.errors import UserError
from needlebot.igtl import frames

#: The robot-frame tip (mm) of the default target: reachable, off the axis.
EXAMPLE_TIP_ROBOT_MM = np.array([3.0, 2.0, -48.0])


def example_robot_to_lps_mm() -> np.ndarray:
    """An example placement: the robot turned 30 degrees about the patient's S axis, its base
    at LPS (-10, 20, 50) mm."""
    a = np.deg2rad(30.0)
    m = np.eye(4)
    m[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
    m[:3, 3] = [-10.0, 20.0, 50.0]
    return m


def _matrix(value: object, what: str) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{what} is not a 4 x 4 list of numbers") from None
    problem = frames.rigid_problem(m)
    if problem is not None:
        raise UserError(f"{what} is not a rigid transform: {problem}")
    return m


def from_json(path: Path) -> np.ndarray:
    """robot-to-RAS (4, 4) mm from a JSON file with ``robot_to_lps_mm`` or ``robot_to_ras_mm``."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise UserError(f"--calibration {path}: cannot read it: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"--calibration {path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    if isinstance(data, dict) and "robot_to_ras_mm" in data:
        return _matrix(data["robot_to_ras_mm"], f"--calibration {path}: robot_to_ras_mm")
    if isinstance(data, dict) and "robot_to_lps_mm" in data:
        lps = _matrix(data["robot_to_lps_mm"], f"--calibration {path}: robot_to_lps_mm")
        return frames.lps_to_ras_matrix(lps)
    raise UserError(f"--calibration {path}: needs a robot_to_lps_mm or robot_to_ras_mm key")


def load_calibration(series: Path | None, calibration: Path | None) -> tuple[np.ndarray, str]:
    """(robot-to-RAS (4, 4) mm, where it came from)."""
    if calibration is not None:
        return from_json(calibration), str(calibration)
    if series is not None:
        return from_series(series), f"registration of {series}"
    return frames.lps_to_ras_matrix(example_robot_to_lps_mm()), "example placement"


def from_series(series: Path) -> np.ndarray:
    """robot-to-RAS (4, 4) mm from the fiducial registration of a CT series (needlebot.ct)."""
    try:  # by name: needlebot.ct is another stage, absent from some installations
        dicom = importlib.import_module("needlebot.ct.dicom")
        register = importlib.import_module("needlebot.ct.register")
    except ImportError:
        raise UserError(
            "--series needs needlebot.ct (CT targeting), not in this installation; give "
            "--calibration with the robot_to_lps_mm of `needlebot ct register --json`"
        ) from None
    registration = register.register_volume(dicom.read_series(series))
    return frames.lps_to_ras_matrix(registration.robot_to_lps_mm)
