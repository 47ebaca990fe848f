"""Channel properties (Hypothesis): every delay lies within the bounds its parameters set, a
FIFO channel never reorders, the drift is linear and held, losses are counted, and what is
sent comes out once, in order of arrival."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from needlebot.core.errors import UserError
from needlebot.link.channel import MAX_DELAY_MS, Channel, ChannelParams

delays = st.floats(0.0, 400.0)
widths = st.floats(0.5, 100.0)
seeds = st.integers(0, 2**32 - 1)


def _sent(ch: Channel, n: int, period_s: float = 0.01) -> list[float | None]:
    return [ch.send(i * period_s, i) for i in range(n)]


@given(delay=delays, width=widths, reorder=st.sampled_from([0.0, 0.3]), extra=delays, seed=seeds)
def test_uniform_jitter_stays_within_base_plus_minus_width(delay, width, reorder, extra, seed):
    p = ChannelParams(
        delay_ms=delay, jitter="uniform", jitter_ms=width, reorder=reorder, reorder_delay_ms=extra
    )
    ch = Channel(p, seed)
    d = np.array([ch.delay_ms(i * 0.01) for i in range(300)])
    hi = delay + width + (extra if reorder else 0.0)
    assert d.min() >= max(delay - width, 0.0) - 1e-9
    assert d.max() <= hi + 1e-9
    assert d.max() > delay  # the jitter is drawn, not left out
    if reorder == 0.0 and delay > width:
        assert d.min() < delay


@given(delay=delays, width=widths, shape=st.floats(0.5, 10.0), seed=seeds)
def test_gamma_and_normal_jitter_are_never_negative_and_gamma_never_below_the_base(
    delay, width, shape, seed
):
    gamma = Channel(
        ChannelParams(delay_ms=delay, jitter="gamma", jitter_ms=width, gamma_shape=shape), seed
    )
    g = np.array([gamma.delay_ms(0.0) for _ in range(200)])
    assert g.min() >= delay
    normal = Channel(ChannelParams(delay_ms=delay, jitter="normal", jitter_ms=width), seed)
    n = np.array([normal.delay_ms(0.0) for _ in range(200)])
    assert n.min() >= 0.0


@given(start=delays, end=delays, duration=st.floats(0.1, 5.0), t=st.floats(-1.0, 10.0))
def test_drift_is_linear_then_held(start, end, duration, t):
    p = ChannelParams(delay_ms=start, drift_to_ms=end, drift_duration_s=duration)
    frac = min(max(t / duration, 0.0), 1.0)
    assert p.base_delay_ms(t) == pytest.approx(start + (end - start) * frac, abs=1e-9)
    assert Channel(p).delay_ms(t) == pytest.approx(start + (end - start) * frac, abs=1e-9)
    assert min(start, end) - 1e-9 <= p.base_delay_ms(t) <= max(start, end) + 1e-9


@given(
    delay=delays,
    walk=st.floats(1.0, 200.0),
    lo=st.floats(0.0, 200.0),
    span=st.floats(0.0, 300.0),
    seed=seeds,
)
def test_random_walk_stays_within_its_bounds(delay, walk, lo, span, seed):
    p = ChannelParams(
        delay_ms=delay, walk_ms_per_sqrt_s=walk, walk_min_ms=lo, walk_max_ms=lo + span
    )
    ch = Channel(p, seed)
    d = np.array([ch.delay_ms(i * 0.05) for i in range(200)])
    # the first packet has the base delay; the walk then keeps within its bounds
    assert d[0] == pytest.approx(delay)
    assert d[1:].min() >= lo - 1e-9 and d[1:].max() <= lo + span + 1e-9


@given(delay=delays, width=widths, seed=seeds, fifo=st.booleans())
def test_arrivals_come_out_once_in_order_and_fifo_never_overtakes(delay, width, seed, fifo):
    ch = Channel(ChannelParams(delay_ms=delay, jitter="uniform", jitter_ms=width, fifo=fifo), seed)
    arrivals = _sent(ch, 200)
    assert ch.sent == 200 and ch.lost == 0 and ch.in_flight == 200
    times = np.array(arrivals, dtype=float)
    if fifo:
        assert np.all(np.diff(times) >= 0)
    assert ch.next_arrival_s() == pytest.approx(times.min())
    got = ch.due(times.max() / 2) + ch.due(times.max())
    assert sorted(i for _, i in got) == list(range(200))
    assert [a for a, _ in got] == sorted(a for a, _ in got)
    assert ch.due(math.inf) == [] and ch.in_flight == 0 and ch.next_arrival_s() is None
    for arrival, i in got:
        assert arrival == times[i]


@given(loss=st.floats(0.0, 1.0), burst=st.floats(0.0, 0.9), length=st.floats(1.0, 20.0), seed=seeds)
def test_losses_are_counted_and_never_arrive(loss, burst, length, seed):
    ch = Channel(
        ChannelParams(delay_ms=10.0, loss=loss, burst_loss=burst, burst_length=length), seed
    )
    arrivals = _sent(ch, 300)
    lost = sum(a is None for a in arrivals)
    assert ch.lost == lost and ch.sent == 300 and ch.in_flight == 300 - lost
    if loss == 1.0:
        assert lost == 300
    if loss == 0.0 and burst == 0.0:
        assert lost == 0


def test_gilbert_elliott_transition_probabilities():
    p = ChannelParams(burst_loss=0.2, burst_length=4.0)
    assert p.p_good_to_bad == pytest.approx(0.2 / (4.0 * 0.8))
    assert p.p_bad_to_good == pytest.approx(0.25)


def test_a_burst_drops_every_packet_until_it_ends():
    # in the bad state every packet is lost: the runs of losses are bursts, not single drops
    ch = Channel(ChannelParams(burst_loss=0.3, burst_length=8.0), seed=1)
    lost = np.array([a is None for a in _sent(ch, 20000)])
    assert lost.mean() == pytest.approx(0.3, abs=0.03)
    starts = np.flatnonzero(np.diff(lost.astype(int)) == 1)
    assert lost.sum() / max(len(starts), 1) == pytest.approx(8.0, rel=0.15)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"jitter": "uniform"}, "link jitter = 'uniform' needs jitter_ms > 0"),
        ({"jitter_ms": 2.0}, "link jitter_ms = 2.0 needs a jitter distribution"),
        (
            {"jitter": "cauchy", "jitter_ms": 1.0},
            "link jitter = 'cauchy' is unknown; choose one of none, uniform, normal, gamma",
        ),
        (
            {"walk_min_ms": 50.0, "walk_max_ms": 40.0},
            "link walk_min_ms = 50.0 must not exceed walk_max_ms = 40.0",
        ),
    ],
)
def test_inconsistent_parameters_are_named(kwargs, message):
    with pytest.raises(UserError) as info:
        ChannelParams(**kwargs)
    assert str(info.value) == message


@pytest.mark.parametrize(
    ("name", "low", "high"),
    [
        ("delay_ms", 0.0, MAX_DELAY_MS),
        ("jitter_ms", 0.0, MAX_DELAY_MS),
        ("reorder_delay_ms", 0.0, MAX_DELAY_MS),
        ("walk_min_ms", 0.0, MAX_DELAY_MS),
        ("walk_max_ms", 0.0, MAX_DELAY_MS),
        ("drift_to_ms", 0.0, MAX_DELAY_MS),
        ("loss", 0.0, 1.0),
        ("reorder", 0.0, 1.0),
        ("burst_loss", 0.0, 0.999),
        ("burst_length", 1.0, 1e6),
        ("gamma_shape", 1e-3, 1e3),
        ("drift_duration_s", 1e-6, 1e6),
        ("walk_ms_per_sqrt_s", 0.0, MAX_DELAY_MS),
    ],
)
def test_every_limit_is_inclusive_and_named(name, low, high):
    extra = {"jitter": "uniform"} if name == "jitter_ms" else {}
    if name == "walk_min_ms":
        extra = {"walk_max_ms": MAX_DELAY_MS}
    for ok in (low, high) if name != "jitter_ms" else (high,):
        ChannelParams(**{name: ok, **extra})
    for bad in (low - 1e-3 * max(1.0, abs(low)), high * 1.001 + 1e-9):
        with pytest.raises(UserError, match=rf"link\.{name} "):
            ChannelParams(**{name: bad, **extra})
