"""A controller plug-in outside needlebot, found through the ``needlebot.controllers`` entry
point declared in ``nb_integral_plugin-0.1.dist-info/entry_points.txt``.

Integral action on the block position: every period the motor-angle command moves by
``gain * (reference - measured) / m_per_rad`` and is clipped to the travel limits, so the
blocks settle on the reference whatever the friction.
"""

import numpy as np


class IntegralController:
    preview_steps = 1

    def __init__(self, context, gain=0.3):
        if not 0 < gain < 1:
            raise ValueError(f"gain must be in (0, 1), got {gain}")
        self.name = "nb-integral"
        self.context = context
        self.gain = gain
        self.u = np.zeros(4)
        self.steps = 0

    def reset(self, measurement, u0_rad):
        self.u = np.array(u0_rad, dtype=float)
        self.steps = 0

    def step(self, measurement, reference_m):
        error_m = reference_m[0] - measurement.blocks_m
        self.u = np.clip(
            self.u + self.gain * error_m / self.context.m_per_rad,
            self.context.u_min_rad,
            self.context.u_max_rad,
        )
        self.steps += 1
        return self.u.copy()

    def stats(self):
        return {"steps": float(self.steps)}


def make(context, **settings):
    return IntegralController(context, **settings)
