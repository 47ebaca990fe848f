"""The channel model: its statistics follow its parameters; seeded; validated."""

import math

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.link.channel import Channel, ChannelParams

N = 20000


def _delays_ms(params: ChannelParams, n: int = N, seed: int = 0) -> np.ndarray:
    """Delays (ms) of n packets sent 10 ms apart; nan where lost."""
    ch = Channel(params, seed)
    out = np.full(n, np.nan)
    for i in range(n):
        t = i * 0.01
        arrival = ch.send(t, i)
        if arrival is not None:
            out[i] = (arrival - t) * 1e3
    return out


def test_constant_delay_is_exact_and_lossless():
    d = _delays_ms(ChannelParams(delay_ms=250.0), n=500)
    assert np.all(np.abs(d - 250.0) < 1e-9)


def test_uniform_jitter_mean_std_and_support():
    base, j = 250.0, 50.0
    d = _delays_ms(ChannelParams(delay_ms=base, jitter="uniform", jitter_ms=j))
    sd = j / math.sqrt(3.0)  # std of U(-j, j)
    assert abs(d.mean() - base) < 4 * sd / math.sqrt(N)
    assert abs(d.std() - sd) < 0.02 * sd
    assert d.min() >= base - j and d.max() <= base + j
    assert d.max() > base + 0.99 * j and d.min() < base - 0.99 * j


def test_gamma_jitter_is_a_shifted_tail():
    base, j, k = 72.5, 3.5, 2.0
    d = _delays_ms(ChannelParams(delay_ms=base, jitter="gamma", jitter_ms=j, gamma_shape=k))
    assert d.min() >= base
    assert abs(d.mean() - (base + j * math.sqrt(k))) < 4 * j / math.sqrt(N)
    assert abs(d.std() - j) < 0.05 * j


def test_normal_jitter_is_clipped_at_zero():
    d = _delays_ms(ChannelParams(delay_ms=1.0, jitter="normal", jitter_ms=2.0), n=4000)
    assert d.min() == 0.0
    assert np.mean(d == 0.0) == pytest.approx(0.3085, abs=0.03)  # P(N(1, 2) < 0)


def test_independent_loss_rate():
    p = 0.01
    d = _delays_ms(ChannelParams(delay_ms=10.0, loss=p))
    rate = np.isnan(d).mean()
    assert abs(rate - p) < 4 * math.sqrt(p * (1 - p) / N)


def test_gilbert_elliott_bursts_have_the_set_rate_and_length():
    rate, length = 0.05, 4.0
    lost = np.isnan(_delays_ms(ChannelParams(burst_loss=rate, burst_length=length), n=100000))
    assert abs(lost.mean() - rate) < 0.01
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    assert abs(runs.mean() - length) < 0.4
    # independent loss at the same rate would give runs of 1 / (1 - rate) ~ 1.05
    assert runs.max() >= 15


def test_linear_drift_from_a_to_b():
    ch = ChannelParams(delay_ms=100.0, drift_to_ms=300.0, drift_duration_s=10.0)
    d = _delays_ms(ch, n=1001)
    assert d[0] == pytest.approx(100.0)
    assert d[500] == pytest.approx(200.0)
    assert d[1000] == pytest.approx(300.0)
    assert np.all(np.diff(d) >= 0)


def test_random_walk_stays_in_bounds_and_spreads():
    p = ChannelParams(delay_ms=150.0, walk_ms_per_sqrt_s=20.0, walk_min_ms=100.0, walk_max_ms=200.0)
    d = _delays_ms(p, n=6000)
    assert d.min() >= 100.0 - 1e-9 and d.max() <= 200.0 + 1e-9
    assert d.max() - d.min() > 40.0


def test_jitter_reorders_unless_fifo():
    p = ChannelParams(delay_ms=250.0, jitter="uniform", jitter_ms=50.0)
    for fifo, expect_reordered in ((False, True), (True, False)):
        ch = Channel(ChannelParams(**{**p.__dict__, "fifo": fifo}), seed=1)
        for i in range(300):
            ch.send(i * 0.01, i)
        order = [seq for _, seq in ch.due(100.0)]
        assert (order != sorted(order)) is expect_reordered
        assert sorted(order) == list(range(300))


def test_explicit_reordering_holds_packets_back():
    p = ChannelParams(delay_ms=20.0, reorder=0.1, reorder_delay_ms=30.0)
    d = _delays_ms(p, n=5000)
    held = np.isclose(d, 50.0)
    assert np.all(held | np.isclose(d, 20.0))
    assert abs(held.mean() - 0.1) < 4 * math.sqrt(0.09 / 5000)


def test_seeded_determinism():
    p = ChannelParams(delay_ms=150.0, jitter="uniform", jitter_ms=30.0, loss=0.05, burst_loss=0.02)
    a, b = _delays_ms(p, 2000, seed=3), _delays_ms(p, 2000, seed=3)
    c = _delays_ms(p, 2000, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))


def test_due_returns_arrivals_in_order_and_only_once():
    ch = Channel(ChannelParams(delay_ms=5.0))
    ch.send(0.0, "a")
    ch.send(0.001, "b")
    assert ch.due(0.0049) == []
    assert ch.next_arrival_s() == pytest.approx(0.005)
    assert [p for _, p in ch.due(0.006)] == ["a", "b"]
    assert ch.due(1.0) == [] and ch.in_flight == 0


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"delay_ms": 1500.0}, "delay_ms"),
        ({"delay_ms": -1.0}, "delay_ms"),
        ({"loss": 1.5}, "loss"),
        ({"jitter": "uniform", "jitter_ms": -2.0}, "jitter_ms"),
        ({"jitter": "cauchy", "jitter_ms": 2.0}, "jitter"),
        ({"jitter_ms": 2.0}, "jitter_ms"),
        ({"burst_length": 0.5}, "burst_length"),
        ({"delay_ms": float("nan")}, "delay_ms"),
    ],
)
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(UserError, match=field):
        ChannelParams(**kwargs)


def test_each_packet_draws_its_burst_loss_jitter_and_hold_back_from_its_own_stream():
    """The documented draws, packet by packet, from the channel's five seeded streams (each a
    run of one generator, however the channel blocks its draws): the burst chain's step and the
    independent loss drawn for every packet, lost or not, the jitter and the hold-back too."""
    p = ChannelParams(
        delay_ms=20.0, jitter="uniform", jitter_ms=5.0, loss=0.2, burst_loss=0.3,
        burst_length=3.0, reorder=0.3, reorder_delay_ms=7.0,
    )  # fmt: skip
    channel = Channel(p, np.random.SeedSequence(12))
    n = 1500  # past a block's end
    streams = np.random.SeedSequence(12).spawn(5)
    r_jit, r_loss, r_burst, r_reord, _ = (np.random.default_rng(s) for s in streams)
    jitter, loss_u = r_jit.uniform(-5.0, 5.0, n), r_loss.random(n)
    burst_u, reorder_u = r_burst.random(n), r_reord.random(n)
    bad, lost = False, 0
    for i in range(n):
        t = i * 0.01
        delay = 20.0 + jitter[i] + (7.0 if reorder_u[i] < 0.3 else 0.0)
        bad = burst_u[i] >= p.p_bad_to_good if bad else burst_u[i] < p.p_good_to_bad
        want = None if bad or loss_u[i] < 0.2 else t + delay * 1e-3
        assert channel.send(t, i) == want
        lost += want is None
    assert 0.3 * n < lost < 0.6 * n and channel.lost == lost
