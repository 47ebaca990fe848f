"""Input signals for system identification (paper §3.1, SPEC §3), sampled at the control period.

All signals are motor-angle commands in rad: ``offset + amplitude * s(k)`` with ``|s| <= 1``, so a
signal stays inside ``[offset - amplitude, offset + amplitude]``. :func:`amplitude_for_travel` sizes
the amplitude from an axis's travel so that no end stop is hit.

- :func:`prbs`: a maximum-length binary sequence (M-sequence) from a linear-feedback shift
  register, each bit held for ``hold_samples`` samples; flat spectrum up to about
  ``1 / (hold_samples * Ts)`` -- persistently exciting of any order the test asks for.
- :func:`multisine`: a sum of equal-amplitude tones with Schroeder phases (low crest factor).
- :func:`sine`: the authors' plain sine. Persistently exciting of order 2 only, which is what
  makes the determinant-ratio test ill-conditioned.
"""

from __future__ import annotations

import numpy as np

#: Feedback taps (1-based register positions, XOR-ed) of primitive polynomials, one per register
#: length: x^n + ... + 1 gives an M-sequence of period 2^n - 1 (Fibonacci form).
LFSR_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1),
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 11, 10, 4),
    13: (13, 12, 11, 8),
    14: (14, 13, 12, 2),
    15: (15, 14),
    16: (16, 15, 13, 4),
    17: (17, 14),
    18: (18, 11),
}

#: Signal kinds that :func:`make_signal` builds.
SIGNAL_KINDS: tuple[str, ...] = ("prbs", "multisine", "sine")


def _check_length(n_samples: int) -> None:
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")


def _check_amplitude(amplitude: float, offset: float) -> None:
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be positive and finite (rad), got {amplitude!r}")
    if not np.isfinite(offset):
        raise ValueError(f"offset must be finite (rad), got {offset!r}")


def m_sequence(register_bits: int, seed: int = 0) -> np.ndarray:
    """One period (2^n - 1,) of the M-sequence of an ``register_bits``-bit LFSR, values in {0, 1}.

    ``seed`` picks the (non-zero) initial register state, i.e. the phase of the sequence.
    """
    if register_bits not in LFSR_TAPS:
        raise ValueError(
            f"register_bits must be in {min(LFSR_TAPS)}..{max(LFSR_TAPS)}, got {register_bits!r}"
        )
    n = register_bits
    period = 2**n - 1
    state = int(np.random.default_rng(seed).integers(1, period + 1))  # non-zero n-bit state
    taps = [t - 1 for t in LFSR_TAPS[n]]
    out = np.empty(period, dtype=np.int8)
    for k in range(period):
        out[k] = state & 1
        feedback = 0
        for t in taps:
            feedback ^= (state >> (n - 1 - t)) & 1
        state = (state >> 1) | (feedback << (n - 1))
    return out


def prbs(
    n_samples: int,
    amplitude: float,
    offset: float = 0.0,
    register_bits: int = 10,
    hold_samples: int = 1,
    shift: int = 0,
    seed: int = 0,
) -> np.ndarray:
    """Pseudo-random binary signal (n_samples,) in rad: ``offset +- amplitude``.

    The M-sequence of ``register_bits`` bits (period 2^n - 1 bits) is repeated as needed, each
    bit held for ``hold_samples`` samples, and circularly shifted by ``shift`` bits (shifted
    M-sequences are nearly uncorrelated: use it for simultaneous excitation of several axes).
    """
    _check_length(n_samples)
    _check_amplitude(amplitude, offset)
    if int(hold_samples) != hold_samples or hold_samples < 1:
        raise ValueError(f"hold_samples must be a positive integer, got {hold_samples!r}")
    bits = np.roll(m_sequence(register_bits, seed), -int(shift))
    n_bits = -(-int(n_samples) // int(hold_samples))
    reps = -(-n_bits // len(bits))
    seq = np.repeat(np.tile(bits, reps)[:n_bits], int(hold_samples))[: int(n_samples)]
    return offset + amplitude * (2.0 * seq - 1.0)


def multisine(
    n_samples: int,
    ts_s: float,
    amplitude: float,
    offset: float = 0.0,
    f_min_hz: float = 0.1,
    f_max_hz: float = 10.0,
    n_tones: int = 20,
    seed: int = 0,
) -> np.ndarray:
    """Multisine (n_samples,) in rad with peak ``amplitude`` about ``offset``.

    ``n_tones`` log-spaced tones in [f_min_hz, f_max_hz] (Hz), Schroeder phases plus a seeded
    random rotation per tone (so different seeds give uncorrelated signals), normalised to the peak.
    """
    _check_length(n_samples)
    _check_amplitude(amplitude, offset)
    if not (0 < f_min_hz < f_max_hz < 0.5 / ts_s):
        raise ValueError(
            f"need 0 < f_min_hz < f_max_hz < Nyquist {0.5 / ts_s:g} Hz, got {f_min_hz}, {f_max_hz}"
        )
    if n_tones < 1:
        raise ValueError(f"n_tones must be >= 1, got {n_tones!r}")
    t = np.arange(int(n_samples)) * ts_s
    freqs = np.geomspace(f_min_hz, f_max_hz, int(n_tones))
    k = np.arange(1, int(n_tones) + 1)
    phases = -np.pi * k * (k - 1) / n_tones
    phases = phases + np.random.default_rng(seed).uniform(0, 2 * np.pi, int(n_tones))
    s = np.sin(2 * np.pi * freqs[None, :] * t[:, None] + phases[None, :]).sum(axis=1)
    return offset + amplitude * s / np.max(np.abs(s))


def sine(
    n_samples: int,
    ts_s: float,
    amplitude: float,
    freq_hz: float = 0.5,
    offset: float = 0.0,
    phase_rad: float = 0.0,
) -> np.ndarray:
    """Plain sine (n_samples,) in rad: ``offset + amplitude * sin(2 pi f t + phase)``."""
    _check_length(n_samples)
    _check_amplitude(amplitude, offset)
    if not (0 < freq_hz < 0.5 / ts_s):
        raise ValueError(f"freq_hz must be in (0, Nyquist {0.5 / ts_s:g} Hz), got {freq_hz!r}")
    t = np.arange(int(n_samples)) * ts_s
    return offset + amplitude * np.sin(2 * np.pi * freq_hz * t + phase_rad)


def make_signal(
    kind: str,
    n_samples: int,
    ts_s: float,
    amplitude: float,
    offset: float = 0.0,
    *,
    channel: int = 0,
    seed: int = 0,
    prbs_register_bits: int = 10,
    prbs_hold_samples: int = 1,
    multisine_f_min_hz: float = 0.1,
    multisine_f_max_hz: float = 10.0,
    multisine_tones: int = 20,
    sine_freq_hz: float = 0.5,
    n_channels: int = 4,
) -> np.ndarray:
    """One channel's signal (n_samples,) in rad of ``kind`` in :data:`SIGNAL_KINDS`.

    Channels ``0..n_channels-1`` get mutually (nearly) uncorrelated signals from one ``seed``:
    PRBS channels are the same M-sequence shifted by ``channel / n_channels`` of its period,
    multisine channels get different phase draws, sine channels a quarter-period phase step and
    a slightly different frequency.
    """
    if kind == "prbs":
        period = 2**prbs_register_bits - 1
        return prbs(
            n_samples,
            amplitude,
            offset,
            prbs_register_bits,
            prbs_hold_samples,
            shift=(channel * period) // n_channels,
            seed=seed,
        )
    if kind == "multisine":
        return multisine(
            n_samples,
            ts_s,
            amplitude,
            offset,
            multisine_f_min_hz,
            multisine_f_max_hz,
            multisine_tones,
            seed=seed * n_channels + channel,
        )
    if kind == "sine":
        freq = sine_freq_hz * (1.0 + 0.1 * channel)
        return sine(n_samples, ts_s, amplitude, freq, offset, phase_rad=0.5 * np.pi * channel)
    raise ValueError(f"unknown signal kind {kind!r}; choose one of {SIGNAL_KINDS}")


def amplitude_for_travel(travel_m: float, m_per_rad: float, fraction: float) -> float:
    """Motor-angle amplitude (rad) that moves a block ``fraction`` of its travel ``travel_m`` (m,
    +- from centre): ``fraction * travel_m / m_per_rad``. ``fraction`` < 1 leaves the margin
    for overshoot before the end stop."""
    if not 0 < fraction < 1:
        raise ValueError(f"travel fraction must be in (0, 1), got {fraction!r}")
    if travel_m <= 0 or m_per_rad <= 0:
        raise ValueError(f"travel_m and m_per_rad must be positive, got {travel_m}, {m_per_rad}")
    return fraction * travel_m / m_per_rad
