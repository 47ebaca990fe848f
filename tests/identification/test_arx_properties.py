"""ARX properties (Hypothesis): any stable-or-not ARX model of any order and delay simulates as
its state-space form does, the one-step prediction on its own free run is exact, the static
gain is the steady state of a step, and the 4-axis model is the axes side by side; plus the
serialised form and the limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from needlebot.core.errors import UserError
from needlebot.identification.arx import ARXModel, PlantModel, StateSpace

coef = st.floats(-0.6, 0.6, allow_nan=False)


@st.composite
def arx_models(draw, nk_min: int = 0):
    na = draw(st.integers(0, 3))
    nb = draw(st.integers(1, 3))
    a = draw(st.lists(coef, min_size=na, max_size=na))
    b = draw(st.lists(st.floats(-2.0, 2.0), min_size=nb, max_size=nb))
    nk = draw(st.integers(nk_min, 3))
    return ARXModel(a=np.array(a, dtype=float), b=np.array(b, dtype=float), nk=nk)


inputs = st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=40).map(np.array)


@given(m=arx_models(), u=inputs)
def test_state_space_simulates_as_the_difference_equation(m, u):
    y = m.simulate(u)
    y_ss = m.state_space().simulate(u)[:, 0]
    if m.nk >= 1:
        np.testing.assert_allclose(y_ss, y, atol=1e-9)
    else:  # read with one sample of input delay (the MPC's reading): y one sample later
        np.testing.assert_allclose(y_ss[1:], y[:-1], atol=1e-9)
        assert y_ss[0] == 0.0


@given(m=arx_models(), u=inputs)
def test_one_step_prediction_of_a_free_run_is_the_run(m, u):
    y = m.simulate(u)
    np.testing.assert_allclose(m.predict(u, y), y, atol=1e-12)


@given(m=arx_models(nk_min=1), u=inputs, split=st.integers(1, 4))
def test_a_seeded_simulation_continues_the_run(m, u, split):
    y = m.simulate(u)
    split = min(split, len(u) - 1)
    np.testing.assert_allclose(m.simulate(u, y_init=y[:split]), y, atol=1e-12)


@given(m=arx_models(), step=st.floats(0.1, 2.0))
def test_static_gain_is_the_steady_state_of_a_step(m, step):
    # contractive when sum |a| < 1: the step response settles
    if np.abs(m.a).sum() >= 0.9:
        m = ARXModel(a=0.5 * m.a / max(np.abs(m.a).sum(), 1e-9), b=m.b, nk=m.nk)
    y = m.simulate(np.full(400, step))
    assert y[-1] == pytest.approx(step * m.static_gain, rel=1e-6, abs=1e-12)


@given(ms=st.lists(arx_models(nk_min=1), min_size=4, max_size=4), u=inputs)
def test_the_plant_model_is_the_axes_side_by_side(ms, u):
    pm = PlantModel(axes=tuple(ms))  # type: ignore[arg-type]
    U = np.column_stack([np.roll(u, i) * (i + 1) for i in range(4)])
    Y = pm.state_space().simulate(U)
    for i, m in enumerate(ms):
        np.testing.assert_allclose(Y[:, i], m.simulate(U[:, i]), atol=1e-9)
    back = PlantModel.from_dict(pm.to_dict())
    for a, b in zip(pm.axes, back.axes, strict=True):
        np.testing.assert_array_equal(a.theta, b.theta)
        assert (a.nk, a.ts_s) == (b.nk, b.ts_s)


@given(m=arx_models(), u=inputs)
def test_companion_form_for_one_input_term(m, u):
    if m.nb != 1 or m.na == 0:
        return
    c = m.companion()
    x, out = np.zeros(m.na), []
    for uk in u:
        x = c.A @ x + c.B[:, 0] * uk
        out.append((c.C @ x)[0])
    plain = ARXModel(a=m.a, b=m.b, nk=0)
    np.testing.assert_allclose(out, plain.simulate(u), atol=1e-9)


def test_the_serialised_model_has_its_gain_and_noise():
    m = ARXModel(a=[-0.5], b=[0.25, 0.05], nk=2, ts_s=0.02, noise_std=1e-6)
    d = m.to_dict()
    assert d == {
        "a": [-0.5],
        "b": [0.25, 0.05],
        "nk": 2,
        "ts_s": 0.02,
        "noise_std": 1e-6,
        "static_gain": pytest.approx(0.6),
    }
    back = ARXModel.from_dict(d)
    assert (back.nk, back.ts_s, back.noise_std) == (2, 0.02, 1e-6)
    assert ARXModel.from_dict({"a": [0.1], "b": [1.0], "ts_s": 0.01}).nk == 0
    assert ARXModel(a=[0.1], b=[1.0]).to_dict()["noise_std"] is None
    assert (m.na, m.nb) == (1, 2)
    np.testing.assert_array_equal(m.theta, [-0.5, 0.25, 0.05])


def test_state_space_shapes_are_checked():
    ok = dict(A=np.eye(2), B=np.ones((2, 1)), C=np.ones((1, 2)), D=np.zeros((1, 1)), ts_s=0.01)
    assert StateSpace(**ok).n_states == 2
    for key, bad in (("A", np.eye(3)), ("C", np.ones((1, 3))), ("D", np.zeros((2, 1)))):
        with pytest.raises(UserError, match="inconsistent state-space shapes"):
            StateSpace(**{**ok, key: bad})
    with pytest.raises(UserError, match=r"u must have shape \(N, 1\)"):
        StateSpace(**ok).simulate(np.ones((5, 2)))
    y = StateSpace(**ok).simulate(np.ones(3), x0=[1.0, 0.0])
    np.testing.assert_allclose(y[:, 0], [1.0, 3.0, 5.0])  # x grows by (1, 1) a step


def test_a_model_without_output_terms_is_a_moving_average():
    m = ARXModel(a=[], b=[0.5, 0.25], nk=1)
    u = np.array([1.0, 0.0, 0.0, 2.0, 0.0])
    np.testing.assert_allclose(m.simulate(u), [0.0, 0.5, 0.25, 0.0, 1.0])
    np.testing.assert_allclose(m.state_space().simulate(u)[:, 0], m.simulate(u))


def test_the_model_file_is_the_documented_document(tmp_path):
    axes = tuple(ARXModel(a=[-0.5], b=[0.1 * (i + 1)], nk=1, ts_s=0.02) for i in range(4))
    pm = PlantModel(axes=axes, ts_s=0.02, meta={"seed": 3})
    d = pm.to_dict()
    assert d["ts_s"] == 0.02 and d["meta"] == {"seed": 3}
    assert d["units"] == {"u": "rad (motor angle command)", "y": "m (block position)", "t": "s"}
    assert d["convention"] == "y(k) + sum a_i y(k-i) = sum_j b_j u(k-nk-j) + e(k)"
    assert list(d["axes"]) == ["x_a", "y_a", "x_b", "y_b"]
    assert d["axes"]["x_b"] == axes[2].to_dict()
    pm.to_json(tmp_path / "m.json")
    text = (tmp_path / "m.json").read_text()
    assert text.startswith('{\n  "ts_s": 0.02,\n  "units": {\n    "u"') and text.endswith("}\n")
    back = PlantModel.from_json(tmp_path / "m.json")
    assert back.meta == {"seed": 3} and back.ts_s == 0.02
    assert PlantModel.from_dict({k: v for k, v in d.items() if k != "meta"}).meta == {}
    ss = back.state_space()
    assert ss.ts_s == 0.02 and back.companion().ts_s == 0.02 and axes[0].state_space().ts_s == 0.02
    assert axes[0].companion().ts_s == 0.02


def test_axes_must_share_the_sample_time_to_rounding():
    axes = [ARXModel(a=[0.1], b=[1.0]) for _ in range(3)]
    PlantModel(axes=(*axes, ARXModel(a=[0.1], b=[1.0], ts_s=0.01 + 1e-13)))
    with pytest.raises(UserError) as info:
        PlantModel(axes=(*axes, ARXModel(a=[0.1], b=[1.0], ts_s=0.02)))
    assert str(info.value) == "axis y_b has Ts = 0.02 s, the model 0.01 s"
    with pytest.raises(UserError) as info:
        PlantModel(axes=tuple(axes))
    assert str(info.value) == "a PlantModel has 4 axes ('x_a', 'y_a', 'x_b', 'y_b'), got 3"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"a": [[0.1]], "b": [1.0]}, "ARX coefficients a and b must be 1-D, with at least one b"),
        ({"a": [0.1], "b": [[1.0]]}, "ARX coefficients a and b must be 1-D, with at least one b"),
        ({"a": [np.inf], "b": [1.0]}, "ARX coefficients must be finite"),
        ({"a": [0.1], "b": [1.0], "nk": -2}, "input delay nk must be >= 0, got -2"),
    ],
)
def test_bad_models_have_one_line_messages(kwargs, message):
    with pytest.raises(UserError) as info:
        ARXModel(**kwargs)
    assert str(info.value) == message
    with pytest.raises(UserError) as info:
        ARXModel(a=[-0.5], b=[0.1, 0.2]).companion()
    assert str(info.value) == "the paper's companion form (eqs. 28-30) has one input term, nb = 1"


def test_a_direct_feedthrough_adds_to_the_output():
    ok = dict(
        A=np.zeros((1, 1)), B=np.ones((1, 1)), C=np.ones((1, 1)), D=np.full((1, 1), 2.0), ts_s=0.01
    )
    np.testing.assert_allclose(StateSpace(**ok).simulate([1.0, 0.0, 0.0])[:, 0], [2.0, 1.0, 0.0])


def test_repeated_input_lags_add_up():
    # every b term at its own lag: y(k+1) = b0 u(k-1) + b1 u(k-2)
    from needlebot.identification.arx import realisation

    A, B, C = realisation([0.0], [0.5, 0.25], 2)
    x = np.zeros(A.shape[0])
    out = []
    for uk in [1.0, 0.0, 0.0, 0.0]:
        out.append((C @ x)[0])
        x = A @ x + B[:, 0] * uk
    np.testing.assert_allclose(out, [0.0, 0.0, 0.5, 0.25])
    A1, B1, _ = realisation([-0.3], [0.7], 1)
    assert B1[0, 0] == 0.7 and A1[0, 0] == pytest.approx(0.3)
