"""Settings of the identification experiment and its estimators (:class:`IdentificationParams`),
each with its range declared next to it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_DURATION_S
from needlebot.identification import excitation
from needlebot.identification.excitation import LFSR_TAPS

ORDER_METHODS: tuple[str, ...] = ("dr", "aic", "fpe", "validation")


@dataclass(frozen=True)
class IdentificationParams:
    """Settings of the identification experiment and estimators (SI units).

    Excitation:
        signal: input kind, one of :data:`needlebot.identification.excitation.SIGNAL_KINDS`.
        amplitude_fraction: signal amplitude as a fraction of each axis's travel (block
            position = m_per_rad * motor angle); < 1 leaves room for overshoot. The default,
            5 % of the travel, keeps a PRBS's steps within the drive's speed limit (a larger
            one saturates it, and the model fitted to a speed-limited response is wrong).
        duration_s: length of the recorded experiment (s); the last ``validation_fraction``
            of it is held out for the final validation, and the last ``selection_fraction``
            of the rest (the estimation data) serves to choose the structure (na, nb, nk).
        simultaneous: excite all four axes at once with uncorrelated signals (True) or one
            axis at a time, the others held at the centre (False; four runs).
        seed: seeds the excitation (PRBS phase, multisine phases).
        prbs_register_bits, prbs_hold_samples: M-sequence register length and how many control
            periods each bit is held (sets the PRBS bandwidth, about 1 / (hold * Ts)).
        multisine_f_min_hz, multisine_f_max_hz, multisine_tones: multisine band (Hz) and tones.
        sine_freq_hz: frequency of the plain sine (Hz).
        travel_margin: a run fails if a block comes within this fraction of its end stop.
    Model structure:
        ts_s: control (sample) period Ts (s).
        max_order: largest order na tried by the tests.
        order_method: how na is chosen: "dr" (determinant ratio, the paper), "aic", "fpe" or
            "validation" (best held-out simulation fit); the others are always reported.
        dr_growth_threshold: significant growth factor of DR(n) over DR(n-1).
        na: fixed output order, or 0 to choose it by ``order_method``.
        nb: fixed number of input terms, or 0 to choose 1..max_nb by validation.
        nk: fixed input delay (samples), or -1 to choose 0..max_nk by validation.
        max_nb, max_nk: search ranges for nb and nk.
        selection_tolerance_percent: among structures whose held-out fit is within this many
            percentage points of the best, the one with fewest parameters is chosen.
    Kalman filter (normalised units, u and y divided by their RMS):
        kalman_q: random-walk variance of the parameters per sample (eq. 26).
        kalman_r: equation-error variance, or 0 to use the least-squares residual variance.
        kalman_p0: initial parameter covariance (times identity).
    Report:
        compare_sine: also record a plain-sine run and report its determinant-test conditioning.
        sine_check_duration_s: length of that run (s).
    """

    signal: str = "prbs"
    amplitude_fraction: float = field(
        default=0.05, metadata=bounds(0.0, 1.0, low_open=True, high_open=True)
    )
    duration_s: float = field(
        default=40.0, metadata=bounds(0.0, MAX_DURATION_S, "s", low_open=True)
    )
    validation_fraction: float = field(
        default=0.3, metadata=bounds(0.0, 1.0, low_open=True, high_open=True)
    )
    selection_fraction: float = field(
        default=0.3, metadata=bounds(0.0, 1.0, low_open=True, high_open=True)
    )
    simultaneous: bool = True
    seed: int = field(default=0, metadata=bounds(0, math.inf, integer=True))
    prbs_register_bits: int = field(
        default=10, metadata=bounds(min(LFSR_TAPS), max(LFSR_TAPS), "bits", integer=True)
    )
    prbs_hold_samples: int = field(default=8, metadata=bounds(1, 100_000, "samples", integer=True))
    multisine_f_min_hz: float = field(default=0.1, metadata=bounds(0.0, 1e3, "Hz", low_open=True))
    multisine_f_max_hz: float = field(default=10.0, metadata=bounds(0.0, 1e3, "Hz", low_open=True))
    multisine_tones: int = field(default=20, metadata=bounds(1, 10_000, integer=True))
    sine_freq_hz: float = field(default=0.5, metadata=bounds(0.0, 1e3, "Hz", low_open=True))
    travel_margin: float = field(default=0.05, metadata=bounds(0.0, 0.5))
    ts_s: float = field(default=0.01, metadata=bounds(0.0, 1.0, "s", low_open=True))
    max_order: int = field(default=5, metadata=bounds(1, 20, integer=True))
    order_method: str = "dr"
    dr_growth_threshold: float = field(default=10.0, metadata=bounds(1.0, 1e12))
    na: int = field(default=0, metadata=bounds(0, 20, integer=True))
    nb: int = field(default=0, metadata=bounds(0, 20, integer=True))
    nk: int = field(default=-1, metadata=bounds(-1, 100, "samples", integer=True))
    max_nb: int = field(default=3, metadata=bounds(1, 20, integer=True))
    max_nk: int = field(default=3, metadata=bounds(0, 100, "samples", integer=True))
    selection_tolerance_percent: float = field(default=0.5, metadata=bounds(0.0, 100.0, "%"))
    kalman_q: float = field(default=1e-10, metadata=bounds(0.0, 1.0))
    kalman_r: float = field(default=0.0, metadata=bounds(0.0, 1e6))
    kalman_p0: float = field(default=1e4, metadata=bounds(0.0, 1e12, low_open=True))
    compare_sine: bool = True
    sine_check_duration_s: float = field(
        default=10.0, metadata=bounds(0.0, MAX_DURATION_S, "s", low_open=True)
    )

    def __post_init__(self) -> None:
        check_fields(self, "identification")
        if self.signal not in excitation.SIGNAL_KINDS:
            raise UserError(f"signal must be one of {excitation.SIGNAL_KINDS}, got {self.signal!r}")
        if self.order_method not in ORDER_METHODS:
            raise UserError(
                f"order_method must be one of {ORDER_METHODS}, got {self.order_method!r}"
            )
        if not (0 <= self.na <= self.max_order):
            raise UserError(
                f"na must be 0 (choose) or 1..max_order={self.max_order}, got {self.na}"
            )
        if not (0 <= self.nb <= self.max_nb):
            raise UserError(f"nb must be 0 (choose) or 1..max_nb={self.max_nb}, got {self.nb}")
        if not (-1 <= self.nk <= self.max_nk):
            raise UserError(f"nk must be -1 (choose) or 0..max_nk={self.max_nk}, got {self.nk}")

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s / self.ts_s))
