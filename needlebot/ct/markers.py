"""The robot's seven fiducial markers (SPEC §8) and the workspace point TRE is predicted at."""

from __future__ import annotations

import numpy as np

#: Marker names, in table order.
MARKER_NAMES: tuple[str, ...] = ("F1", "F2", "F3", "F4", "F5", "F6", "F7")

#: (7, 3) marker centres in the robot frame (mm), SPEC §8.
MARKERS_ROBOT_MM: np.ndarray = np.array(
    [
        [195.0, 200.0, 70.0],
        [-190.0, 200.0, -20.0],
        [-185.0, -170.0, 35.0],
        [185.0, -205.0, -55.0],
        [45.0, 195.0, 75.0],
        [-190.0, -25.0, -60.0],
        [195.0, -95.0, 25.0],
    ]
)
MARKERS_ROBOT_MM.setflags(write=False)

#: Marker sphere diameter (mm).
MARKER_DIAMETER_MM = 4.0

#: Workspace centre in the robot frame (mm), where the registration's TRE is predicted.
WORKSPACE_CENTRE_MM: np.ndarray = np.array([0.0, 0.0, -45.0])
WORKSPACE_CENTRE_MM.setflags(write=False)
