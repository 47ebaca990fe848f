"""needlebot: a MuJoCo physics testbed for a compact 4-DOF parallel biopsy-needle robot.

Data flows one way: experiment definition -> plant + controller -> loop -> results -> report/video.
All quantities are SI (m, rad, s) unless a name says otherwise (``_cm``, ``_mm``, ``_ms``).
"""

from pathlib import Path

__version__ = "0.1.0"

#: Folder holding the MJCF model and generated meshes (``models/`` at the repository top).
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
