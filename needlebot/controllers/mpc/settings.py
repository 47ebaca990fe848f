"""Settings of the MPC (a frozen dataclass; choices as ``Literal``) and its error class."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from needlebot.errors import UserError

#: Longest prediction horizon accepted (control periods): the condensed matrices grow as Np².
MAX_HORIZON_STEPS = 2000


class MPCConfigError(UserError):
    """Bad MPC settings or a model the MPC cannot use."""


@dataclass(frozen=True)
class MPCSettings:
    """MPC settings (SI units); the formulation is in ``docs/controllers.md``.

    Attributes:
        np_steps: prediction horizon Np (control periods).
        nc_steps: control horizon Nc (moves), 1 <= Nc <= Np.
        input_tail: the input beyond Nc in the prediction: ``"reference"`` (follows the
            reference, ``Δu = Δr / G``) or ``"hold"`` (the paper: held).
        track: ``"blocks"`` (block coordinates; four decoupled QPs) or ``"tip"`` (the needle tip
            through the Jacobian of the kinematics at the reference; one coupled QP).
        output_weight: weight w_y on the squared output error (block or tip, m²).
        du_weight: weight w_Δu on the squared block travel of a move, (ρ Δu)² (m²).
        tip_block_weight: tip mode only: weight on the block error, which fixes the redundant
            degree of freedom (relative to ``output_weight``).
        max_motor_speed_rad_s: motor speed limit (rad/s); the Δu bound is this times Ts
            (inf: no Δu bound).
        travel_bounds: enforce the context's u_min/u_max (the blocks' travel).
        delay_compensation: predict through the context's command delay.
        offset_free: parallel model plus output-disturbance estimate.
        disturbance_gain: filter gain g of the disturbance estimate, 0 < g <= 1 (1: no filter).
        backend: QP back end: ``"daqp"``, ``"osqp"`` or a qpsolvers solver name
            (``"qpsolvers:<name>"``).
        eps_abs: back-end tolerance (the applied move is projected onto the bounds anyway).
        max_iter: back-end iteration limit.
        fast_path: use the unconstrained optimum when it violates no bound (exact: it is then
            the QP's solution) and call the back end only otherwise.
        naive: rebuild the whole QP and call ``qpsolvers.solve_qp`` every step (benchmark).
        naive_solver: the qpsolvers solver of the naive path.
    """

    np_steps: int = 60
    nc_steps: int = 30
    input_tail: Literal["reference", "hold"] = "reference"
    track: Literal["blocks", "tip"] = "blocks"
    output_weight: float = 1.0
    du_weight: float = 0.02
    tip_block_weight: float = 1e-3
    max_motor_speed_rad_s: float = 100.0 * math.pi
    travel_bounds: bool = True
    delay_compensation: bool = True
    offset_free: bool = True
    disturbance_gain: float = 0.5
    backend: str = "daqp"
    eps_abs: float = 1e-9
    max_iter: int = 4000
    fast_path: bool = True
    naive: bool = False
    naive_solver: str = "osqp"

    def __post_init__(self) -> None:
        if self.np_steps < 1 or self.nc_steps < 1 or self.nc_steps > self.np_steps:
            raise MPCConfigError(
                f"need 1 <= nc_steps <= np_steps, got nc_steps={self.nc_steps}, "
                f"np_steps={self.np_steps}"
            )
        if self.np_steps > MAX_HORIZON_STEPS:
            raise MPCConfigError(
                f"np_steps = {self.np_steps} is beyond the limit of {MAX_HORIZON_STEPS}"
            )
        for name in ("output_weight", "du_weight"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise MPCConfigError(f"{name} must be finite and > 0, got {value}")
        if not self.tip_block_weight >= 0:
            raise MPCConfigError(f"tip_block_weight must be >= 0, got {self.tip_block_weight}")
        if not self.max_motor_speed_rad_s > 0:
            raise MPCConfigError(
                f"max_motor_speed_rad_s must be > 0 (inf for no limit), "
                f"got {self.max_motor_speed_rad_s}"
            )
        if not 0 < self.disturbance_gain <= 1:
            raise MPCConfigError(f"disturbance_gain must be in (0, 1], got {self.disturbance_gain}")
        if not (self.eps_abs > 0 and math.isfinite(self.eps_abs)):
            raise MPCConfigError(f"eps_abs must be finite and > 0, got {self.eps_abs}")
        if self.max_iter < 1:
            raise MPCConfigError(f"max_iter must be >= 1, got {self.max_iter}")


#: The paper's formulation (``mpc-paper``): identity weights (in consistent units), measured
#: outputs in the state, no disturbance model, the delay ignored, the input held after Nc.
PAPER_MPC_SETTINGS: dict[str, object] = {
    "input_tail": "hold",
    "output_weight": 1.0,
    "du_weight": 1.0,
    "delay_compensation": False,
    "offset_free": False,
}
