"""ARX models and their state-space forms."""

import numpy as np
import pytest

from needlebot.identification.arx import ARXModel, PlantModel, realisation


@pytest.mark.parametrize(("nk", "nb"), [(0, 1), (1, 1), (1, 2), (0, 2), (2, 3)])
def test_state_space_reproduces_the_difference_equation(nk, nb):
    rng = np.random.default_rng(nk * 10 + nb)
    u = rng.standard_normal(80)
    m = ARXModel(a=[-1.2, 0.4], b=np.arange(1, nb + 1) * 0.1, nk=nk)
    y = m.simulate(u)
    ss = m.state_space()
    y_ss = ss.simulate(u)[:, 0]
    if nk >= 1:
        np.testing.assert_allclose(y_ss, y, atol=1e-12)
    else:  # nk = 0 is read with one sample of input delay: the same outputs, one sample later
        np.testing.assert_allclose(y_ss[1:], y[:-1], atol=1e-12)
        assert y_ss[0] == 0.0
    # the state is measurable: [y(k), y(k-1), u(k-1), ...] predicts y(k+1) exactly
    k = 40
    y_d = y_ss
    x = np.concatenate([y_d[k : k - 2 : -1], u[k - 1 :: -1][: ss.A.shape[0] - 2]])
    np.testing.assert_allclose((ss.C @ (ss.A @ x + ss.B[:, 0] * u[k]))[0], y_d[k + 1], atol=1e-12)


def test_realisation_needs_an_input_delay():
    with pytest.raises(ValueError, match="nk >= 1"):
        realisation([-0.5], [0.1], 0)


def test_companion_form_reads_the_output_one_step_later():
    m = ARXModel(a=[-1.2, 0.4], b=[0.3])
    c = m.companion()
    x, out = np.zeros(2), []
    for uk in np.sin(np.arange(30)):
        x = c.A @ x + c.B[:, 0] * uk
        out.append(x[-1])
    np.testing.assert_allclose(out, m.simulate(np.sin(np.arange(30))), atol=1e-12)
    with pytest.raises(ValueError, match="nb = 1"):
        ARXModel(a=[-0.5], b=[0.1, 0.2]).companion()


def test_static_gain_and_one_step_prediction():
    m = ARXModel(a=[-0.5], b=[0.25], nk=1)
    assert m.static_gain == pytest.approx(0.5)
    u = np.ones(50)
    y = m.simulate(u)
    assert y[-1] == pytest.approx(0.5, rel=1e-9)
    np.testing.assert_allclose(m.predict(u, y)[1:], y[1:], atol=1e-12)


def test_plant_model_json_round_trip_and_block_diagonal(tmp_path):
    axes = tuple(ARXModel(a=[-0.5 - 0.1 * i], b=[0.1], nk=1) for i in range(4))
    pm = PlantModel(axes=axes)
    pm.to_json(tmp_path / "m.json")
    back = PlantModel.from_json(tmp_path / "m.json")
    for a, b in zip(pm.axes, back.axes, strict=True):
        np.testing.assert_array_equal(a.theta, b.theta)
        assert a.nk == b.nk
    ss = pm.state_space()
    assert ss.A.shape == (8, 8) and ss.B.shape == (8, 4) and ss.C.shape == (4, 8)
    for i in range(4):  # each input drives only its own axis's two states
        rows = np.flatnonzero(ss.B[:, i])
        assert rows.min() >= 2 * i and rows.max() < 2 * i + 2


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"a": [np.nan], "b": [1.0]}, "finite"),
        ({"a": [0.1], "b": []}, "at least one b"),
        ({"a": [0.1], "b": [1.0], "nk": -1}, "nk"),
    ],
)
def test_bad_models_are_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        ARXModel(**kwargs)


def test_plant_model_needs_four_axes_with_one_sample_time():
    with pytest.raises(ValueError, match="4 axes"):
        PlantModel(axes=(ARXModel(a=[0.1], b=[1.0]),))
    axes = [ARXModel(a=[0.1], b=[1.0]) for _ in range(3)] + [ARXModel(a=[0.1], b=[1.0], ts_s=0.02)]
    with pytest.raises(ValueError, match="Ts"):
        PlantModel(axes=tuple(axes))
    with pytest.raises(ValueError, match="lacks"):
        PlantModel.from_dict({"ts_s": 0.01, "axes": {}})
