"""The library's front door: the names a researcher needs in a notebook, in one place.

>>> from needlebot import Plant, Loop, LoopParams, ControlContext, create_controller
>>> from needlebot import identify_plant, paper_sines, preset
>>> plant = Plant(seed=0)
>>> model = identify_plant(plant)                 # identified once, then from the user cache
>>> ctx = ControlContext.for_plant(plant, ts_s=0.01, model=model)
>>> ctrl = create_controller("mpc", ctx)
>>> params = LoopParams(duration_s=2.0, link=preset("jittery-250"))
>>> log = Loop(plant, ctrl, paper_sines(duration_s=2.0), params).run()
>>> log.metrics()["ya_error_std_cm"]

``needlebot`` imports these lazily, so ``import needlebot`` stays cheap and changes nothing in
the caller's session (no matplotlib backend is set).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from needlebot.controllers import ControlContext, Controller
from needlebot.controllers.registry import available as controllers_available
from needlebot.controllers.registry import create as create_controller
from needlebot.identification.arx import PlantModel
from needlebot.link import LinkParams, preset
from needlebot.loop import Loop, LoopLog, LoopParams, StepRecord, run_loop
from needlebot.loop.reference import hold, paper_sines, sample_times
from needlebot.plant import Plant, PlantParams, SensorParams


def identify_plant(
    plant: Plant, log: Callable[[str], None] | None = None, use_cache: bool = True
) -> PlantModel:
    """The identified ARX model of ``plant``'s axes (the same procedure and user cache as the
    command line's ``reach``: keyed by the plant's parameters, sensors, geometry and seed).

    Args:
        plant: the plant to identify (its parameters are read, it is not stepped: the
            identification runs on fresh plants of the same parameters).
        log: where progress lines go (default: stderr).
        use_cache: reuse a model identified before for the same plant.
    """
    from needlebot.experiment.modelstore import ModelInputs, cache_dir, identify

    inputs = ModelInputs(
        plant=plant.params, sensors=plant.sensors, geometry=plant.geometry, seed=plant.seed
    )
    sink = log if log is not None else (lambda line: print(line, file=sys.stderr))
    model, _, _ = identify(inputs, cache_dir(inputs.key()), resume=use_cache, log=sink)
    return model


__all__ = [
    "ControlContext",
    "Controller",
    "LinkParams",
    "Loop",
    "LoopLog",
    "LoopParams",
    "Plant",
    "PlantModel",
    "PlantParams",
    "SensorParams",
    "StepRecord",
    "controllers_available",
    "create_controller",
    "hold",
    "identify_plant",
    "paper_sines",
    "preset",
    "run_loop",
    "sample_times",
]
