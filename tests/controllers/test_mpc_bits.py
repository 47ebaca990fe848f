"""The constrained step gives the bits of its plain formulation: every move planned, the linear
term ``-H dU`` of each axis that breaks a bound, that axis's QP solved and its plan replaced,
the first moves taken (the reference below, run on a twin of the controller under test)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from controllers.surrogate import LinearPlant, context, plant_model, sines, step_ref
from needlebot.controllers import Measurement, create


def _plain_moves(self, xi, r_g, ref):
    """MPC._moves of the block-tracking MPC as first written (the reference)."""
    nc = self.settings.nc_steps
    dU = (self._K @ self._z).reshape(4, nc)
    bad = self._violations(dU)
    if bad is None:
        return dU[:, 0]
    self._active_steps += 1
    for group in self._groups:
        ax = group.rows
        if not np.any(bad[ax]):
            continue
        sol = group.solve(-group.H @ dU[ax.start], self._u_prev[ax])
        dU[ax] = 0.0 if sol is None else sol.reshape(len(group.axes), nc)
    return dU[:, 0]


def _run(ctrl, ref_fn, n=120):
    model = plant_model()
    p = LinearPlant(model, delay_steps=0)
    ctrl.reset(Measurement(0.0, p.output()), np.zeros(4))
    U = []
    for k in range(n):
        ref = np.array([ref_fn((k + i) * 0.01) for i in range(ctrl.preview_steps)])
        U.append(ctrl.step(Measurement(k * 0.01, p.output()), ref).copy())
        p.apply(U[-1])
    return np.array(U)


@pytest.mark.parametrize("name", ["mpc-paper", "mpc-delay-aware"])
@pytest.mark.parametrize("ref_fn", [step_ref, lambda t: sines(4 * t)], ids=["step", "sines"])
def test_the_constrained_step_gives_the_bits_of_its_plain_formulation(name, ref_fn):
    kw = {"max_motor_speed_rad_s": 60.0}  # a bound that the moves break on most steps
    fast = create(name, context(delay_s=0.0), **kw)
    plain = create(name, context(delay_s=0.0), **kw)
    core = getattr(plain, "core", plain)
    core._moves = types.MethodType(_plain_moves, core)
    U_fast, U_plain = _run(fast, ref_fn), _run(plain, ref_fn)
    stats = fast.stats()
    assert stats["constrained_steps"] > 30 and stats["qp_solves"] > stats["constrained_steps"]
    assert U_fast.tobytes() == U_plain.tobytes()


@pytest.mark.parametrize("name", ["mpc-paper", "mpc-delay-aware"])
def test_the_fast_paths_probe_decides_as_the_whole_product(name):
    """After a step the fast path could not take, the row that broke it alone decides the next
    step when it is beyond its bound by more than the rounding: the same commands, bit for bit,
    as a twin whose probe never decides."""
    kw = {"max_motor_speed_rad_s": 60.0}
    probed = create(name, context(delay_s=0.0), **kw)
    whole = create(name, context(delay_s=0.0), **kw)
    fast_p, fast_w = (getattr(c, "core", c)._fast for c in (probed, whole))
    fast_w._probe_tol = np.inf
    for ref_fn in (step_ref, lambda t: sines(4 * t)):
        assert _run(probed, ref_fn).tobytes() == _run(whole, ref_fn).tobytes()
    assert fast_p.probe_exits > 20 and fast_w.probe_exits == 0
