"""A controller session put together as every run is (:mod:`needlebot.experiment.assemble`):
the case's controller from the registry, its reference and start, its loop timing."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from needlebot.controllers.base import Controller
from needlebot.experiment.assemble import build_controller, case_reference, case_setup, make_plant
from needlebot.experiment.spec import Case, ExperimentConfig
from needlebot.identification.arx import PlantModel
from needlebot.loop import LoopParams


class SessionParts(NamedTuple):
    """What a controller process needs of a case.

    Attributes:
        controller: the controller, built by the registry for the case's context.
        reference_m: (N, 4) the reference (m, one row per Ts).
        q0_m: (4,) the start at rest (m).
        tip_target_m: (3,) the tip target (m) of a reach, None for a tracking reference.
        loop: the case's loop timing (Ts, duration, lead-in, live reference).
        m_per_rad: the lead screw's block travel per motor radian (m/rad).
    """

    controller: Controller
    reference_m: np.ndarray
    q0_m: np.ndarray
    tip_target_m: np.ndarray | None
    loop: LoopParams
    m_per_rad: float


def session_parts(cfg: ExperimentConfig, case: Case, model: PlantModel | None) -> SessionParts:
    """The controller side of ``case`` in ``cfg`` (the plant is built only for its limits)."""
    setup = case_setup(cfg, case, model)
    plant = make_plant(setup)
    ctrl = build_controller(setup, plant)
    ref, q0, tip = case_reference(setup, case.target_mm)
    return SessionParts(ctrl, ref, q0, tip, setup.loop_params(), plant.m_per_rad)
