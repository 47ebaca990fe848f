"""The registry: built-ins with their capabilities, errors, entry-point plug-ins, the docs'
example, duplicates."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest

from controllers.surrogate import (
    RHO,
    ROOT,
    STEP,
    TS,
    context,
    plant_model,
    run,
    step_ref,
)
from needlebot.controllers import (
    Measurement,
    UnknownControllerError,
    available,
    create,
    info,
    register,
    unregister,
)
from needlebot.controllers.builtins import BUILTIN_NAMES
from needlebot.controllers.mpc import MPCSettings


def test_registry_builtins_and_errors():
    names = available()
    for n in ("mpc", "mpc-paper", "mpc-delay-aware", "pid", "pid-paper"):
        assert n in names
    with pytest.raises(UnknownControllerError, match="unknown controller 'nope'.*mpc"):
        create("nope", context())
    with pytest.raises(ValueError, match="kq"):
        create("pid", context(), kq=1.0)
    with pytest.raises(ValueError, match="open-loop.*gain"):
        create("open-loop", context(), gain=1.0)


def test_builtins_declare_their_capabilities():
    for name in ("mpc", "mpc-delay-aware", "mpc-paper"):
        assert info(name).needs_model and info(name).settings_type is MPCSettings
    for name in ("pid", "pid-tuned", "pid-paper", "open-loop"):
        assert not info(name).needs_model
    # the built-ins only: an installed plug-in (an entry point) is in available() too
    assert set(BUILTIN_NAMES) <= set(available())
    rows = {name: info(name).paper_row for name in BUILTIN_NAMES}
    assert rows == {
        "mpc": None,
        "mpc-delay-aware": None,
        "mpc-paper": "MPC",
        "pid": None,
        "pid-tuned": None,
        "pid-paper": "pid",
        "open-loop": "reality",
    }
    assert set(info("pid").search_space) == {"kp", "ki"}
    assert info("mpc").search_space == {}


def test_pid_paper_is_the_velocity_form_with_the_papers_gains():
    """From rest with an error e, the velocity form moves the commanded position by
    Ts (Kp e + Ki e Ts) in its first period (Kp = 13, Ki = 2 1/s, no feed-forward)."""
    ctrl = create("pid-paper", context())
    ctrl.reset(Measurement(0.0, np.zeros(4)), np.zeros(4))
    u = ctrl.step(Measurement(0.0, np.zeros(4)), STEP[None, :])
    np.testing.assert_allclose(u * RHO, TS * (13.0 * STEP + 2.0 * STEP * TS), rtol=1e-12)


def test_a_plugin_with_any_name_gets_what_it_declares():
    def factory(context, **settings):
        return create("pid", context, **settings)

    entry = register("zz-model-based", factory, needs_model=True, paper_row="MPC")
    try:
        assert info("zz-model-based") is entry and entry.needs_model
    finally:
        unregister("zz-model-based")


def test_entry_point_plugin(tmp_path, monkeypatch):
    pkg = tmp_path / "nb_test_plugin"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "import numpy as np\n"
        "class Hold:\n"
        "    preview_steps = 1\n"
        "    def __init__(self, context, gain=1.0):\n"
        "        self.name, self.ctx, self.gain = 'ep-hold', context, gain\n"
        "    def reset(self, measurement, u0_rad):\n"
        "        pass\n"
        "    def step(self, measurement, reference_m):\n"
        "        return self.gain * reference_m[0] / self.ctx.m_per_rad\n"
        "    def stats(self):\n"
        "        return {}\n"
        "def make(context, **settings):\n"
        "    return Hold(context, **settings)\n"
    )
    dist = tmp_path / "nb_test_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: nb-test-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[needlebot.controllers]\nep-hold = nb_test_plugin:make\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "ep-hold" in available()
    ctrl = create("ep-hold", context(), gain=1.0)
    Y, _ = run(ctrl, plant_model(), step_ref, 100)  # open loop on an exact-gain plant
    np.testing.assert_allclose(Y[-1], STEP, atol=1e-12)
    monkeypatch.delitem(sys.modules, "nb_test_plugin", raising=False)


@pytest.mark.parametrize("doc", ["docs/controllers.md", "README.md"])
def test_docs_example_plugin_runs(doc):
    text = (ROOT / doc).read_text()
    code = next(c for c in re.findall(r"```python\n(.*?)```", text, re.S) if "my-p" in c)
    try:
        exec(compile(code, doc, "exec"), {})
        ctrl = create("my-p", context(), kp=0.8)
        Y, _ = run(ctrl, plant_model(gain=0.9 * RHO), step_ref, 100)
        # A P controller with feed-forward: y = 0.9 (r + 0.8 (r - y)) -> y = 1.62 r / 1.72.
        np.testing.assert_allclose(Y[-1], STEP * 1.62 / 1.72, rtol=1e-9)
        assert ctrl.stats()["steps"] == 100
    finally:
        unregister("my-p")


def test_register_rejects_duplicates():
    def factory(context, **settings):
        return create("pid", context, **settings)

    register("dup-test", factory)
    try:
        with pytest.raises(ValueError, match="already registered"):
            register("dup-test", lambda c: None)
    finally:
        unregister("dup-test")
