"""Needle-tissue force on the tip during an insertion: a disturbance applied by the plant.

The robot holds the needle; the insertion itself (the needle advancing into tissue) is not a
degree of freedom of the model, so it is a force profile in plant time t (s, from
``Plant.reset``), starting at ``start_s``:

- axial, along the needle towards its hub (the tissue resisting the insertion): rising linearly
  to ``axial_peak_n`` over ``rise_s`` (the tissue deforming before puncture), then dropping to
  ``axial_plateau_n`` (friction and cutting after puncture);
- lateral, perpendicular to the needle: the tissue as a spring of ``lateral_stiffness_n_per_m``
  anchored where the tip was at ``start_s``, its magnitude capped at ``lateral_max_n``.

Both act at the tip site, applied through ``xfrc_applied`` of the needle body and held for
``update_period_s`` (a zero-order hold: the force is recomputed from the state every few physics
steps, not every step, to keep Python out of the inner loop).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import mujoco
import numpy as np

from needlebot.core.checks import bounds, check_fields
from needlebot.core.limits import MAX_DURATION_S, MAX_FORCE_N

#: Writes a wrench (force (3,) N, moment (3,) N m) as six native doubles into a buffer.
_PACK_WRENCH = struct.Struct("=6d").pack_into


@dataclass(frozen=True)
class TissueParams:
    """Needle-tissue force profile (see ``docs/plant.md`` for the sources).

    Attributes:
        start_s: plant time at which the tip meets the tissue (s), 0..3600.
        rise_s: time from contact to puncture (s), 1e-6..1000.
        axial_peak_n: axial force just before puncture (N), 0..50.
        axial_plateau_n: axial force after puncture (N), 0..50.
        lateral_stiffness_n_per_m: lateral tissue stiffness at the tip (N/m), 0..1e5.
        lateral_max_n: cap of the lateral force (N), 0..50.
        update_period_s: how often the force is recomputed from the state (s), 1e-4..0.1; at
            least one physics step.
    """

    start_s: float = field(default=1.0, metadata=bounds(0.0, MAX_DURATION_S, "s"))
    rise_s: float = field(default=0.5, metadata=bounds(1e-6, 1e3, "s"))
    axial_peak_n: float = field(default=2.0, metadata=bounds(0.0, MAX_FORCE_N, "N"))
    axial_plateau_n: float = field(default=0.8, metadata=bounds(0.0, MAX_FORCE_N, "N"))
    lateral_stiffness_n_per_m: float = field(default=300.0, metadata=bounds(0.0, 1e5, "N/m"))
    lateral_max_n: float = field(default=0.3, metadata=bounds(0.0, MAX_FORCE_N, "N"))
    update_period_s: float = field(default=0.005, metadata=bounds(1e-4, 0.1, "s"))

    def __post_init__(self) -> None:
        check_fields(self, "tissue")

    def axial_n(self, t_s: float) -> float:
        """Axial force magnitude (N) at plant time ``t_s`` (s)."""
        tau = t_s - self.start_s
        if tau < 0:
            return 0.0
        if tau < self.rise_s:
            return self.axial_peak_n * tau / self.rise_s
        return self.axial_plateau_n


class TissueForce:
    """Applies :class:`TissueParams`' force to the tip of ``model``'s needle, step by step."""

    def __init__(self, model: mujoco.MjModel, params: TissueParams) -> None:
        self.params = params
        self._needle = model.body("needle").id
        self._tip = model.site("tip").id
        self._anchor: tuple[float, float, float] | None = None
        self._hold_steps = max(int(round(params.update_period_s / model.opt.timestep)), 1)
        # views into the MjData last stepped (its buffers never move): bound once, read per update
        self._bound: mujoco.MjData | None = None
        self._tip_xpos = self._needle_xmat = self._needle_xipos = np.zeros(0)
        self._xfrc = memoryview(bytearray(0))
        # the parameters each update reads, looked up once
        self._axial_n = params.axial_n
        self._stiffness = params.lateral_stiffness_n_per_m
        self._max_n = params.lateral_max_n

    def reset(self, data: mujoco.MjData) -> None:
        """Forget the anchor (a new run) and clear the applied force."""
        self._anchor = None
        data.xfrc_applied[self._needle] = 0.0

    def bind(self, data: mujoco.MjData) -> None:
        """Read and write ``data`` from now on (:meth:`apply` binds the data it is given)."""
        self._bound = data
        self._tip_xpos = data.site_xpos[self._tip]
        self._needle_xmat = data.xmat[self._needle]
        self._needle_xipos = data.xipos[self._needle]
        # the wrench row as raw doubles: struct writes six floats faster than numpy takes a tuple
        self._xfrc = memoryview(data.xfrc_applied[self._needle])

    @property
    def start_s(self) -> float:
        """Plant time (s) from which the force acts (``TissueParams.start_s``)."""
        return self.params.start_s

    @property
    def hold_steps(self) -> int:
        """Physics steps between recomputations of the force (``update_period_s``)."""
        return self._hold_steps

    def force_n(self, data: mujoco.MjData) -> np.ndarray:
        """(3,) force on the tip (N, world frame) for the state in ``data``'s kinematics."""
        tx, ty, tz = data.site_xpos[self._tip].tolist()
        m = data.xmat[self._needle]
        return np.array(self._force(tx, ty, tz, float(m[2]), float(m[5]), float(m[8]), data.time))

    def _force(
        self, tx: float, ty: float, tz: float, ax: float, ay: float, az: float, t_s: float
    ) -> tuple[float, float, float]:
        """The force (N) on a tip at (tx, ty, tz) (m) of a needle along (ax, ay, az) at ``t_s``."""
        # plain floats: numpy's per-call overhead on 3-vectors would dominate the step
        a = self._anchor
        if a is None:
            a = self._anchor = (tx, ty, tz)
        f = self._axial_n(t_s)
        fx, fy, fz = f * ax, f * ay, f * az
        k = self._stiffness
        if k > 0:
            ox, oy, oz = tx - a[0], ty - a[1], tz - a[2]
            along = ox * ax + oy * ay + oz * az
            ox, oy, oz = ox - along * ax, oy - along * ay, oz - along * az
            size = k * math.sqrt(ox * ox + oy * oy + oz * oz)
            if size > self._max_n:
                k *= self._max_n / size
            fx, fy, fz = fx - k * ox, fy - k * oy, fz - k * oz
        return fx, fy, fz

    def apply(self, data: mujoco.MjData) -> None:
        """From ``start_s`` on, write the tip force (and its moment about the needle's centre
        of mass) for the state in ``data``'s kinematics into ``xfrc_applied``; held until the
        next call (the plant calls it every :attr:`hold_steps`)."""
        if data is not self._bound:
            self.bind(data)
        t_s = data.time
        if t_s >= self.params.start_s:
            self.apply_bound(t_s)

    def apply_bound(self, t_s: float) -> None:
        """:meth:`apply` on the bound data at its time ``t_s`` (s), known to be past
        ``start_s``."""
        tx, ty, tz = self._tip_xpos.tolist()
        _, _, ax, _, _, ay, _, _, az = self._needle_xmat.tolist()  # needle +z: tip to hub
        fx, fy, fz = self._force(tx, ty, tz, ax, ay, az, t_s)
        cx, cy, cz = self._needle_xipos.tolist()
        rx, ry, rz = tx - cx, ty - cy, tz - cz
        _PACK_WRENCH(
            self._xfrc, 0, fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx
        )
