"""Identification: excitation, order test, Kalman / least-squares estimators, validation, and the
procedure on the MuJoCo plant."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needlebot.identification import estimation, excitation, pipeline, validation
from needlebot.identification.arx import ARXModel, PlantModel
from needlebot.identification.figures import FIGURE_FILES

N_SYNTH = 3000
#: Synthetic systems (a, b, nk): orders 1-3, paper form and with a delay, one in SI scale
#: (u in rad of tens, y in mm: b = m_per_rad-like gain times (1 + sum a)).
SYSTEMS = [
    ([-0.9], [0.5], 0),
    ([-1.5, 0.7], [1.0], 0),
    ([-1.7, 1.05, -0.225], [0.3], 0),
    ([-1.6, 0.64], [0.04 * 3.18e-4], 1),
    ([-2.2, 1.6, -0.384], [0.1], 1),
]


def arx_data(a, b, nk, u, noise_rel, seed=0):
    """y of the ARX system driven by u with white equation error of std noise_rel * std(y)."""
    model = ARXModel(a, b, nk=nk)
    scale = noise_rel * np.std(model.simulate(u))
    e = np.random.default_rng(seed).normal(0.0, 1.0, len(u)) * scale
    y = np.zeros(len(u))
    for k in range(len(u)):
        y[k] = model._equation(k, u, y) + e[k]
    return y


def prbs_u(n=N_SYNTH, amplitude=30.0, hold=2, seed=1):
    return excitation.prbs(n, amplitude, hold_samples=hold, seed=seed)


# ---------------------------------------------------------------------------- excitation
def test_m_sequence_is_maximal_length():
    s = excitation.m_sequence(7, seed=3)
    assert len(s) == 127 and s.sum() == 64
    x = 2.0 * s - 1.0
    acf = [float(x @ np.roll(x, k)) for k in range(1, 127)]
    assert set(acf) == {-1.0}  # two-valued autocorrelation: an M-sequence


@pytest.mark.parametrize("kind", excitation.SIGNAL_KINDS)
def test_signals_stay_within_amplitude(kind):
    for ch in range(4):
        u = excitation.make_signal(kind, 2000, 0.01, 12.5, offset=3.0, channel=ch, seed=2)
        assert u.shape == (2000,)
        assert np.all(np.abs(u - 3.0) <= 12.5 + 1e-9)
        assert np.max(np.abs(u - 3.0)) > 0.9 * 12.5


def test_prbs_channels_are_uncorrelated():
    u = np.column_stack(
        [
            excitation.make_signal(
                "prbs", 4092, 0.01, 1.0, channel=c, prbs_register_bits=10, prbs_hold_samples=4
            )
            for c in range(4)
        ]
    )
    corr = np.corrcoef(u.T)
    assert np.max(np.abs(corr - np.eye(4))) < 0.05


def test_amplitude_for_travel():
    m_per_rad = 0.002 / (2 * np.pi)
    amp = excitation.amplitude_for_travel(0.02, m_per_rad, 0.2)
    assert amp * m_per_rad == pytest.approx(0.004)
    with pytest.raises(ValueError, match="fraction"):
        excitation.amplitude_for_travel(0.02, m_per_rad, 1.2)


# ---------------------------------------------------------------------------- order + estimates
@pytest.mark.parametrize("a,b,nk", SYSTEMS)
def test_order_found_and_parameters_recovered(a, b, nk):
    u = prbs_u()
    y = arx_data(a, b, nk, u, noise_rel=1e-3)
    assert estimation.select_order(u, y, max_order=5) == len(a)
    dr = estimation.determinant_ratio(u, y, max_order=5)
    assert dr.shape == (5,)
    truth = np.concatenate([a, b])
    ls = estimation.fit_arx_least_squares(u, y, na=len(a), nb=1, nk=nk)
    kf = estimation.fit_arx_kalman(u, y, na=len(a), nb=1, nk=nk)
    for model in (ls, kf):
        assert model.a.shape == (len(a),) and model.b.shape == (1,) and model.nk == nk
        np.testing.assert_allclose(model.theta, truth, rtol=0.03)
    assert kf.history.shape == (N_SYNTH, len(a) + 1)
    np.testing.assert_allclose(kf.history[-1], kf.theta)


def test_kalman_converges_to_least_squares_with_more_noise():
    a, b, nk = SYSTEMS[1]
    u = prbs_u(n=4000)
    y = arx_data(a, b, nk, u, noise_rel=0.3, seed=5)
    ls = estimation.fit_arx_least_squares(u, y, na=2, nb=1)
    kf = estimation.fit_arx_kalman(u, y, na=2, nb=1)
    truth = np.concatenate([a, b])
    gap = np.linalg.norm(kf.history - ls.theta, axis=1) / np.linalg.norm(ls.theta)
    assert gap[-1] < 5e-3
    assert gap[-1] < 0.2 * gap[200]  # it converges rather than starting there
    # the noise is large enough that both are visibly off the truth, yet they agree
    assert np.linalg.norm(ls.theta - truth) / np.linalg.norm(truth) > 3 * gap[-1]


def test_plain_sine_makes_the_determinant_test_ill_conditioned():
    a, b, nk = SYSTEMS[1]
    n = 2000
    u_sine = excitation.sine(n, 0.01, 30.0, freq_hz=0.5)
    u_prbs = prbs_u(n=n)
    t_sine = estimation.determinant_ratio_test(u_sine, arx_data(a, b, nk, u_sine, 1e-4), 5)
    t_prbs = estimation.determinant_ratio_test(u_prbs, arx_data(a, b, nk, u_prbs, 1e-4), 5)
    # H*(2) (below the true order's singularity) and the input blocks
    assert t_prbs.cond[1] < 1e4 < 1e6 < t_sine.cond[1]
    assert np.all(t_prbs.input_cond < 1e3)
    assert t_sine.input_cond[2] > 1e10  # a sine is persistently exciting of order 2 only
    assert t_prbs.persistently_exciting and not t_sine.persistently_exciting
    with pytest.raises(ValueError, match="not persistently exciting"):
        estimation.select_order(u_sine, arx_data(a, b, nk, u_sine, 1e-4), 5)


def test_information_criteria_reject_too_low_orders():
    a, b, nk = SYSTEMS[2]
    u = prbs_u()
    crit = estimation.information_criteria(u, arx_data(a, b, nk, u, 1e-2), max_order=5, nb=1, nk=0)
    assert crit.order_aic >= 3 and crit.order_fpe >= 3
    assert crit.fpe[2] < 0.5 * crit.fpe[1]


@pytest.mark.parametrize(
    "fn",
    [
        lambda u, y: estimation.determinant_ratio(u, y, max_order=3),
        lambda u, y: estimation.select_order(u, y, max_order=3),
        lambda u, y: estimation.fit_arx_kalman(u, y, na=2, nb=1),
        lambda u, y: estimation.fit_arx_least_squares(u, y, na=2, nb=1),
    ],
)
def test_bad_input_is_named(fn):
    u = prbs_u(n=200)
    y = arx_data([-0.9], [1.0], 0, u, 0.0)
    with pytest.raises(ValueError, match="different lengths"):
        fn(u, y[:-1])
    with pytest.raises(ValueError, match="y contains NaN or inf"):
        fn(u, np.where(np.arange(200) == 7, np.nan, y))
    with pytest.raises(ValueError, match="u contains NaN or inf"):
        fn(np.where(np.arange(200) == 9, np.inf, u), y)
    with pytest.raises(ValueError, match="too few samples"):
        fn(u[:5], y[:5])


def test_validation_metrics():
    a, b, nk = SYSTEMS[1]
    u = prbs_u(n=1500)
    y = arx_data(a, b, nk, u, 1e-3)
    model = ARXModel(a, b, nk=nk)
    val = validation.validate(model, u, y)
    assert val.fit_percent > 99.0
    assert abs(validation.fit_percent(y, np.full_like(y, y.mean()))) < 1e-9
    # one-step residuals of the true model are the white equation error
    assert val.acf_inside >= 0.8
    wrong = ARXModel([-0.5], [1.0])
    assert validation.validate(wrong, u, y).fit_percent < val.fit_percent - 10


# ---------------------------------------------------------------------------- MuJoCo plant
@pytest.fixture(scope="module")
def plant_result():
    from needlebot.plant import Plant, SensorParams

    params = pipeline.IdentificationParams(duration_s=12.0, seed=3, sine_check_duration_s=4.0)
    return pipeline.identify_plant(
        lambda: Plant(sensors=SensorParams(encoder_noise_m=5e-6), seed=3), params
    )


def test_plant_model_predicts_held_out_data(plant_result):
    for ax in plant_result.axes:
        assert ax.validation.fit_percent >= 90.0, ax.name
        assert ax.nk >= 1  # u(k) is applied after y(k) is read: the plant has a delay
        assert ax.kalman.static_gain == pytest.approx(0.002 / (2 * np.pi), rel=0.05)
        assert ax.kalman_ls_difference < 0.1
    model = plant_result.model
    assert model.ts_s == 0.01 and len(model.axes) == 4


def test_plant_sine_run_is_ill_conditioned(plant_result):
    for ax in plant_result.axes:
        assert ax.dr.persistently_exciting
        assert not ax.sine_dr.persistently_exciting


def test_model_json_round_trip(plant_result, tmp_path):
    path = tmp_path / "model.json"
    plant_result.model.to_json(path)
    loaded = PlantModel.from_json(path)
    u = plant_result.data.u[:, 0]
    for a, b in zip(plant_result.model.axes, loaded.axes, strict=True):
        np.testing.assert_array_equal(a.a, b.a)
        np.testing.assert_array_equal(a.b, b.b)
        assert a.nk == b.nk and a.ts_s == b.ts_s
        np.testing.assert_allclose(a.simulate(u), b.simulate(u))
    json.dumps(plant_result.to_dict())  # the full report is JSON-serialisable


def test_end_stop_is_detected():
    from needlebot.plant import Plant

    params = pipeline.IdentificationParams(
        duration_s=2.0, amplitude_fraction=0.9, compare_sine=False, travel_margin=0.15
    )
    with pytest.raises(ValueError, match="end stop"):
        pipeline.identify_plant(Plant, params)


def test_identify_command(tmp_path, capsys):
    from needlebot.cli import main

    out = tmp_path / "id"
    assert main(["identify", "--out", str(out), "--json", "--duration", "8"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["axes"]) == {"x_a", "y_a", "x_b", "y_b"}
    names = ("model.json", "identification.json", *FIGURE_FILES.values())
    for name in names:
        assert (out / name).stat().st_size > 0
    model = PlantModel.from_json(out / "model.json")
    assert [ax.na for ax in model.axes] == [report["axes"][n]["na"] for n in report["axes"]]
