"""Rigid point registration (SVD), its residuals, FRE, and Fitzpatrick's predicted TRE.

Fitzpatrick, West & Maurer (1998): the expected squared target registration error at r is
TRE^2(r) = FLE^2 / N * (1 + 1/3 * sum_k d_k^2 / f_k^2), with d_k the distance of r from the
fiducials' k-th principal axis and f_k the RMS distance of the fiducials from it. FLE is
estimated from the fit itself: E[FRE^2] = (1 - 2 / N) FLE^2.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from needlebot.ct import rigid


def rigid_fit(source_mm: ArrayLike, target_mm: ArrayLike) -> np.ndarray:
    """4 x 4 rigid transform (a proper rotation) minimising sum |T(source) - target|^2;
    both (N, 3) with N >= 3."""
    a = np.asarray(source_mm, dtype=float)
    b = np.asarray(target_mm, dtype=float)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    sign = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rot = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    return rigid.compose(rot, cb - rot @ ca)


def fre_mm(residuals_mm: ArrayLike) -> float:
    """Fiducial registration error: RMS of the residual distances (mm)."""
    r = np.asarray(residuals_mm, dtype=float)
    return float(np.sqrt(np.mean(r**2)))


def fle_from_fre(fre: float, n: int) -> float:
    """FLE (mm, RMS 3-D) estimated from an FRE over ``n`` fiducials."""
    return float(fre * np.sqrt(n / (n - 2))) if n > 2 else float("nan")


def fitzpatrick_tre(fiducials_mm: ArrayLike, target_mm: ArrayLike, fle_mm: float) -> float:
    """Predicted RMS TRE (mm) at ``target_mm`` (3,) for fiducials (N, 3) localised with an RMS
    3-D error ``fle_mm``, all in one frame."""
    f = np.asarray(fiducials_mm, dtype=float)
    centre = f.mean(axis=0)
    x = f - centre
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    r = np.asarray(target_mm, dtype=float) - centre
    ratio = 0.0
    for axis in vt:
        d2 = r @ r - (r @ axis) ** 2
        f2 = np.mean(np.sum(x**2, axis=1) - (x @ axis) ** 2)
        ratio += d2 / f2
    return float(np.sqrt(fle_mm**2 / len(f) * (1.0 + ratio / 3.0)))
