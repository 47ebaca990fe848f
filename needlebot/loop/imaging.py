"""The ``[loop.imaging]`` tip measurement: one image's tip (robot frame, m) per call.

:func:`tip_imaging` makes the source a :class:`~needlebot.loop.closed_loop.Loop` calls at each
image instant; the loop itself keeps the rate and the delay.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from needlebot.loop.params import ImagingParams


class TipImaging(Protocol):
    def measure(self, tip_m: np.ndarray, blocks_m: np.ndarray) -> np.ndarray:
        """The tip (3,) m seen in one image of the needle whose true tip is ``tip_m`` (3,) m
        with the blocks at ``blocks_m`` (4,) m (a_x, a_y, b_x, b_y)."""
        ...


class NoisyTip:
    """The true tip plus Gaussian noise of ``noise_m`` per coordinate (m), from ``rng``."""

    def __init__(self, noise_m: float, rng: np.random.Generator):
        self.noise_m = noise_m
        self.rng = rng

    def measure(self, tip_m: np.ndarray, blocks_m: np.ndarray) -> np.ndarray:
        return tip_m + self.rng.normal(0.0, self.noise_m, 3)


def tip_imaging(params: ImagingParams, rng: np.random.Generator, seed: int) -> TipImaging:
    """The source ``params.source`` names; ``"noise"`` draws from ``rng`` (the loop's), ``"ct"``
    seeds its image noise with ``seed``."""
    if params.source == "ct":
        from needlebot.ct.tip_imaging import CtTipImaging

        return CtTipImaging.make(
            params.slab_up_mm, params.slab_margin_mm, params.pixel_mm, params.slice_mm, seed
        )
    return NoisyTip(params.noise_m, rng)
