"""Settings of the MPC (a frozen dataclass; choices as ``Literal``) and its error class."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_DELAY_MS, MAX_HORIZON_STEPS

if TYPE_CHECKING:  # pragma: no cover
    from needlebot.controllers.base import ControlContext

#: Motor speed bound (rad/s, 3000 rpm) when neither the settings nor the context give one.
DEFAULT_MOTOR_SPEED_RAD_S = 100.0 * math.pi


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
            (inf: no Δu bound); None: the context's ``max_motor_speed_rad_s`` (the drive's
            limit), or :data:`DEFAULT_MOTOR_SPEED_RAD_S` when the context has none.
        travel_bounds: enforce the context's u_min/u_max (the blocks' travel).
        delay_compensation: the command delay the prediction runs through: ``"learned"``
            (learned from the link's echoes, starting from ``initial_delay_ms``; see
            ``needlebot.controllers.mpc.delay``), ``"known"`` (the context's ``delay_s``, which
            must then be given) or ``"off"`` (none: the paper's MPC).
        initial_delay_ms: ``"learned"``: the delay assumed until the link gives an estimate
            (ms), 0..``max_delay_ms``; None (the default): ``max_delay_ms``, the longest it
            plans for (a longer assumed delay than the true one only waits in the robot's
            playout, or, applied on arrival, slows the first response; a shorter one makes the
            first moves overshoot).
        max_delay_ms: ``"learned"``: the largest delay it will predict through (ms); sets the
            preview the controller asks for.
        delay_quantile: ``"learned"``: the quantile of the uplink delay samples at which the
            commands are planned to take effect (packets later than that are bridged by the
            previous plan), 0.5..1.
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

    np_steps: int = field(
        default=60, metadata=bounds(1, MAX_HORIZON_STEPS, "periods", integer=True)
    )
    nc_steps: int = field(default=30, metadata=bounds(1, MAX_HORIZON_STEPS, "moves", integer=True))
    input_tail: Literal["reference", "hold"] = "reference"
    track: Literal["blocks", "tip"] = "blocks"
    output_weight: float = field(default=1.0, metadata=bounds(0.0, 1e12, low_open=True))
    du_weight: float = field(default=0.02, metadata=bounds(0.0, 1e12, low_open=True))
    tip_block_weight: float = field(default=1e-3, metadata=bounds(0.0, 1e12))
    max_motor_speed_rad_s: float | None = field(
        default=None, metadata=bounds(0.0, math.inf, "rad/s", low_open=True)
    )
    travel_bounds: bool = True
    delay_compensation: Literal["learned", "known", "off"] = "learned"
    initial_delay_ms: float | None = field(default=None, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    max_delay_ms: float = field(default=500.0, metadata=bounds(0.0, MAX_DELAY_MS, "ms"))
    delay_quantile: float = field(default=0.99, metadata=bounds(0.5, 1.0))
    offset_free: bool = True
    disturbance_gain: float = field(default=0.5, metadata=bounds(0.0, 1.0, low_open=True))
    backend: str = "daqp"
    eps_abs: float = field(default=1e-9, metadata=bounds(0.0, 1.0, low_open=True))
    max_iter: int = field(default=4000, metadata=bounds(1, 10_000_000, integer=True))
    fast_path: bool = True
    naive: bool = False
    naive_solver: str = "osqp"

    def __post_init__(self) -> None:
        check_fields(self, "mpc")
        if self.nc_steps > self.np_steps:
            raise MPCConfigError(
                f"need 1 <= nc_steps <= np_steps, got nc_steps={self.nc_steps}, "
                f"np_steps={self.np_steps}"
            )
        if self.initial_delay_ms is not None and self.initial_delay_ms > self.max_delay_ms:
            raise MPCConfigError(
                f"need 0 <= initial_delay_ms <= max_delay_ms <= {MAX_DELAY_MS:g} ms, got "
                f"initial_delay_ms={self.initial_delay_ms}, max_delay_ms={self.max_delay_ms}"
            )


def resolved_delay_s(context: ControlContext, settings: MPCSettings) -> float:
    """The fixed delay (s) a core MPC predicts through: 0 for ``"off"``, the context's for
    ``"known"`` (MPCConfigError naming the setting when it is not given), the prior
    ``initial_delay_ms`` (else ``max_delay_ms``) for ``"learned"``."""
    mode = settings.delay_compensation
    if mode == "off":
        return 0.0
    if mode == "known":
        if context.delay_s is None:
            raise MPCConfigError(
                "delay_compensation = 'known' needs the command delay in the context "
                "(ControlContext.delay_s), but it is not given; use 'learned' to learn it from "
                "the link"
            )
        return float(context.delay_s)
    return prior_delay_ms(settings) * 1e-3


def prior_delay_ms(settings: MPCSettings) -> float:
    """The delay (ms) a learned-delay MPC assumes before the link's first estimate."""
    if settings.initial_delay_ms is None:
        return settings.max_delay_ms
    return settings.initial_delay_ms


def motor_speed_bound_rad_s(context: ControlContext, settings: MPCSettings) -> float:
    """The motor speed (rad/s) behind the Δu bound: the setting, else the context's (the
    drive's limit), else :data:`DEFAULT_MOTOR_SPEED_RAD_S`."""
    if settings.max_motor_speed_rad_s is not None:
        return float(settings.max_motor_speed_rad_s)
    if context.max_motor_speed_rad_s is not None:
        return float(context.max_motor_speed_rad_s)
    return DEFAULT_MOTOR_SPEED_RAD_S


#: The paper's formulation (``mpc-paper``): identity weights (in consistent units), measured
#: outputs in the state, no disturbance model, the delay ignored, the input held after Nc.
PAPER_MPC_SETTINGS: dict[str, object] = {
    "input_tail": "hold",
    "output_weight": 1.0,
    "du_weight": 1.0,
    "delay_compensation": "off",
    "offset_free": False,
}
