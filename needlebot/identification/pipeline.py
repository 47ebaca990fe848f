"""The whole identification procedure on the physics plant (paper §3.1 and §5.1):
excite -> record -> order test -> structure (nb, nk) by validation -> Kalman + least squares ->
held-out validation -> 4-axis :class:`~needlebot.identification.arx.PlantModel`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from needlebot.core.errors import RunError
from needlebot.identification import excitation
from needlebot.identification.arx import AXIS_NAMES, ARXModel, PlantModel
from needlebot.identification.collect import IdentificationData, collect, plant_limits
from needlebot.identification.estimation import (
    DeterminantRatioTest,
    InformationCriteria,
    determinant_ratio_test,
    fit_arx_kalman,
    fit_arx_least_squares,
    information_criteria,
)
from needlebot.identification.params import IdentificationParams
from needlebot.identification.validation import Validation, finite_or_none, validate


@dataclass(frozen=True, eq=False)
class AxisIdentification:
    """Everything identified for one axis.

    Attributes:
        name: axis name (x_a, y_a, x_b, y_b).
        na, nb, nk: the chosen structure.
        order_dr, order_aic, order_fpe, order_validation: na as each criterion would choose.
        kalman: the Kalman-filter model (the one put in the PlantModel), with its history.
        least_squares: the batch least-squares model (check).
        dr: determinant-ratio test on the estimation data.
        criteria: AIC / FPE table (with the chosen nb, nk).
        order_fits: {na: simulation fit %} on the selection data, with the chosen nb, nk.
        structure_fits: [(nb, nk, fit %)] selection-data fits of the (nb, nk) candidates at
            the chosen na (least squares on the estimation data before the selection part).
        validation: Kalman model on the held-out data; validation_ls: least squares on it.
        sine_dr: determinant-ratio test on the plain-sine run, or None.
    """

    name: str
    na: int
    nb: int
    nk: int
    order_dr: int
    order_aic: int
    order_fpe: int
    order_validation: int
    kalman: ARXModel
    least_squares: ARXModel
    dr: DeterminantRatioTest
    criteria: InformationCriteria
    order_fits: dict[int, float]
    structure_fits: list[tuple[int, int, float]]
    validation: Validation
    validation_ls: Validation
    sine_dr: DeterminantRatioTest | None = None

    @property
    def kalman_ls_difference(self) -> float:
        """max |theta_KF - theta_LS| / |theta_LS| over the parameters."""
        ls = self.least_squares.theta
        return float(np.max(np.abs(self.kalman.theta - ls) / np.maximum(np.abs(ls), 1e-300)))

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "na": self.na,
            "nb": self.nb,
            "nk": self.nk,
            "orders": {
                "dr": self.order_dr,
                "aic": self.order_aic,
                "fpe": self.order_fpe,
                "validation": self.order_validation,
            },
            "kalman": self.kalman.to_dict(),
            "least_squares": self.least_squares.to_dict(),
            "kalman_ls_max_rel_difference": self.kalman_ls_difference,
            "dr_test": self.dr.to_dict(),
            "criteria": self.criteria.to_dict(),
            "order_fits_percent": {str(k): finite_or_none(v) for k, v in self.order_fits.items()},
            "structure_fits_percent": [
                {"nb": nb, "nk": nk, "fit_percent": finite_or_none(f)}
                for nb, nk, f in self.structure_fits
            ],
            "validation": self.validation.to_dict(),
            "validation_least_squares": self.validation_ls.to_dict(),
            "sine_dr_test": None if self.sine_dr is None else self.sine_dr.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Output of :func:`identify_plant`.

    Attributes:
        model: the identified 4-axis model (Kalman estimates).
        axes: per-axis details, in AXIS_NAMES order.
        data: the recorded experiment (estimation = samples [:split], validation = [split:]).
        split: index of the first held-out sample.
        params: the settings used.
        sine_data: the plain-sine run, or None.
        wall_time_s: {"collect": s, "estimate": s, "total": s}.
    """

    model: PlantModel
    axes: tuple[AxisIdentification, ...]
    data: IdentificationData
    split: int
    params: IdentificationParams
    sine_data: IdentificationData | None = None
    wall_time_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "params": asdict(self.params),
            "ts_s": self.model.ts_s,
            "n_samples": self.data.n_samples,
            "n_estimation": self.split,
            "n_validation": self.data.n_samples - self.split,
            "axes": {ax.name: ax.to_dict() for ax in self.axes},
            "model": self.model.to_dict(),
            "wall_time_s": self.wall_time_s,
        }


# ---------------------------------------------------------------------------- excitation
def excitation_signals(
    plant: Any, params: IdentificationParams, kind: str | None = None, n_samples: int | None = None
) -> np.ndarray:
    """(N, 4) commands (rad) of ``kind`` (default ``params.signal``) for all four axes, about the
    centre of each axis's motor-angle range with ``amplitude_fraction`` of its half-range."""
    kind = params.signal if kind is None else kind
    n = params.n_samples if n_samples is None else n_samples
    lo, hi = plant_limits(plant)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    m_per_rad = float(plant.m_per_rad)
    cols = []
    for i in range(4):
        amp = excitation.amplitude_for_travel(
            half[i] * m_per_rad, m_per_rad, params.amplitude_fraction
        )
        cols.append(
            excitation.make_signal(
                kind,
                n,
                params.ts_s,
                amp,
                centre[i],
                channel=i,
                seed=params.seed,
                prbs_register_bits=params.prbs_register_bits,
                prbs_hold_samples=params.prbs_hold_samples,
                multisine_f_min_hz=params.multisine_f_min_hz,
                multisine_f_max_hz=params.multisine_f_max_hz,
                multisine_tones=params.multisine_tones,
                sine_freq_hz=params.sine_freq_hz,
            )
        )
    return np.column_stack(cols)


def record(
    plant: Any, params: IdentificationParams, kind: str | None = None, n_samples: int | None = None
) -> IdentificationData:
    """Run the excitation on ``plant`` (all axes at once, or one at a time) and record it."""
    kind = params.signal if kind is None else kind
    u = excitation_signals(plant, params, kind, n_samples)
    if params.simultaneous:
        return collect(plant, u, params.ts_s, params.travel_margin, kind)
    lo, hi = plant_limits(plant)
    centre = 0.5 * (lo + hi)
    y = np.empty_like(u)
    y_true = np.empty_like(u)
    for i in range(4):
        ui = np.tile(centre, (len(u), 1))
        ui[:, i] = u[:, i]
        run = collect(plant, ui, params.ts_s, params.travel_margin, kind)
        y[:, i], y_true[:, i] = run.y[:, i], run.y_true[:, i]
    return IdentificationData(run.t_s, u, y, y_true, params.ts_s, kind)


# ---------------------------------------------------------------------------- per-axis steps
def _ls_fit(u_est, y_est, u_val, y_val, na, nb, nk, ts_s) -> tuple[ARXModel, float]:
    model = fit_arx_least_squares(u_est, y_est, na, nb, nk, ts_s)
    return model, validate(model, u_val, y_val).fit_percent


def _choose_structure(
    u_est, y_est, u_val, y_val, na: int, params: IdentificationParams
) -> tuple[int, int, list[tuple[int, int, float]]]:
    nbs = range(1, params.max_nb + 1) if params.nb == 0 else [params.nb]
    nks = range(0, params.max_nk + 1) if params.nk < 0 else [params.nk]
    fits = []
    for nb in nbs:
        for nk in nks:
            _, f = _ls_fit(u_est, y_est, u_val, y_val, na, nb, nk, params.ts_s)
            fits.append((nb, nk, f))
    best = max(f for _, _, f in fits)
    if not np.isfinite(best):
        raise RunError(f"every ARX structure with na = {na} is unstable in simulation")
    # fewest parameters within tolerance of the best, then the best fit among those
    ok = [c for c in fits if c[2] >= best - params.selection_tolerance_percent]
    nb, nk, _ = max(ok, key=lambda c: (-c[0], c[2]))
    return nb, nk, fits


def identify_axis(
    name: str,
    u: np.ndarray,
    y: np.ndarray,
    split: int,
    params: IdentificationParams,
    sine: tuple[np.ndarray, np.ndarray] | None = None,
) -> AxisIdentification:
    """Identify one axis from its record ``u`` (N,) rad and ``y`` (N,) m.

    Samples [:split] estimate; of them the last ``selection_fraction`` choose the structure
    (fits on the part before it); [split:] is held out and only validates the final models.
    """
    u_est, y_est, u_val, y_val = u[:split], y[:split], u[split:], y[split:]
    s2 = int(round(split * (1.0 - params.selection_fraction)))
    sel = (u[:s2], y[:s2], u[s2:split], y[s2:split])
    dr = determinant_ratio_test(u_est, y_est, params.max_order, params.dr_growth_threshold)
    # structure (nb, nk) at a provisional order, then the order with that structure
    na0 = params.na or dr.order
    nb, nk, _ = _choose_structure(*sel, na0, params)
    crit = information_criteria(u_est, y_est, params.max_order, nb, nk)
    order_fits = {
        na: _ls_fit(*sel, na, nb, nk, params.ts_s)[1] for na in range(1, params.max_order + 1)
    }
    best_fit = max(order_fits.values())
    order_val = min(
        n for n, f in order_fits.items() if f >= best_fit - params.selection_tolerance_percent
    )
    by_method = {
        "dr": dr.order,
        "aic": crit.order_aic,
        "fpe": crit.order_fpe,
        "validation": order_val,
    }
    na = params.na or by_method[params.order_method]
    nb, nk, structure_fits = _choose_structure(*sel, na, params)
    ls = fit_arx_least_squares(u_est, y_est, na, nb, nk, params.ts_s)
    kf = fit_arx_kalman(
        u_est,
        y_est,
        na,
        nb,
        nk,
        params.ts_s,
        q=params.kalman_q,
        r=params.kalman_r or None,
        p0=params.kalman_p0,
    )
    sine_dr = None
    if sine is not None:
        sine_dr = determinant_ratio_test(
            sine[0], sine[1], params.max_order, params.dr_growth_threshold
        )
    return AxisIdentification(
        name=name,
        na=na,
        nb=nb,
        nk=nk,
        order_dr=dr.order,
        order_aic=crit.order_aic,
        order_fpe=crit.order_fpe,
        order_validation=order_val,
        kalman=kf,
        least_squares=ls,
        dr=dr,
        criteria=crit,
        order_fits=order_fits,
        structure_fits=structure_fits,
        validation=validate(kf, u_val, y_val),
        validation_ls=validate(ls, u_val, y_val),
        sine_dr=sine_dr,
    )


def _get_plant(plant_or_factory: Any) -> Any:
    if hasattr(plant_or_factory, "set_command") and not isinstance(plant_or_factory, type):
        return plant_or_factory
    if callable(plant_or_factory):
        return plant_or_factory()
    raise TypeError("identify_plant needs a Plant or a callable returning one")


def identify_plant(
    plant: Any | Callable[[], Any], params: IdentificationParams = IdentificationParams()
) -> IdentificationResult:
    """Run the whole identification on a physics plant (an instance, or a factory called once).

    Returns an :class:`IdentificationResult` whose ``model`` holds the Kalman estimates of each
    axis (u in rad, y in m, sample time ``params.ts_s``).
    """
    t0 = time.perf_counter()
    plant = _get_plant(plant)
    data = record(plant, params)
    sine_data = None
    if params.compare_sine and params.signal != "sine":
        n_sine = int(round(params.sine_check_duration_s / params.ts_s))
        sine_data = record(plant, params, "sine", n_sine)
    t1 = time.perf_counter()
    split = data.split(params.validation_fraction)
    axes = []
    for i, name in enumerate(AXIS_NAMES):
        sine = None if sine_data is None else (sine_data.u[:, i], sine_data.y[:, i])
        axes.append(identify_axis(name, data.u[:, i], data.y[:, i], split, params, sine))
    t2 = time.perf_counter()
    model = PlantModel(
        axes=tuple(ax.kalman for ax in axes),
        ts_s=params.ts_s,
        meta={
            "source": "needlebot identify (Kalman filter, paper eqs. 23-27)",
            "signal": params.signal,
            "seed": params.seed,
            "duration_s": params.duration_s,
            "validation_fit_percent": {ax.name: ax.validation.fit_percent for ax in axes},
            "m_per_rad": float(plant.m_per_rad),
        },
    )
    return IdentificationResult(
        model=model,
        axes=tuple(axes),
        data=data,
        split=split,
        params=params,
        sine_data=sine_data,
        wall_time_s={"collect": t1 - t0, "estimate": t2 - t1, "total": t2 - t0},
    )
