"""FrameRenderer, markers, captions, look-at views and camera projection."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from needlebot import render
from needlebot.core.errors import UserError

pytestmark = pytest.mark.gl
WIDTH, HEIGHT = 160, 120


def _renderer(model: mujoco.MjModel, **kw: object) -> render.FrameRenderer:
    return render.FrameRenderer(model, render.RenderSettings(width=WIDTH, height=HEIGHT, **kw))


def test_frame_is_not_blank_and_shows_the_bar(backend, scene) -> None:
    model, data = scene
    with _renderer(model, camera="iso") as r:
        frame = r.render(data)
    assert r.backend == backend
    assert frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    red = (frame[..., 0] > 120) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    assert red.sum() > 50


def test_projection_finds_the_bar_where_it_is_drawn(backend, scene) -> None:
    model, data = scene
    with _renderer(model, camera="iso") as r:
        frame = r.render(data)
        x, y = r.project(np.array([[0.0, 0.0, 0.1]]))[0]
        behind = r.project(np.array([[1.0, -1.0, 1.0]]))  # behind the camera
    red = (frame[..., 0] > 120) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    ys, xs = np.nonzero(red)
    assert abs(x - xs.mean()) < 8 and abs(y - ys.mean()) < 8
    assert np.isnan(behind).all()


def test_scene_changes_with_state_camera_and_view(backend, scene) -> None:
    model, data = scene
    with _renderer(model, camera="iso") as r, _renderer(model, camera="free") as free:
        before = r.render(data)
        near = r.render(data, view=render.LookAt((0.0, 0.0, 0.1), distance_m=0.15))
        # the look-at view is centred on its target
        assert np.allclose(r.project(np.array([[0.0, 0.0, 0.1]])), [[80, 60]], atol=0.5)
        data.qpos[0] = np.pi / 2
        mujoco.mj_forward(model, data)
        after = r.render(data)
        other = free.render(data)
    assert r.camera_id == 0 and free.camera_id == -1 and free.camera_name == "free"
    assert np.abs(after.astype(int) - before).max() > 50
    assert np.abs(other.astype(int) - after).mean() > 1.0
    assert np.abs(near.astype(int) - before).mean() > 5.0


def test_caption_marks_and_leaves_input_alone(backend, scene) -> None:
    model, data = scene
    with _renderer(model) as r:
        plain = r.render(data)
        one = r.render(data, caption="t = 1.00 s")
        two = r.render(data, caption=["t = 2.00 s", "tip = (1.0, 2.0, -45.0) mm"])
        marked = r.render(data, markers=[render.Marker((0.0, 0.0, 0.2), 0.03, (0, 0, 1, 1))])
    changed = np.any(one != plain, axis=2)
    assert changed.sum() > 100 and not changed[HEIGHT // 2 :, WIDTH // 2 :].any()
    assert np.any(one != two)
    copy = plain.copy()
    render.draw_caption(plain, "x")
    assert np.array_equal(plain, copy)
    blue = (marked[..., 2] > 100) & (marked[..., 0] < 60)
    assert blue.sum() > 20 + ((plain[..., 2] > 100) & (plain[..., 0] < 60)).sum()


def test_settings_and_camera_errors(backend, scene) -> None:
    model, data = scene
    with pytest.raises(UserError, match="unknown camera 'top'.*'iso'"):
        render.FrameRenderer(model, render.RenderSettings(camera="top"))
    with pytest.raises(UserError, match="width"):
        render.RenderSettings(width=0)
    assert render.RenderSettings(width=640, height=480).shadow_map_px == 1024
    assert model.vis.global_.offwidth < 800
    shadows = render.RenderSettings(width=800, height=600, shadows=True)
    with render.FrameRenderer(model, shadows) as r:
        assert r.render(data).shape == (600, 800, 3)
    # the model is left as it was
    assert model.vis.global_.offwidth < 800 and model.vis.quality.shadowsize != 1024


def test_robot_camera_frames_both_blocks_and_the_needle(backend, plant) -> None:
    """The default camera sees every moving part of the robot, with a margin."""
    model, data = plant.model, plant.data
    names = ["pivot_a", "pivot_b", "sleeve_pivot"]
    sites = np.array([data.site(n).xpos for n in names])
    moving = np.array([data.geom_xpos[i] for i in range(model.ngeom) if model.geom_bodyid[i]])
    with render.FrameRenderer(model, render.RenderSettings()) as r:
        r.render(data)
        assert r.camera_name == "robot"
        px = r.project(np.vstack([sites, moving]))
    assert np.all(px[:, 0] > 10) and np.all(px[:, 0] < 630)
    assert np.all(px[:, 1] > 10) and np.all(px[:, 1] < 470)
