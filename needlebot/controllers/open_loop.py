"""The open loop ("reality" in the paper's Table 1): the reference fed straight to the motor
drivers as motor angles, beta = r / (lead / 2 pi), with no feedback."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from needlebot.controllers.base import ControlContext, Measurement
from needlebot.core.config import build


@dataclass(frozen=True)
class OpenLoopSettings:
    """The open loop has no settings; the dataclass keeps the factory signature uniform."""


class OpenLoop:
    """Feeds the reference through the lead-screw ratio; clipped to the travel."""

    name = "open-loop"
    preview_steps = 1

    def __init__(self, context: ControlContext, settings: OpenLoopSettings = OpenLoopSettings()):
        self.context = context
        self.settings = settings

    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        pass

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        u = np.asarray(reference_m[0], dtype=float) / self.context.m_per_rad
        return np.clip(u, self.context.u_min_rad, self.context.u_max_rad)

    def stats(self) -> dict[str, float]:
        return {}


def make_open_loop(context: ControlContext, **settings: Any) -> OpenLoop:
    """Factory for the registry; takes no settings (any key is an error naming it)."""
    return OpenLoop(context, build(OpenLoopSettings, settings, source="controller 'open-loop'"))
