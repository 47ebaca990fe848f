"""The linear surrogate of the plant the controller tests run on.

The surrogate axis: 2nd-order ARX, poles 0.3 and 0.1 at Ts = 0.01 s (a ~20 Hz position servo),
input delay nk = 1, static gain m_per_rad = 0.002 / (2 pi) m/rad.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from needlebot.controllers import Measurement
from needlebot.controllers.base import ControlContext
from needlebot.identification.arx import ARXModel, PlantModel
from needlebot.kinematics import Geometry

RHO = 0.002 / (2 * np.pi)
TS = 0.01
ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------- surrogate
def axis(gain: float = RHO, poles=(0.3, 0.1), nk: int = 1) -> ARXModel:
    a = np.array([-(poles[0] + poles[1]), poles[0] * poles[1]])
    return ARXModel(a=a, b=np.array([gain * (1 + a.sum())]), nk=nk, ts_s=TS)


def plant_model(**kw) -> PlantModel:
    return PlantModel(axes=tuple(axis(**kw) for _ in range(4)), ts_s=TS)


def context(model=None, delay_s=0.0, travel_m=None) -> ControlContext:
    g = Geometry()
    umax = (g.q_max if travel_m is None else np.full(4, travel_m)) / RHO
    return ControlContext(
        ts_s=TS,
        geometry=g,
        m_per_rad=RHO,
        model=model or plant_model(),
        delay_s=delay_s,
        u_min_rad=-umax,
        u_max_rad=umax,
    )


class LinearPlant:
    """ARX axes driven by the command delayed by ``delay_steps``; starts at rest on ``u0``."""

    def __init__(self, model: PlantModel, delay_steps: int = 0, u0=None, hist: int = 64):
        u0 = np.zeros(4) if u0 is None else np.asarray(u0, float)
        self.axes = model.axes
        self.yh = np.array([np.full(hist, a.static_gain * u0[i]) for i, a in enumerate(self.axes)])
        self.uh = np.tile(np.asarray(u0, float)[:, None], (1, hist))
        self.queue = [np.array(u0, float)] * delay_steps

    def output(self) -> np.ndarray:
        return np.array(
            [
                -a.a @ self.yh[i, : a.na] + a.b @ self.uh[i, a.nk - 1 : a.nk - 1 + a.nb]
                for i, a in enumerate(self.axes)
            ]
        )

    def apply(self, u_sent: np.ndarray) -> None:
        y = self.output()
        self.queue.append(np.array(u_sent, float))
        ua = self.queue.pop(0)
        self.yh = np.roll(self.yh, 1, axis=1)
        self.yh[:, 0] = y
        self.uh = np.roll(self.uh, 1, axis=1)
        self.uh[:, 0] = ua


def run(ctrl, model, ref_fn, n, delay_steps=0, dist=None, noise=0.0, seed=0):
    """Closed loop for n periods; returns outputs Y (n, 4) (m) and commands U (n, 4) (rad)."""
    rng = np.random.default_rng(seed)
    dist = np.zeros(4) if dist is None else dist
    p = LinearPlant(model, delay_steps)
    Y, U = np.zeros((n, 4)), np.zeros((n, 4))
    ctrl.reset(Measurement(0.0, p.output() + dist), np.zeros(4))
    for k in range(n):
        y = p.output() + dist
        ref = np.array([ref_fn((k + i) * TS) for i in range(ctrl.preview_steps)])
        U[k] = ctrl.step(Measurement(k * TS, y + noise * rng.standard_normal(4)), ref)
        p.apply(U[k])
        Y[k] = y
    return Y, U


def sines(t: float) -> np.ndarray:
    """SPEC §6 references (m)."""
    return np.clip(
        0.0185 * np.array([np.sin(t), np.sin(2 * t), np.sin(t + np.pi), np.sin(2 * t + np.pi)]),
        -0.02,
        0.02,
    )


STEP = np.array([0.006, -0.004, 0.003, 0.005])


def step_ref(t: float) -> np.ndarray:
    return STEP * (t >= 0.05)
