"""The command path without a link (needlebot.link.constant): a run through it is the same run,
to the bit, as through a LinkSession of the loop's equivalent link (``effective_link``): every
log array, the applied changes and the stats; the echoes the MPC learns the delay from included.
"""

import dataclasses

import numpy as np
import pytest

from controllers.surrogate import plant_model
from needlebot.controllers import create
from needlebot.controllers.base import ControlContext
from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry
from needlebot.link import ChannelParams, LinkParams, PlayoutParams
from needlebot.link.constant import ConstantSession
from needlebot.link.session import LinkSession
from needlebot.loop import Loop, LoopParams, command_path
from needlebot.loop.reference import paper_sines, sample_times
from needlebot.plant import Plant

#: Log fields that are wall times, not results.
TIMING = ("solve_time_s", "wall_time_s")


@pytest.fixture(scope="module")
def plant():
    return Plant()


def _controller(plant, name):
    lo, hi = plant.u_limits_rad()
    ctx = ControlContext(
        ts_s=0.01,
        geometry=Geometry(),
        m_per_rad=plant.m_per_rad,
        model=plant_model(),
        delay_s=None,  # the MPC learns the delay from the echoes
        u_min_rad=lo,
        u_max_rad=hi,
        max_motor_speed_rad_s=plant.params.max_motor_speed_rad_s,
    )
    return create(name, ctx, **({"np_steps": 30, "nc_steps": 10} if name == "mpc" else {}))


def _through_link_session(params, seed, dt_s, t0_s, u0_rad, clock=None):
    """A LinkSession of the same link, built where the loop builds its ConstantSession."""
    arrival = PlayoutParams(mode="arrival")
    return LinkSession(params, arrival, seed, dt_s, t0_s, u0_rad, clock=clock)


def _run(plant, name, params, monkeypatch=None):
    """(log, the echoes the controller saw) of a run, through a LinkSession if monkeypatched."""
    ref = paper_sines(sample_times(params.duration_s, params.ts_s))
    q0 = np.clip(ref[0] + [4e-3, -4e-3, -4e-3, 4e-3], -0.02, 0.02)
    ctrl = _controller(plant, name)
    echoes, step = [], ctrl.step

    def recording(measurement, reference_m):
        echoes.append(measurement.link)
        return step(measurement, reference_m)

    ctrl.step = recording
    loop = Loop(plant, ctrl, ref, params, q0_m=q0)
    if monkeypatch is None:
        log = loop.run()
        assert type(loop.session) is ConstantSession
        return log, echoes
    with monkeypatch.context() as patch:
        patch.setattr(command_path, "ConstantSession", _through_link_session)
        log = loop.run()
    assert type(loop.session) is LinkSession
    return log, echoes


def _assert_same_echoes(fast, slow):
    """The same echoes; the times of the command side within rounding: the link stamps a
    command's arrival as t + d, the constant path as the time of the physics step that takes
    it in, t0 + step dt, the same instant rounded apart."""
    assert len(fast) == len(slow)
    assert [e is None for e in fast] == [e is None for e in slow]
    for a, b in zip(fast, slow):
        if a is not None:
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=0, atol=1e-12)
            assert (a.seq, a.cmd_seq, a.cmd_row, a.rx_seq) == (b.seq, b.cmd_seq, b.cmd_row, b.rx_seq)
            assert (a.sent_s, a.received_s) == (b.sent_s, b.received_s)


def _assert_same(fast, slow):
    for f in dataclasses.fields(fast):
        if f.name in TIMING:
            continue
        a, b = getattr(fast, f.name), getattr(slow, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape, f.name
            assert a.tobytes() == b.tobytes(), f.name  # to the bit, nan where nan
        elif isinstance(a, dict):
            timeless = {k: v for k, v in a.items() if "time" not in k}
            assert timeless == {k: v for k, v in b.items() if "time" not in k}, f.name
        else:
            assert a == b, f.name


# (command delay, measurement delay, measurement jitter (ms), robot clock, lead-in (s))
CASES = [
    (0.0, 0.0, 0.0, False, 0.0),
    (40.0, 0.0, 0.0, False, 0.0),
    (250.0, 20.0, 0.0, False, 0.3),
    (0.0, 10.0, 16.0, False, 0.0),
    (70.0, 30.0, 24.0, True, 0.2),
    (130.0, 0.0, 0.0, True, 0.0),
]


@pytest.mark.parametrize("name", ["pid", "mpc"])
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(str(x) for x in c))
def test_the_constant_path_is_the_link_session_of_its_link(plant, monkeypatch, name, case):
    cd, md, mj, clock, lead = case
    params = LoopParams(
        duration_s=1.5,
        command_delay_ms=cd,
        measurement_delay_ms=md,
        measurement_jitter_ms=mj,
        clock_offset_ms=4.0 if clock else 0.0,
        clock_drift_ppm=80.0 if clock else 0.0,
        lead_in_s=lead,
        seed=5,
    )
    fast, fast_echoes = _run(plant, name, params)
    slow, slow_echoes = _run(plant, name, params, monkeypatch)
    _assert_same(fast, slow)
    _assert_same_echoes(fast_echoes, slow_echoes)
    assert len(fast.applied_change_step) > 100  # a new command in force every period


def test_the_echoes_carry_the_command_in_force_at_its_step(plant):
    """With a delay, a command comes into force at the time of the physics step that takes it
    in; without one, at its sending time; the echo of a reading names it."""
    u0 = np.zeros(4)
    link = LinkParams(uplink=ChannelParams(delay_ms=30.0), downlink=ChannelParams(delay_ms=10.0))
    session = ConstantSession(link, 0, 0.001, -0.5, u0)
    plant.reset(np.zeros(4))
    session.send(-0.5, 0, np.full((1, 4), 1e-3), 0.01, None)
    assert session.apply_now(plant, 0) is u0
    assert session.advance(plant, 0, 40) == 40
    assert session.change_steps == [30]
    session.robot_sample(-0.46, np.ones(4))
    assert session.receive(-0.46 + 0.009) is None
    blocks, echo = session.receive(-0.45)
    np.testing.assert_array_equal(blocks, np.ones(4))
    assert (echo.seq, echo.cmd_seq, echo.cmd_row, echo.rx_seq) == (0, 0, 0, 0)
    assert echo.cmd_applied_s == echo.rx_received_s == -0.5 + 30 * 0.001
    assert echo.received_s == -0.46 + 10.0 * 1e-3
    assert session.receive(-0.40) is None  # nothing newer


@pytest.mark.parametrize(
    "link",
    [
        LinkParams(uplink=ChannelParams(delay_ms=30.0, jitter="uniform", jitter_ms=5.0)),
        LinkParams(uplink=ChannelParams(delay_ms=30.0, loss=0.1)),
        LinkParams(uplink=ChannelParams(delay_ms=30.5)),
        LinkParams(downlink=ChannelParams(loss=0.1)),
    ],
)
def test_a_link_that_is_not_a_constant_delay_is_refused(link):
    with pytest.raises(UserError):
        ConstantSession(link, 0, 0.001, 0.0, np.zeros(4))
