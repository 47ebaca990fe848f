"""GL back-end selection (needlebot.render.gl)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from needlebot.core.errors import RunError
from needlebot.render import gl


@pytest.fixture()
def fresh(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    """Selection state and environment restored after the test."""
    monkeypatch.setattr(gl, "_selected", None)
    for name in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):
        monkeypatch.setenv(name, os.environ.get(name, ""))
        monkeypatch.delenv(name)
    return monkeypatch


def test_auto_selection_prefers_egl_then_osmesa(fresh: pytest.MonkeyPatch) -> None:
    found = {"EGL": None, "OSMesa": "libOSMesa.so.8"}
    fresh.setattr(gl.ctypes.util, "find_library", lambda name: found[name])
    assert gl.select_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa" and os.environ["PYOPENGL_PLATFORM"] == "osmesa"
    fresh.setattr(gl, "_selected", None)
    found["EGL"] = "libEGL.so.1"
    assert gl.select_backend() == "osmesa"  # MUJOCO_GL is set now and is respected
    fresh.delenv("MUJOCO_GL")
    fresh.delenv("PYOPENGL_PLATFORM")
    fresh.setattr(gl, "_selected", None)
    assert gl.select_backend() == "egl"


def test_no_backend_names_the_debian_packages(fresh: pytest.MonkeyPatch) -> None:
    fresh.setattr(gl.ctypes.util, "find_library", lambda name: None)
    with pytest.raises(gl.GLBackendError) as err:
        gl.select_backend()
    assert isinstance(err.value, RunError)
    text = str(err.value)
    assert "apt-get install --no-install-recommends libegl1 libopengl0 libgl1-mesa-dri" in text
    assert "apt-get install --no-install-recommends libosmesa6" in text


def test_pyopengl_platform_limits_the_candidates(fresh: pytest.MonkeyPatch) -> None:
    fresh.setattr(gl.ctypes.util, "find_library", lambda name: f"lib{name}.so")
    fresh.setenv("PYOPENGL_PLATFORM", "osmesa")
    assert gl.select_backend() == "osmesa"
    fresh.setattr(gl, "_selected", None)
    fresh.delenv("MUJOCO_GL")
    fresh.setenv("PYOPENGL_PLATFORM", "glx")
    with pytest.raises(gl.GLBackendError, match="PYOPENGL_PLATFORM='glx'"):
        gl.select_backend()


def test_disabled_or_unknown_mujoco_gl_is_an_error(fresh: pytest.MonkeyPatch) -> None:
    fresh.setenv("MUJOCO_GL", "off")
    with pytest.raises(gl.GLBackendError, match="disabled"):
        gl.select_backend()
    fresh.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(gl.GLBackendError, match="'vulkan' is not a back end"):
        gl.select_backend()


@pytest.mark.gl
def test_selection_works_after_mujoco_was_imported(backend: str) -> None:
    """MUJOCO_GL unset and mujoco imported first (it then picks GLFW, which has no display)."""
    script = textwrap.dedent(
        """
        import mujoco
        from needlebot import render
        model = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><light pos='0 0 1'/><geom type='sphere' size='0.1'/>"
            "</worldbody></mujoco>")
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with render.FrameRenderer(model, render.RenderSettings(width=32, height=32)) as r:
            frame = r.render(data)
        print(r.backend, float(frame.std()))
        """
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    name, std = proc.stdout.split()
    assert name in gl.AUTO_BACKENDS and float(std) > 1.0
    assert "Traceback" not in proc.stderr
