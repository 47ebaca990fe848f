"""The order test and the Kalman filter (needlebot.identification.estimation) against their
definitions: the Kalman recursion of eqs. 23-27 written out, its q = 0 limit (regularised least
squares), the Hankel matrix and determinant ratios of eqs. 21-22, the information criteria, and
the messages of bad input."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.identification import estimation as est


def _data(n: int = 400, seed: int = 0, noise: float = 0.05, a=(-1.1, 0.3), b=(0.5,), nk=1):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n)) * 2.0
    y = np.zeros(n)
    for k in range(n):
        y[k] = sum(-ai * y[k - i] for i, ai in enumerate(a, 1) if k - i >= 0)
        y[k] += sum(bj * u[k - nk - j] for j, bj in enumerate(b) if k - nk - j >= 0)
    return u, 1e-3 * (y + noise * rng.standard_normal(n))


def _normalised(u, y):
    su, sy = np.sqrt(np.mean(u**2)), np.sqrt(np.mean(y**2))
    return u / su, y / sy, su, sy


def _rows(u, y, na, nb, nk):
    k0 = max(na, nk + nb - 1)
    phi = np.array(
        [
            [-y[k - i] for i in range(1, na + 1)] + [u[k - nk - j] for j in range(nb)]
            for k in range(k0, len(y))
        ]
    )
    return k0, phi, y[k0:]


@pytest.mark.parametrize(("na", "nb", "nk"), [(2, 1, 1), (1, 2, 0), (3, 2, 2)])
def test_regressors_are_the_arx_rows(na, nb, nk):
    u, y = _data()
    k0, phi, target = _rows(u, y, na, nb, nk)
    assert est.first_sample(na, nb, nk) == k0
    got_phi, got_target = est.regressors(u, y, na, nb, nk)
    np.testing.assert_array_equal(got_phi, phi)
    np.testing.assert_array_equal(got_target, target)


def test_the_kalman_filter_is_the_papers_recursion():
    u, y = _data()
    na, nb, nk, q, r, p0 = 2, 1, 1, 1e-4, 0.02, 50.0
    model = est.fit_arx_kalman(u, y, na=na, nb=nb, nk=nk, q=q, r=r, p0=p0, ts_s=0.02)
    un, yn, su, sy = _normalised(u, y)
    k0, phi, target = _rows(un, yn, na, nb, nk)
    d = na + nb
    x, P = np.zeros(d), p0 * np.eye(d)
    hist = np.zeros((len(y), d))
    for i, (h, z) in enumerate(zip(phi, target, strict=True)):
        P = P + q * np.eye(d)  # X(k+1) = X(k) + W(k)
        gain = P @ h / (h @ P @ h + r)
        x = x + gain * (z - h @ x)
        P = P - np.outer(gain, h) @ P
        hist[k0 + i] = x
    scale = np.r_[np.ones(na), np.full(nb, sy / su)]  # b back to m/rad, a unchanged
    np.testing.assert_allclose(model.history, hist * scale, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.theta, hist[-1] * scale, rtol=1e-9)
    assert (model.nk, model.ts_s) == (nk, 0.02)
    assert np.all(model.history[:k0] == 0)  # the prior before the first full regressor
    resid = target - phi @ hist[-1]
    assert model.noise_std == pytest.approx(np.sqrt(np.mean(resid**2)) * sy, rel=1e-9)


def test_without_process_noise_the_filter_is_regularised_least_squares():
    u, y = _data(seed=3)
    na, nb, nk, r, p0 = 2, 1, 1, 0.01, 10.0
    model = est.fit_arx_kalman(u, y, na=na, nb=nb, nk=nk, q=0.0, r=r, p0=p0)
    un, yn, su, sy = _normalised(u, y)
    _, phi, target = _rows(un, yn, na, nb, nk)
    theta = np.linalg.solve(np.eye(na + nb) / p0 + phi.T @ phi / r, phi.T @ target / r)
    np.testing.assert_allclose(model.theta[:na], theta[:na], rtol=1e-8)
    np.testing.assert_allclose(model.theta[na:], theta[na:] * sy / su, rtol=1e-8)
    # the default r is the least-squares residual variance: then the estimate is close to LS
    ls = est.fit_arx_least_squares(u, y, na=na, nb=nb, nk=nk)
    default = est.fit_arx_kalman(u, y, na=na, nb=nb, nk=nk)
    np.testing.assert_allclose(default.theta, ls.theta, rtol=1e-3)


def test_least_squares_fit_and_its_noise():
    u, y = _data(seed=4, noise=0.02)
    na, nb, nk = 2, 1, 1
    model = est.fit_arx_least_squares(u, y, na=na, nb=nb, nk=nk, ts_s=0.005)
    _, phi, target = _rows(u, y, na, nb, nk)
    theta, *_ = np.linalg.lstsq(phi, target, rcond=None)
    np.testing.assert_allclose(model.theta, theta, rtol=1e-8)
    assert model.noise_std == pytest.approx(np.sqrt(np.mean((target - phi @ theta) ** 2)), rel=1e-8)
    assert (model.nk, model.ts_s) == (nk, 0.005)


def test_hankel_matrix_rows():
    u = np.arange(10.0)
    y = 100 + np.arange(10.0)
    h = est.hankel_matrix(u, y, 3)
    assert h.shape == (8, 6)
    np.testing.assert_array_equal(h[0], [102, 101, 100, 2, 1, 0])
    np.testing.assert_array_equal(h[-1], [109, 108, 107, 9, 8, 7])


def test_determinant_ratio_test_against_its_definition():
    u, y = _data(n=600, noise=0.01)
    t = est.determinant_ratio_test(u, y, max_order=4, growth_threshold=10.0)
    un, yn, _, _ = _normalised(u, y)
    log_det = []
    for n in range(1, 6):
        h = est.hankel_matrix(un, yn, n)
        hs = h.T @ h / len(h)
        log_det.append(np.linalg.slogdet(hs)[1])
        assert t.cond[n - 1] == pytest.approx(np.linalg.cond(hs), rel=1e-6)
        assert t.input_cond[n - 1] == pytest.approx(np.linalg.cond(hs[n:, n:]), rel=1e-6)
    log_det = np.array(log_det)
    np.testing.assert_allclose(t.log_det, log_det, rtol=1e-9)
    ratio = np.exp(log_det[:-1] - log_det[1:])
    np.testing.assert_allclose(t.ratio, ratio, rtol=1e-9)
    prev = np.r_[np.exp(-log_det[0]), ratio[:-1]]
    np.testing.assert_allclose(t.growth, ratio / prev, rtol=1e-9)
    np.testing.assert_array_equal(t.orders, [1, 2, 3, 4])
    big = np.flatnonzero(t.growth >= 10.0)
    assert t.order == big[-1] + 1 == 2
    assert t.persistently_exciting
    d = t.to_dict()
    assert d["order"] == 2 and d["growth_threshold"] == 10.0 and d["persistently_exciting"] is True
    np.testing.assert_allclose(d["log10_det"], log_det / np.log(10), rtol=1e-9)
    for key in ("orders", "ratio", "growth", "cond", "input_cond"):
        np.testing.assert_allclose(d[key], getattr(t, key))
    # a higher threshold than any growth: order 1
    assert est.determinant_ratio_test(u, y, 4, growth_threshold=1e300).order == 1
    np.testing.assert_allclose(est.determinant_ratio(u, y, 4), t.ratio)


def test_information_criteria_against_their_definitions():
    u, y = _data(n=500, noise=0.05)
    crit = est.information_criteria(u, y, max_order=3, nb=1, nk=1)
    un, yn, _, _ = _normalised(u, y)
    k0 = 3
    n_eq = len(y) - k0
    for i, na in enumerate((1, 2, 3)):
        _, phi, target = _rows(un, yn, na, 1, 1)
        phi, target = phi[-n_eq:], target[-n_eq:]
        theta, *_ = np.linalg.lstsq(phi, target, rcond=None)
        v = np.mean((target - phi @ theta) ** 2)
        assert crit.loss[i] == pytest.approx(v, rel=1e-9)
        assert crit.aic[i] == pytest.approx(n_eq * np.log(v) + 2 * (na + 1), rel=1e-9)
        assert crit.fpe[i] == pytest.approx(v * (1 + (na + 1) / n_eq) / (1 - (na + 1) / n_eq))
    assert crit.n_samples == n_eq
    assert crit.order_aic == int(np.argmin(crit.aic)) + 1 == 2
    assert crit.order_fpe == int(np.argmin(crit.fpe)) + 1 == 2
    assert crit.to_dict()["order_aic"] == 2 and crit.to_dict()["n_samples"] == n_eq


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda u, y: est.determinant_ratio_test(u, y, max_order=0),
            "max_order must be an integer >= 1, got 0",
        ),
        (
            lambda u, y: est.determinant_ratio_test(u, y, max_order=2.5),
            "max_order must be an integer >= 1, got 2.5",
        ),
        (
            lambda u, y: est.determinant_ratio_test(u, y, growth_threshold=1.0),
            "growth_threshold must be > 1, got 1.0",
        ),
        (
            lambda u, y: est.information_criteria(u, y, max_order=0),
            "max_order must be an integer >= 1, got 0",
        ),
        (
            lambda u, y: est.fit_arx_kalman(u, y, q=-1.0),
            "Kalman q must be finite and >= 0, got -1.0",
        ),
        (
            lambda u, y: est.fit_arx_kalman(u, y, p0=np.inf),
            "Kalman p0 must be finite and >= 0, got inf",
        ),
        (lambda u, y: est.fit_arx_kalman(u, y, r=0.0), "Kalman r must be finite and > 0, got 0.0"),
        (lambda u, y: est.fit_arx_least_squares(u, y, na=-1), "na must be an integer >= 0, got -1"),
        (lambda u, y: est.fit_arx_least_squares(u, y, nb=0), "nb must be an integer >= 1, got 0"),
        (lambda u, y: est.fit_arx_kalman(u, y, nk=1.5), "nk must be an integer >= 0, got 1.5"),
        (lambda u, y: est.check_data(u[:, None], y), "u must be 1-D (N,), got shape (400, 1)"),
        (lambda u, y: est.check_data(u, y[None, :]), "y must be 1-D (N,), got shape (1, 400)"),
        (lambda u, y: est.check_data(u, y[:-1]), "u and y have different lengths: 400 and 399"),
        (lambda u, y: est.check_data(u * 0, y), "u is identically zero: nothing to identify"),
        (lambda u, y: est.check_data(u, y * 0), "y is identically zero: nothing to identify"),
        (
            lambda u, y: est.check_data(u[:4], y[:4], n_params=3, first=2),
            "too few samples for the order: 4 samples give 2 equations for 3 parameters "
            "(need more than 3)",
        ),
        (
            lambda u, y: est.check_data(u[:4], y[:4], n_params=3, first=6),
            "too few samples for the order: 4 samples give 0 equations for 3 parameters "
            "(need more than 3)",
        ),
    ],
)
def test_bad_input_messages(call, message):
    u, y = _data()
    with pytest.raises(UserError) as info:
        call(u, y)
    assert str(info.value) == message


def test_check_data_accepts_just_enough_equations_and_names_the_bad_index():
    u, y = _data()
    got_u, got_y = est.check_data(list(u[:4]), y[:4], n_params=1, first=2)
    assert got_u.dtype == float and got_u.shape == (4,)
    with pytest.raises(
        est.IdentificationDataError, match=r"y contains NaN or inf \(first at index 3: nan\)"
    ):
        est.check_data(u, np.where(np.arange(400) == 3, np.nan, y))


def test_a_sine_is_not_persistently_exciting_and_the_message_says_where():
    t = np.arange(1000) * 0.01
    u = np.sin(2 * np.pi * 0.5 * t)
    y = np.convolve(u, [0.0, 0.3, 0.2])[: len(u)] + 1e-9 * np.cos(7 * t)
    with pytest.raises(est.IdentificationDataError) as info:
        est.select_order(u, y, max_order=4)
    message = str(info.value)
    assert message.startswith(
        "the input is not persistently exciting of order 3 (input block of H*(3)"
    )
    assert message.endswith(
        "the determinant-ratio test is ill-conditioned: use a PRBS or multisine"
    )
    u2, y2 = _data(n=600, noise=0.01)
    assert est.select_order(u2, y2, max_order=4) == 2
