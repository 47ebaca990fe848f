"""Fixtures of the rendering tests: the GL back end (skips without one, never under CI), a small
scene with a camera and one moving body, and the robot's plant."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from needlebot import render

#: A small scene with a fixed camera, a light that casts shadows and one moving body.
SCENE_XML = """
<mujoco>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1" castshadow="true"/>
    <geom type="plane" size="1 1 0.1" rgba="0.3 0.3 0.35 1"/>
    <camera name="iso" pos="0.5 -0.5 0.5" xyaxes="1 1 0 -0.5 0.5 1"/>
    <body name="bar" pos="0 0 0.1">
      <joint name="spin" type="hinge" axis="0 0 1"/>
      <geom type="box" size="0.1 0.02 0.02" rgba="0.8 0.2 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="session")
def backend() -> str:
    """The GL back end; skips only when the machine has none, and never under CI."""
    model = mujoco.MjModel.from_xml_string(SCENE_XML)
    try:
        with render.FrameRenderer(model, render.RenderSettings(width=16, height=16)) as r:
            return r.backend
    except render.GLBackendError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must provide a GL back end for headless rendering: {exc}")
        pytest.skip(f"no OpenGL back end for headless rendering on this machine: {exc}")


@pytest.fixture()
def scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(SCENE_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.fixture()
def plant():  # noqa: ANN201 - needlebot.plant.Plant
    from needlebot.plant import Plant

    p = Plant()
    p.reset(np.array([0.004, -0.003, -0.002, 0.002]))
    return p
