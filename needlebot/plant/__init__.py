"""The plant: the MuJoCo model of the robot (:mod:`.model`) built from its parameters
(:mod:`.params`), with the drive limits (:mod:`.drive`), the tissue force (:mod:`.tissue`), the
generated meshes (:mod:`.meshes`) and MuJoCo's warnings routed to logging (:mod:`.mujoco_log`)."""

from needlebot.plant.model import AXES, MODEL_PATH, Plant, build_spec
from needlebot.plant.params import PlantParams, SensorParams

__all__ = ["AXES", "MODEL_PATH", "Plant", "PlantParams", "SensorParams", "build_spec"]
