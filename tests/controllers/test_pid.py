"""PID on the linear surrogate: set-point, anti-windup, tuning."""

from __future__ import annotations

import numpy as np

from controllers.surrogate import (
    RHO,
    STEP,
    context,
    plant_model,
    run,
    step_ref,
)
from needlebot.controllers import create


def test_pid_reaches_setpoint():
    for name in ("pid", "pid-paper"):
        # pid-paper: the paper's gains in the velocity form (its output is a block speed)
        ctrl = create(name, context())
        Y, _ = run(ctrl, plant_model(gain=0.8 * RHO), step_ref, 300)
        # the paper's Ki/Kp leaves a slow pole (s^2 + 13 s + 2: -0.16 1/s), a ~1 % tail at 3 s
        tol = 1e-6 if name == "pid" else 0.02 * np.abs(STEP).max()
        np.testing.assert_allclose(Y[-1], STEP, atol=tol)


def test_pid_anti_windup_limits_overshoot():
    travel = 0.01
    target = np.full(4, 0.005)

    def ref(t):  # out of reach for 1.5 s (the command saturates), then back inside
        return np.full(4, 0.012) if t < 1.5 else target

    overshoot = {}
    for mode in ("clamp", "back-calculation", "none"):
        ctrl = create(
            "pid",
            context(travel_m=travel),
            anti_windup=mode,
            ki=20.0,
            feedforward=False,
            integral_band_m=float("inf"),
        )
        Y, _ = run(ctrl, plant_model(gain=0.8 * RHO), ref, 300)
        assert np.abs(Y[140, 0] - 0.8 * travel) < 1e-9  # saturated at the end-stop command
        assert Y[150:, 0].min() > target[0] - 0.5e-3  # no undershoot either
        overshoot[mode] = (Y[180:, 0] - target[0]).max()  # 0.3 s after the switch and later
        if mode != "none":
            np.testing.assert_allclose(Y[-1], target, atol=1e-6)
    for mode in ("clamp", "back-calculation"):
        assert overshoot[mode] < 0.3e-3
    assert overshoot["none"] > 2e-3  # the wound-up integrator holds the block at the stop
