"""The MPC's per-axis prediction matrices, built once from an ARX model (the derivation is in
``docs/controllers.md``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from needlebot.controllers.mpc.settings import MPCConfigError, MPCSettings
from needlebot.identification.arx import ARXModel, realisation

#: A fractional delay below this (in periods) is treated as a whole number of periods.
_FRACTION_EPS = 1e-6


@dataclass(frozen=True, eq=False)
class AxisPrediction:
    """One axis's matrices. ``A, B, C``: plant realisation (state ``s``); ``psi`` (Np, n+1) and
    ``theta`` (Np, Nc): condensed prediction of the tracked outputs ``y(k+j0) … y(k+j0+Np-1)``
    from ``ξ = [s; u(k-1)]`` and ΔU; ``theta_tail`` (Np, Np-Nc): their response to the moves
    ``Δu(k+Nc) … Δu(k+Np-1)``; ``j0`` the first tracked lag (the input delay); ``na`` the
    number of outputs in ``s``; ``n_inputs`` the number of past inputs in ``s``; ``gain`` the
    static gain (m/rad)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    psi: np.ndarray
    theta: np.ndarray
    theta_tail: np.ndarray
    j0: int
    na: int
    n_inputs: int
    gain: float


def effective_arx(arx: ARXModel, delay_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(a, b, nk) of ``arx`` seen from the controller: nk >= 1, and a command delay
    ``delay_s`` (s) folded in as ``nk += D`` and ``b = conv(b, [1-f, f])`` (delay = (D+f) Ts)."""
    a = arx.a.copy() if arx.na else np.zeros(1)
    b = arx.b.copy()
    nk = max(int(arx.nk), 1)
    if delay_s < 0:
        raise MPCConfigError(f"delay_s must be >= 0, got {delay_s}")
    periods = delay_s / ts_s
    whole = int(math.floor(periods + _FRACTION_EPS))
    frac = periods - whole
    if frac > _FRACTION_EPS:
        b = np.convolve(b, [1.0 - frac, frac])
    return a, b, nk + whole


def condensed_prediction(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, j0: int, np_steps: int, nc_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """(Ψ (Np, n+1), Θ (Np, Nc)) such that the outputs ``y(k+j0) … y(k+j0+Np-1) = Ψ ξ(k) + Θ ΔU``
    with ``ξ = [s; u(k-1)]`` and ``ΔU = [Δu(k) … Δu(k+Nc-1)]`` (Nc may be up to Np)."""
    n = A.shape[0]
    Am = np.block([[A, B], [np.zeros((1, n)), np.ones((1, 1))]])
    Bm = np.vstack([B, np.ones((1, 1))])
    Cm = np.hstack([C, np.zeros((1, 1))])
    last = j0 + np_steps - 1
    # Markov parameters h[i] = Cm Am^i Bm and free responses Cm Am^j.
    rows = np.empty((last + 1, n + 1))
    markov = np.empty(last + 1)
    power = np.eye(n + 1)
    for i in range(last + 1):
        markov[i] = (Cm @ power @ Bm)[0, 0]
        power = Am @ power
        rows[i] = (Cm @ power)[0]  # Cm Am^(i+1)
    psi = rows[j0 - 1 : last]  # lags j0..last
    # theta[r, i] = h[j0 + r - 1 - i] for the moves before the output's lag, else 0
    lag = (j0 - 1) + np.arange(np_steps)[:, None] - np.arange(nc_steps)[None, :]
    theta = np.where(lag >= 0, markov[np.maximum(lag, 0)], 0.0)
    return psi, theta


#: Per process, the axes built so far by what determines them: a sweep's worker builds the
#: same delay cores case after case (the model is identified once per experiment). The cached
#: arrays are read-only, so that a core can never change another's.
_AXES: dict[tuple, AxisPrediction] = {}
_AXES_MAX = 512


def build_axis(arx: ARXModel, delay_s: float, ts_s: float, s: MPCSettings) -> AxisPrediction:
    """The per-axis prediction matrices for settings ``s`` (delay 0 unless compensated); built
    once per process for each model axis, delay, period and horizon (arrays read-only)."""
    key = (
        arx.a.tobytes(),
        arx.b.tobytes(),
        int(arx.nk),
        float(delay_s if s.delay_compensation != "off" else 0.0),
        float(ts_s),
        s.np_steps,
        s.nc_steps,
        s.input_tail,
    )
    axis = _AXES.get(key)
    if axis is None:
        axis = _build_axis(arx, delay_s, ts_s, s)
        for name in ("A", "B", "C", "psi", "theta", "theta_tail"):
            getattr(axis, name).flags.writeable = False
        if len(_AXES) >= _AXES_MAX:
            _AXES.clear()
        _AXES[key] = axis
    return axis


def _build_axis(arx: ARXModel, delay_s: float, ts_s: float, s: MPCSettings) -> AxisPrediction:
    a, b, nk = effective_arx(arx, delay_s if s.delay_compensation != "off" else 0.0, ts_s)
    A, B, C = realisation(a, b, nk)
    # Every move up to Δu(k+Np-1): the first Nc are the decision variables, the rest the tail.
    psi, theta_all = condensed_prediction(A, B, C, nk, s.np_steps, s.np_steps)
    gain = float(b.sum() / (1.0 + a.sum()))
    if s.input_tail == "reference" and not (math.isfinite(gain) and gain != 0.0):
        raise MPCConfigError(
            f"input_tail='reference' needs a finite non-zero static gain, the model has {gain}"
        )
    theta, tail = theta_all[:, : s.nc_steps].copy(), theta_all[:, s.nc_steps :].copy()
    return AxisPrediction(A, B, C, psi, theta, tail, nk, len(a), A.shape[0] - len(a), gain)


def tail_response(ax: AxisPrediction, nc_steps: int, tail: str) -> np.ndarray:
    """(Np, Np) matrix T: the outputs' response to the tail moves is ``T r_g`` (m), with ``r_g``
    (Np,) the reference rows ``j0 … j0+Np-1`` (m) of the axis; zero for ``tail="hold"``."""
    npred = ax.theta.shape[0]
    T = np.zeros((npred, npred))
    if tail == "hold" or nc_steps >= npred:
        return T
    # Δu(k+m) = (r_g[m] - r_g[m-1]) / G for m = Nc .. Np-1.
    diff = np.zeros((npred - nc_steps, npred))
    m = np.arange(nc_steps, npred)
    diff[m - nc_steps, m] = 1.0
    diff[m - nc_steps, m - 1] = -1.0
    return ax.theta_tail @ diff / ax.gain


def error_matrix(axes: list[AxisPrediction], s: MPCSettings, rho_m_per_rad: float) -> np.ndarray:
    """E (4 Np, 4 Np), block diagonal: the scaled free-response error's dependence on the
    gathered reference, ``(T_i - I) / rho`` per axis (T from :func:`tail_response`)."""
    eye = np.eye(s.np_steps)
    return sla.block_diag(
        *[(tail_response(ax, s.nc_steps, s.input_tail) - eye) / rho_m_per_rad for ax in axes]
    )
