"""Validation of an identified ARX model on held-out data: simulation fit, one-step prediction
error, residual whiteness."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from needlebot.core.errors import UserError
from needlebot.identification.arx import ARXModel
from needlebot.identification.estimation import check_data, first_sample

#: Residual autocorrelation lags checked for whiteness.
ACF_MAX_LAG: int = 20
#: Two-sided 95% band of a white sequence's sample autocorrelation: +- Z_95 / sqrt(N).
Z_95: float = 1.96


def fit_percent(y: ArrayLike, y_model: ArrayLike) -> float:
    """Normalised fit 100 (1 - ||y - y_model|| / ||y - mean(y)||) in %, 100 = perfect."""
    y, y_model = np.asarray(y, dtype=float), np.asarray(y_model, dtype=float)
    if y.shape != y_model.shape:
        raise UserError(f"y and y_model have different shapes {y.shape} and {y_model.shape}")
    spread = np.linalg.norm(y - y.mean())
    if spread == 0:
        raise UserError("y is constant: the fit is undefined")
    return float(100.0 * (1.0 - np.linalg.norm(y - y_model) / spread))


def autocorrelation(x: ArrayLike, max_lag: int = ACF_MAX_LAG) -> np.ndarray:
    """Sample autocorrelation r(1..max_lag) of ``x`` (mean removed), r(0) = 1: (max_lag,)."""
    v = np.asarray(x, dtype=float)
    v = v - v.mean()
    c0 = float(v @ v)
    if c0 == 0:
        return np.zeros(max_lag)
    return np.array([v[lag:] @ v[:-lag] / c0 for lag in range(1, max_lag + 1)])


@dataclass(frozen=True)
class Validation:
    """How a model does on one data set.

    Attributes:
        fit_percent: free-run simulation fit (%), see :func:`fit_percent`; -inf when the
            simulation diverges (an unstable model).
        one_step_rms: RMS one-step-ahead prediction error (units of y, m).
        sim_rms: RMS simulation error (m).
        residual_acf: (ACF_MAX_LAG,) autocorrelation of the one-step residuals, lags 1..
        acf_bound: the 95% whiteness band Z_95 / sqrt(N).
        acf_inside: fraction of the lags whose |r| lies inside the band (~0.95 for white).
        y_sim: (N,) simulated output, y_pred: (N,) one-step predictions.
    """

    fit_percent: float
    one_step_rms: float
    sim_rms: float
    residual_acf: np.ndarray
    acf_bound: float
    acf_inside: float
    y_sim: np.ndarray
    y_pred: np.ndarray

    def to_dict(self) -> dict:
        return {
            "fit_percent": finite_or_none(self.fit_percent),
            "one_step_rms_m": finite_or_none(self.one_step_rms),
            "sim_rms_m": finite_or_none(self.sim_rms),
            "residual_acf": self.residual_acf.tolist(),
            "acf_bound": self.acf_bound,
            "acf_inside": self.acf_inside,
        }


def finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def simulate_segment(model: ARXModel, u: ArrayLike, y: ArrayLike) -> np.ndarray:
    """Free-run simulation (N,) of ``model`` over a data segment, seeded with the segment's first
    measured outputs (as many as the model needs); those samples are returned as measured."""
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    k0 = first_sample(model.na, model.nb, model.nk)
    return model.simulate(u, y_init=y[:k0])


def validate(model: ARXModel, u: ArrayLike, y: ArrayLike, max_lag: int = ACF_MAX_LAG) -> Validation:
    """Validate ``model`` on (``u``, ``y``) (N,) (held-out data); metrics skip the first samples
    that seed the simulation."""
    k0 = first_sample(model.na, model.nb, model.nk)
    u, y = check_data(u, y, n_params=max_lag + 1, first=k0)
    with np.errstate(over="ignore", invalid="ignore"):  # an unstable model diverges: fit -inf
        y_sim = simulate_segment(model, u, y)
        y_pred = model.predict(u, y)
        ys, yp, yy = y_sim[k0:], y_pred[k0:], y[k0:]
        resid = yy - yp
        sim_ok = bool(np.all(np.isfinite(ys)))
        fit = fit_percent(yy, ys) if sim_ok else -np.inf
        sim_rms = float(np.sqrt(np.mean((yy - ys) ** 2))) if sim_ok else np.inf
    acf = autocorrelation(resid, max_lag)
    bound = Z_95 / np.sqrt(len(resid))
    return Validation(
        fit_percent=fit,
        one_step_rms=float(np.sqrt(np.mean(resid**2))),
        sim_rms=sim_rms,
        residual_acf=acf,
        acf_bound=float(bound),
        acf_inside=float(np.mean(np.abs(acf) <= bound)),
        y_sim=y_sim,
        y_pred=y_pred,
    )
