"""The interface where controllers and the closed loop meet.

A controller is built once per run by a factory ``factory(context, **settings) -> Controller``
(see :mod:`needlebot.controllers.registry`) and then driven by the loop at the control period:

>>> ctrl.reset(measurement, u0)            # once, at t = 0, plant at rest
>>> u = ctrl.step(measurement, reference)  # every Ts; returns the 4 motor-angle commands (rad)

Conventions (SI):
- axis order everywhere is (x_a, y_a, x_b, y_b);
- a command is the motor angle beta (rad) that the motor driver's position servo holds; the block
  moves ``lead / (2 pi)`` metres per radian (``ControlContext.m_per_rad``);
- ``reference`` has shape ``(controller.preview_steps, 4)``: row ``i`` is the desired block
  position (m) at ``t_k + i * Ts``; the loop holds the last value past the end of a run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple, Protocol, runtime_checkable

import numpy as np

from needlebot.kinematics import Geometry
from needlebot.link.packets import LinkEcho

__all__ = ["ControlContext", "Controller", "LinkEcho", "Measurement", "PlanningController"]

if TYPE_CHECKING:  # pragma: no cover
    from needlebot.identification.arx import PlantModel
    from needlebot.plant import Plant


class Measurement(NamedTuple):
    """What the controller sees at one control instant (a named tuple: made every period).

    Attributes:
        time_s: time of the sample (s).
        blocks_m: (4,) encoder readings of the block positions (m), quantised and noisy,
            possibly delayed.
        tip_m: (3,) imaging (CT) measurement of the needle tip (m), or None when no new image.
        link: the robot's echo of the command side carried by the newest measurement packet
            received so far (:class:`LinkEcho`; the same one again while nothing newer has
            arrived, with ``blocks_m`` its reading), or None when the loop has none to give.
    """

    time_s: float
    blocks_m: np.ndarray
    tip_m: np.ndarray | None = None
    link: LinkEcho | None = None


@dataclass(frozen=True)
class ControlContext:
    """Everything a controller may know about the system when it is built.

    Attributes:
        ts_s: control period Ts (s).
        geometry: the robot's kinematics.
        m_per_rad: lead-screw ratio, block travel per motor radian (m/rad).
        model: the identified 4-axis model (``needlebot.identification.arx.PlantModel``), or None.
        delay_s: the command transport delay (s) when the controller is told it, or None
            (the delay unknown: a controller must learn it from the link or not need it).
        u_min_rad, u_max_rad: (4,) motor-angle command limits (rad), the blocks' travel.
        max_motor_speed_rad_s: the motor speed a controller may command (rad/s), derived from
            the drive's speed limit, or None when the drive has no modelled limit.
    """

    ts_s: float
    geometry: Geometry
    m_per_rad: float
    model: PlantModel | None = None
    delay_s: float | None = None
    u_min_rad: np.ndarray = field(default_factory=lambda: np.full(4, -np.inf))
    u_max_rad: np.ndarray = field(default_factory=lambda: np.full(4, np.inf))
    max_motor_speed_rad_s: float | None = None

    @classmethod
    def for_plant(
        cls,
        plant: Plant,
        ts_s: float = 0.01,
        model: PlantModel | None = None,
        delay_s: float | None = None,
    ) -> ControlContext:
        """What a controller of ``plant`` may know: its geometry, lead-screw ratio, command
        limits (rad) and drive speed limit, the control period ``ts_s`` (s), the identified
        ``model`` and, when the controller is told it, the command delay ``delay_s`` (s)."""
        u_min, u_max = plant.u_limits_rad()
        return cls(
            ts_s=ts_s,
            geometry=plant.geometry,
            m_per_rad=plant.m_per_rad,
            model=model,
            delay_s=delay_s,
            u_min_rad=u_min,
            u_max_rad=u_max,
            max_motor_speed_rad_s=plant.params.max_motor_speed_rad_s,
        )

    @property
    def delay_steps(self) -> int | None:
        """The delay in whole control periods (rounded), None when it is not known."""
        return None if self.delay_s is None else int(round(self.delay_s / self.ts_s))


@runtime_checkable
class Controller(Protocol):
    """A controller plug-in. ``preview_steps`` is how many reference rows it wants (>= 1)."""

    name: str
    preview_steps: int

    def reset(self, measurement: Measurement, u0_rad: np.ndarray) -> None:
        """Start a run: the plant is at rest at ``measurement`` holding the command ``u0_rad``."""
        ...

    def step(self, measurement: Measurement, reference_m: np.ndarray) -> np.ndarray:
        """Return the (4,) motor-angle command (rad) for this control period."""
        ...

    def stats(self) -> dict[str, float]:
        """Counters for the run log (e.g. solver failures); may be empty."""
        ...


@runtime_checkable
class PlanningController(Protocol):
    """Optional extension: a controller that sends its planned future commands with each
    command, so that the robot can bridge a lost packet with the plan of the one before.

    ``plan_rad()`` is called right after ``step`` and returns (k, 4) motor angles (rad), row 0
    the command just returned, row j meant for ``j * Ts`` later. ``apply_delay_s`` is the delay
    (s) from sending to row 0 that the controller plans with (the robot's playout applies the
    row then, or on arrival if later), or None to leave it to the robot's playout delay.
    """

    apply_delay_s: float | None

    def plan_rad(self) -> np.ndarray:
        """(k, 4) planned motor angles (rad), rows ``Ts`` apart from the last command."""
        ...
