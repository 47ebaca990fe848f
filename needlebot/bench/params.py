"""What the benchmark runs (:class:`BenchParams`) and the experiment settings of its runs."""

from __future__ import annotations

import math
from dataclasses import dataclass

from needlebot.controllers.mpc.settings import DEFAULT_MOTOR_SPEED_RAD_S
from needlebot.core.errors import UserError
from needlebot.experiment.spec import ControllerSpec, ExperimentConfig
from needlebot.loop import LoopParams

#: The MPC controller of the benchmark (registry name) and the PID it is compared with.
MPC_CONTROLLER = "mpc"
PID_CONTROLLER = "pid"


class BenchError(UserError):
    """Bad benchmark parameters."""


@dataclass(frozen=True)
class BenchParams:
    """What the benchmark runs (SI units).

    Attributes:
        steps: timed MPC steps per back end (the run lasts ``(steps - 1) * ts_s``).
        naive_steps: timed steps of the naive approach (slow: tens of ms per step); at most
            ``steps``.
        warmup_steps: steps of the warm-up run before each timed run (not counted).
        ts_s: control period (s).
        np_steps, nc_steps: prediction and control horizons.
        max_motor_speed_rad_s: the motor-speed limit that sets the Δu bound (rad/s).
        start_offset_m: start of the blocks (m, x_a, y_a, x_b, y_b) relative to the reference's
            first row: the run begins with a move at the Δu bound.
        amplitude_m, clip_m: the paper's sine references (SPEC §6).
        backends: QP back ends to time; empty: every back end installed here.
        realtime_duration_s: simulated time of each real-time-factor run (s).
        realtime_repeats: rounds of real-time-factor runs (physics only, MPC, PID in turn);
            the fastest round of each is reported, and the median of the ratios per round.
        qp_heavy_max_motor_speed_rad_s: a second, QP-heavy timing per back end with this lower
            motor-speed limit (rad/s), so that the Δu bound is active in most steps and the back
            ends are compared where they work; 0 skips it.
        cli_start_runs: runs of ``needlebot --help`` as a new process; their median wall time
            is ``cli_start_s``.
    """

    steps: int = 1201
    naive_steps: int = 300
    warmup_steps: int = 50
    ts_s: float = 0.01
    np_steps: int = 60
    nc_steps: int = 30
    max_motor_speed_rad_s: float = DEFAULT_MOTOR_SPEED_RAD_S
    start_offset_m: tuple[float, float, float, float] = (0.01, -0.01, -0.01, 0.01)
    amplitude_m: float = 0.0185
    clip_m: float = 0.02
    backends: tuple[str, ...] = ()
    realtime_duration_s: float = 10.0
    qp_heavy_max_motor_speed_rad_s: float = 110.0
    realtime_repeats: int = 15
    cli_start_runs: int = 10

    def __post_init__(self) -> None:
        if not isinstance(self.realtime_repeats, int) or self.realtime_repeats < 1:
            raise BenchError(
                f"realtime_repeats must be an integer >= 1, got {self.realtime_repeats!r}"
            )
        if not isinstance(self.cli_start_runs, int) or self.cli_start_runs < 1:
            raise BenchError(f"cli_start_runs must be an integer >= 1, got {self.cli_start_runs!r}")
        for name in ("steps", "naive_steps", "warmup_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < (0 if name == "warmup_steps" else 2):
                low = 0 if name == "warmup_steps" else 2
                raise BenchError(f"{name} must be an integer >= {low}, got {value!r}")
        if not (self.ts_s > 0 and math.isfinite(self.ts_s)):
            raise BenchError(f"ts_s must be positive, got {self.ts_s!r}")
        if not (self.realtime_duration_s > 0 and math.isfinite(self.realtime_duration_s)):
            raise BenchError(
                f"realtime_duration_s must be positive, got {self.realtime_duration_s!r}"
            )
        if len(self.start_offset_m) != 4:
            raise BenchError(f"start_offset_m needs 4 values, got {len(self.start_offset_m)}")


# ------------------------------------------------------------------ the model
def bench_config(params: BenchParams) -> ExperimentConfig:
    """The experiment settings of the benchmark runs: the default plant, noise-free encoders
    (quantised), seed 0 — the same plant as ``needlebot reach``, so the cached model is shared."""
    return ExperimentConfig(
        name="bench",
        controllers=(ControllerSpec(label=MPC_CONTROLLER),),
        seed=0,
        loop=LoopParams(ts_s=params.ts_s),
    )
