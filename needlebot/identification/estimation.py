"""ARX order selection and parameter estimation from input/output data (paper §3.1, eqs. 20–27).

Convention (:mod:`~needlebot.identification.arx`):
y(k) + sum_i a_i y(k-i) = sum_j b_j u(k-nk-j) + e(k).

Scaling: u is a motor angle (tens of rad) and y a block position (mm, i.e. 1e-3 m), so every
routine here divides u and y by their RMS before building matrices (conditioning), and returns
coefficients in SI (b in m/rad). The a_i are scale-free; b scales by rms(y) / rms(u).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike

from needlebot.core.errors import UserError
from needlebot.identification.arx import ARXModel

#: Default Kalman settings, in normalised units (u, y divided by their RMS). The parameter
#: random walk (eq. 26) has variance KALMAN_Q per sample; P0 is a vague prior.
KALMAN_Q: float = 1e-10
KALMAN_P0: float = 1e4
#: A growth of DR(n) over DR(n-1) by at least this factor counts as significant (one decade).
DR_GROWTH_THRESHOLD: float = 10.0
#: Input-covariance condition number beyond which an input is not persistently exciting.
PE_COND_LIMIT: float = 1e8
#: Cap on log values before exp (a singular H*(n) gives infinite ratios).
_LOG_CAP: float = 700.0


class IdentificationDataError(UserError):
    """Input/output data that cannot be used for identification; the message says why."""


# ---------------------------------------------------------------------------- input checks
def check_data(
    u: ArrayLike, y: ArrayLike, n_params: int = 0, first: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Validate and return ``u``, ``y`` as float (N,) arrays.

    Raises :class:`IdentificationDataError` (a ValueError) when they are not 1-D, differ in
    length, hold NaN or inf, are identically zero, or when the ``N - first`` usable equations
    do not exceed ``n_params`` (too few samples for the order).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    for name, arr in (("u", u), ("y", y)):
        if arr.ndim != 1:
            raise IdentificationDataError(f"{name} must be 1-D (N,), got shape {arr.shape}")
    if len(u) != len(y):
        raise IdentificationDataError(f"u and y have different lengths: {len(u)} and {len(y)}")
    for name, arr in (("u", u), ("y", y)):
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.argmax(bad))
            raise IdentificationDataError(
                f"{name} contains NaN or inf (first at index {i}: {arr[i]})"
            )
        if not np.any(arr):
            raise IdentificationDataError(f"{name} is identically zero: nothing to identify")
    n_eq = len(y) - first
    if n_eq <= n_params:
        raise IdentificationDataError(
            f"too few samples for the order: {len(y)} samples give {max(n_eq, 0)} equations "
            f"for {n_params} parameters (need more than {n_params})"
        )
    return u, y


def _check_orders(na: int, nb: int, nk: int) -> None:
    for name, value, low in (("na", na, 0), ("nb", nb, 1), ("nk", nk, 0)):
        if int(value) != value or value < low:
            raise UserError(f"{name} must be an integer >= {low}, got {value!r}")


def first_sample(na: int, nb: int, nk: int) -> int:
    """Index of the first sample whose regressor uses only measured data."""
    return max(na, nk + nb - 1)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def regressors(
    u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int
) -> tuple[np.ndarray, np.ndarray]:
    """ARX regression matrix and target for samples k = k0..N-1 (k0 = :func:`first_sample`).

    Row k: [-y(k-1), ..., -y(k-na), u(k-nk), ..., u(k-nk-nb+1)] (eq. 27's H(k) generalised);
    returns (Phi (N-k0, na+nb), y[k0:]).
    """
    k0 = first_sample(na, nb, nk)
    n = len(y)
    cols = [-y[k0 - i : n - i] for i in range(1, na + 1)]
    cols += [u[k0 - nk - j : n - nk - j] for j in range(nb)]
    return np.column_stack(cols), y[k0:]


def _normalised(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    su, sy = _rms(u), _rms(y)
    return u / su, y / sy, su, sy


def _to_si(theta_n: np.ndarray, na: int, su: float, sy: float) -> np.ndarray:
    """Normalised [a, b] -> SI: a unchanged, b * rms(y) / rms(u). Works on (..., na+nb)."""
    theta = np.array(theta_n, dtype=float, copy=True)
    theta[..., na:] *= sy / su
    return theta


# ---------------------------------------------------------------------------- order selection
def hankel_matrix(u: np.ndarray, y: np.ndarray, order: int) -> np.ndarray:
    """The paper's H*_n (eq. 22) for ``order`` = n: rows [y(k+n-1) .. y(k), u(k+n-1) .. u(k)],
    k = 1..L with L = N - n + 1 (0-based: k = 0..N-n). Shape (L, 2n)."""
    n, big_n = order, len(y)
    L = big_n - n + 1
    ycols = [y[n - 1 - i : n - 1 - i + L] for i in range(n)]
    ucols = [u[n - 1 - i : n - 1 - i + L] for i in range(n)]
    return np.column_stack(ycols + ucols)


@dataclass(frozen=True)
class DeterminantRatioTest:
    """Result of the determinant-ratio order test (eqs. 21–22) on normalised data.

    Attributes:
        orders: (M,) candidate orders 1..max_order.
        log_det: (M + 1,) natural log of det H*(n) for n = 1..max_order+1, H*(n) = H_n^T H_n / L.
        ratio: (M,) DR(n) = det H*(n) / det H*(n+1).
        growth: (M,) DR(n) / DR(n-1), with DR(0) = 1 / det H*(1) (det H*(0) = 1).
        cond: (M + 1,) condition numbers of H*(n), n = 1..max_order+1.
        input_cond: (M + 1,) condition numbers of the input block of H*(n) (the n x n input
            covariance): large means the input is not persistently exciting of order n.
        growth_threshold: what counts as a significant growth of DR.
        order: the selected order: the last n at which DR grows by at least
            ``growth_threshold`` over DR(n-1) (beyond it DR stays on its noise plateau), 1 if none.
    """

    orders: np.ndarray
    log_det: np.ndarray
    ratio: np.ndarray
    growth: np.ndarray
    cond: np.ndarray
    input_cond: np.ndarray
    growth_threshold: float
    order: int

    @property
    def persistently_exciting(self) -> bool:
        """Whether the input block of every H*(n) is well conditioned (< :data:`PE_COND_LIMIT`)."""
        return bool(np.all(self.input_cond < PE_COND_LIMIT))

    def to_dict(self) -> dict:
        return {
            "orders": self.orders.tolist(),
            "log10_det": (self.log_det / np.log(10)).tolist(),
            "ratio": self.ratio.tolist(),
            "growth": self.growth.tolist(),
            "cond": self.cond.tolist(),
            "input_cond": self.input_cond.tolist(),
            "growth_threshold": self.growth_threshold,
            "persistently_exciting": self.persistently_exciting,
            "order": int(self.order),
        }


def determinant_ratio_test(
    u: ArrayLike, y: ArrayLike, max_order: int = 5, growth_threshold: float = DR_GROWTH_THRESHOLD
) -> DeterminantRatioTest:
    """The determinant-ratio test for orders 1..``max_order`` (see :class:`DeterminantRatioTest`).

    For data from an order-n system with noise, DR(m) climbs to a plateau set by the noise at
    m = n and stays there (H*(m+1) is near-singular for every m >= n); the paper's rule, "only
    DR(n) grows significantly over DR(n-1)", is read as: the last significant growth.
    A singular H*(n) (a noise-free sine) gives DR = inf or nan; ``cond`` and ``input_cond`` show it.
    """
    if int(max_order) != max_order or max_order < 1:
        raise UserError(f"max_order must be an integer >= 1, got {max_order!r}")
    if not growth_threshold > 1:
        raise UserError(f"growth_threshold must be > 1, got {growth_threshold!r}")
    m = int(max_order)
    u, y = check_data(u, y, n_params=2 * (m + 1), first=m)
    un, yn, _, _ = _normalised(u, y)
    log_det = np.empty(m + 1)
    cond = np.empty(m + 1)
    input_cond = np.empty(m + 1)
    for n in range(1, m + 2):
        h = hankel_matrix(un, yn, n)
        hs = h.T @ h / len(h)
        sign, ld = np.linalg.slogdet(hs)
        log_det[n - 1] = ld if sign > 0 else -np.inf
        cond[n - 1] = np.linalg.cond(hs)
        input_cond[n - 1] = np.linalg.cond(hs[n:, n:])
    with np.errstate(invalid="ignore"):
        log_ratio = log_det[:-1] - log_det[1:]
        prev = np.concatenate([[-log_det[0]], log_ratio[:-1]])
        log_growth = log_ratio - prev
    ratio = np.exp(np.minimum(log_ratio, _LOG_CAP))
    growth = np.exp(np.minimum(log_growth, _LOG_CAP))
    significant = np.flatnonzero(np.nan_to_num(log_growth, nan=0.0) >= np.log(growth_threshold))
    order = int(significant[-1]) + 1 if len(significant) else 1
    return DeterminantRatioTest(
        np.arange(1, m + 1),
        log_det,
        ratio,
        growth,
        cond,
        input_cond,
        float(growth_threshold),
        order,
    )


def determinant_ratio(u: ArrayLike, y: ArrayLike, max_order: int = 5) -> np.ndarray:
    """DR(n) = det H*(n) / det H*(n+1) (eq. 21) for n = 1..max_order: (max_order,)."""
    return determinant_ratio_test(u, y, max_order).ratio


def select_order(
    u: ArrayLike, y: ArrayLike, max_order: int = 5, growth_threshold: float = DR_GROWTH_THRESHOLD
) -> int:
    """The model order by the determinant-ratio test (see :func:`determinant_ratio_test`).

    Raises :class:`IdentificationDataError` when the input is not persistently exciting of
    order max_order + 1 (a plain sine is of order 2 only): the test is then meaningless.
    """
    test = determinant_ratio_test(u, y, max_order, growth_threshold)
    if not test.persistently_exciting:
        bad = int(np.argmax(test.input_cond >= PE_COND_LIMIT)) + 1
        raise IdentificationDataError(
            f"the input is not persistently exciting of order {bad} (input block of H*({bad}) "
            f"has condition number {test.input_cond[bad - 1]:.3g}); the determinant-ratio test is "
            "ill-conditioned: use a PRBS or multisine"
        )
    return test.order


# ---------------------------------------------------------------------------- estimators
def fit_arx_least_squares(
    u: ArrayLike, y: ArrayLike, na: int = 2, nb: int = 1, nk: int = 0, ts_s: float = 0.01
) -> ARXModel:
    """Batch least-squares ARX fit; returns an :class:`ARXModel` (b in units of y/u, e.g. m/rad)
    with ``noise_std`` the RMS equation error (units of y)."""
    _check_orders(na, nb, nk)
    k0 = first_sample(na, nb, nk)
    u, y = check_data(u, y, n_params=na + nb, first=k0)
    un, yn, su, sy = _normalised(u, y)
    phi, target = regressors(un, yn, na, nb, nk)
    theta_n, *_ = np.linalg.lstsq(phi, target, rcond=None)
    resid = target - phi @ theta_n
    theta = _to_si(theta_n, na, su, sy)
    return ARXModel(theta[:na], theta[na:], nk=nk, ts_s=ts_s, noise_std=_rms(resid) * sy)


def fit_arx_kalman(
    u: ArrayLike,
    y: ArrayLike,
    na: int = 2,
    nb: int = 1,
    nk: int = 0,
    ts_s: float = 0.01,
    q: float = KALMAN_Q,
    r: float | None = None,
    p0: float = KALMAN_P0,
) -> ARXModel:
    """Online ARX estimate with the paper's Kalman filter (eqs. 23–27), via filterpy.

    State X = [a_1..a_na, b_0..b_(nb-1)] (normalised units), random walk X(k+1) = X(k) + W(k)
    with Cov W = ``q`` I; measurement y(k) = H(k) X(k) + e(k) with H(k) the regressor row and
    Var e = ``r`` (normalised units; None = the least-squares residual variance); prior X(0) = 0,
    P(0) = ``p0`` I. Returns the final estimate as an :class:`ARXModel` whose ``history``
    (N, na+nb) holds the SI estimate after each sample (the prior before the first full
    regressor).
    """
    _check_orders(na, nb, nk)
    for name, value in (("q", q), ("p0", p0)):
        if not (np.isfinite(value) and value >= 0):
            raise UserError(f"Kalman {name} must be finite and >= 0, got {value!r}")
    k0 = first_sample(na, nb, nk)
    u, y = check_data(u, y, n_params=na + nb, first=k0)
    un, yn, su, sy = _normalised(u, y)
    phi, target = regressors(un, yn, na, nb, nk)
    if r is None:
        theta_ls, *_ = np.linalg.lstsq(phi, target, rcond=None)
        r = max(float(np.mean((target - phi @ theta_ls) ** 2)), np.finfo(float).eps)
    if not (np.isfinite(r) and r > 0):
        raise UserError(f"Kalman r must be finite and > 0, got {r!r}")
    d = na + nb
    kf = KalmanFilter(dim_x=d, dim_z=1)
    kf.x = np.zeros((d, 1))
    kf.F = np.eye(d)
    kf.P = np.eye(d) * p0
    kf.Q = np.eye(d) * q
    kf.R = np.array([[r]])
    hist = np.zeros((len(y), d))
    for i, (row, z) in enumerate(zip(phi, target, strict=True)):
        kf.predict()
        kf.update(np.array([[z]]), H=row[None, :])
        hist[k0 + i] = kf.x[:, 0]
    theta_n = hist[-1]
    resid = target - phi @ theta_n
    theta = _to_si(theta_n, na, su, sy)
    return ARXModel(
        theta[:na],
        theta[na:],
        nk=nk,
        ts_s=ts_s,
        history=_to_si(hist, na, su, sy),
        noise_std=_rms(resid) * sy,
    )


# ---------------------------------------------------------------------------- criteria
@dataclass(frozen=True)
class InformationCriteria:
    """Least-squares loss and information criteria per candidate order na (nb, nk fixed).

    Attributes:
        orders: (M,) na = 1..max_order.
        loss: (M,) mean squared equation error V (normalised units).
        aic: (M,) Akaike: N ln V + 2 d, d = na + nb.
        fpe: (M,) Akaike's final prediction error: V (1 + d/N) / (1 - d/N).
        n_samples: N, the equations used (same for every order).
    """

    orders: np.ndarray
    loss: np.ndarray
    aic: np.ndarray
    fpe: np.ndarray
    n_samples: int

    @property
    def order_aic(self) -> int:
        return int(self.orders[np.argmin(self.aic)])

    @property
    def order_fpe(self) -> int:
        return int(self.orders[np.argmin(self.fpe)])

    def to_dict(self) -> dict:
        return {
            "orders": self.orders.tolist(),
            "loss": self.loss.tolist(),
            "aic": self.aic.tolist(),
            "fpe": self.fpe.tolist(),
            "n_samples": self.n_samples,
            "order_aic": self.order_aic,
            "order_fpe": self.order_fpe,
        }


def information_criteria(
    u: ArrayLike, y: ArrayLike, max_order: int = 5, nb: int = 1, nk: int = 0
) -> InformationCriteria:
    """AIC and FPE of least-squares ARX fits of na = 1..``max_order`` on the same equations."""
    if int(max_order) != max_order or max_order < 1:
        raise UserError(f"max_order must be an integer >= 1, got {max_order!r}")
    _check_orders(max_order, nb, nk)
    k0 = first_sample(max_order, nb, nk)
    u, y = check_data(u, y, n_params=max_order + nb, first=k0)
    un, yn, _, _ = _normalised(u, y)
    orders = np.arange(1, int(max_order) + 1)
    loss = np.empty(len(orders))
    n_eq = len(y) - k0
    for i, na in enumerate(orders):
        phi, target = regressors(un, yn, int(na), nb, nk)
        phi, target = phi[-n_eq:], target[-n_eq:]  # same equations for every order
        theta, *_ = np.linalg.lstsq(phi, target, rcond=None)
        loss[i] = np.mean((target - phi @ theta) ** 2)
    d = orders + nb
    aic = n_eq * np.log(loss) + 2 * d
    fpe = loss * (1 + d / n_eq) / (1 - d / n_eq)
    return InformationCriteria(orders, loss, aic, fpe, n_eq)
