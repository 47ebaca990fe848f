"""Headless rendering: backend choice, frames, captions, video and PNG files, the recorder."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import imageio
import mujoco
import numpy as np
import pytest

from needlebot import render

#: A small scene with a fixed camera, a light that casts shadows and one moving body.
SCENE_XML = """
<mujoco>
  <visual><quality shadowsize="512"/></visual>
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
WIDTH, HEIGHT = 160, 120


@pytest.fixture(scope="module")
def backend() -> str:
    """The GL backend; skips only when the machine has none, and never under CI."""
    model = mujoco.MjModel.from_xml_string(SCENE_XML)
    try:
        name = render.select_gl_backend()
        with render.FrameRenderer(model, render.RenderSettings(width=16, height=16)):
            return name
    except render.GLBackendError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must provide a GL backend for headless rendering: {exc}")
        pytest.skip(f"no OpenGL backend for headless rendering on this machine: {exc}")


@pytest.fixture()
def scene():
    model = mujoco.MjModel.from_xml_string(SCENE_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _renderer(model, **kw) -> render.FrameRenderer:
    return render.FrameRenderer(model, render.RenderSettings(width=WIDTH, height=HEIGHT, **kw))


def test_frame_is_not_blank(backend, scene):
    model, data = scene
    with _renderer(model, camera="iso") as r:
        frame = r.render(data)
    assert r.backend == backend
    assert frame.shape == (HEIGHT, WIDTH, 3) and frame.dtype == np.uint8
    assert frame.reshape(-1, 3).std(axis=0).max() > 5.0
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    # The red bar is in view: some pixels are clearly red.
    red = (frame[..., 0] > 120) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    assert red.sum() > 50


def test_scene_changes_with_state_and_camera(backend, scene):
    model, data = scene
    with _renderer(model, camera="iso") as r, _renderer(model, camera="free") as free:
        before = r.render(data)
        data.qpos[0] = np.pi / 2
        mujoco.mj_forward(model, data)
        after = r.render(data)
        other_view = free.render(data)
    assert r.camera_id == 0 and free.camera_id == -1
    assert np.abs(after.astype(int) - before).max() > 50
    assert np.abs(other_view.astype(int) - after).mean() > 1.0


def test_caption_changes_pixels_and_differs_by_text(backend, scene):
    model, data = scene
    with _renderer(model) as r:
        plain = r.render(data)
        one = r.render(data, caption="t = 1.00 s")
        two = r.render(data, caption=["t = 2.00 s", "tip = (1.0, 2.0, -45.0) mm"])
    assert one.shape == plain.shape and one.dtype == np.uint8
    changed = np.any(one != plain, axis=2)
    assert changed.sum() > 100
    # The caption sits in the top-left corner; the bottom-right quarter is untouched.
    assert not changed[HEIGHT // 2 :, WIDTH // 2 :].any()
    assert np.any(one != two)
    # draw_caption leaves its input alone.
    copy = plain.copy()
    render.draw_caption(plain, "x")
    assert np.array_equal(plain, copy)


def test_markers_are_drawn(backend, scene):
    model, data = scene
    with _renderer(model, camera="iso") as r:
        plain = r.render(data)
        marked = r.render(data, markers=[render.Marker((0.0, 0.0, 0.2), 0.03, (0, 0, 1, 1))])
    blue = (marked[..., 2] > 100) & (marked[..., 0] < 60)
    assert blue.sum() > 20 and blue.sum() > ((plain[..., 2] > 100) & (plain[..., 0] < 60)).sum()


def test_unknown_camera_names_the_available_ones(backend, scene):
    model, _ = scene
    with pytest.raises(ValueError, match="unknown camera 'top'.*'iso'"):
        render.FrameRenderer(model, render.RenderSettings(camera="top"))


def test_frame_bigger_than_offscreen_buffer(backend, scene):
    model, data = scene
    assert model.vis.global_.offwidth < 800
    with render.FrameRenderer(model, render.RenderSettings(width=800, height=600)) as r:
        assert r.render(data).shape == (600, 800, 3)


def test_video_roundtrip_frame_count_and_png(backend, scene, tmp_path):
    model, data = scene
    path = tmp_path / "sub" / "run.mp4"
    n_steps, ts_s, fps = 100, 0.01, 30.0  # 1 s of a 100 Hz loop -> frames at 0, 1/30, ... 0.99 s
    with (
        _renderer(model, camera="iso") as r,
        render.VideoWriter(path, render.VideoSettings(fps)) as video,
    ):
        rec = render.Recorder(r, video, fps=fps)
        for k in range(n_steps):
            data.qpos[0] = 0.05 * k
            mujoco.mj_forward(model, data)
            rec.record(data, k * ts_s, caption=lambda k=k: f"t = {k * ts_s:.2f} s")
        last = rec.last_frame
    expected = int(np.floor((n_steps - 1) * ts_s * fps + 1e-9)) + 1
    assert rec.frames_rendered == rec.frames_written == expected == 30
    assert path.exists() and not list(path.parent.glob(".*partial*"))
    with imageio.v2.get_reader(path, format="FFMPEG") as reader:
        meta = reader.get_meta_data()
        frames = [f for f in reader]
    assert len(frames) == expected
    assert frames[0].shape == (HEIGHT, WIDTH, 3)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(fps)
    # Lossy, but the last frame decodes close to what was rendered.
    assert np.abs(frames[-1].astype(float) - last).mean() < 6.0

    png = render.write_png(tmp_path / "frame.png", last)
    assert np.array_equal(imageio.v3.imread(png), last)


def test_recorder_samples_at_fps_and_repeats_for_slow_loops():
    class Stub:
        calls = 0

        def render(self, data, caption=None, markers=()):
            Stub.calls += 1
            return np.zeros((2, 2, 3), np.uint8)

    sink: list[np.ndarray] = []
    rec = render.Recorder(Stub(), sink, fps=30.0)
    for k in range(300):  # 3 s at 100 Hz
        rec.record(None, k * 0.01)
    assert len(sink) == rec.frames_rendered == 90 == Stub.calls

    sink2: list[np.ndarray] = []
    slow = render.Recorder(Stub(), sink2, fps=30.0)
    for k in range(11):  # 10 Hz loop up to 1 s: each call covers 3 frame periods
        slow.record(None, k * 0.1)
    assert slow.frames_rendered == 11 and len(sink2) == slow.frames_written == 31
    assert slow.due(1.0) == 0


def test_video_writer_rejects_bad_frames(tmp_path):
    with pytest.raises(ValueError, match="even frame dimensions"):
        with render.VideoWriter(tmp_path / "odd.mp4") as video:
            video.append(np.zeros((11, 16, 3), np.uint8))
    assert not list(tmp_path.iterdir())  # nothing, not even a partial file, left behind
    with pytest.raises(ValueError, match="differs"):
        with render.VideoWriter(tmp_path / "mixed.mp4") as video:
            video.append(np.zeros((16, 16, 3), np.uint8))
            video.append(np.zeros((16, 18, 3), np.uint8))
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="uint8"):
        render.VideoWriter(tmp_path / "f.mp4").append(np.zeros((16, 16, 3), np.float32))
    with pytest.raises(ValueError, match=r"\.mp4"):
        render.VideoWriter(tmp_path / "v.avi")


def test_side_by_side():
    left = np.full((4, 3, 3), 10, np.uint8)
    right = np.full((4, 5, 3), 200, np.uint8)
    both = render.side_by_side([left, right], gap_px=2, gap_rgb=(1, 2, 3))
    assert both.shape == (4, 10, 3)
    assert np.all(both[:, :3] == 10) and np.all(both[:, 5:] == 200)
    assert np.all(both[:, 3:5] == (1, 2, 3))
    with pytest.raises(ValueError, match="equal height"):
        render.side_by_side([left, np.zeros((5, 3, 3), np.uint8)])


def test_missing_backend_message_names_packages():
    msg = render.missing_backend_message(
        {"egl": "missing libraries; install libopengl0", "osmesa": "OSMesa not found"}
    )
    assert "apt-get install --no-install-recommends libegl1 libopengl0 libgl1-mesa-dri" in msg
    assert "apt-get install --no-install-recommends libosmesa6" in msg
    assert "egl: missing libraries; install libopengl0" in msg
    assert "osmesa: OSMesa not found" in msg


def test_auto_selection_falls_back_and_fails_clearly(monkeypatch):
    tried: list[str] = []

    def probe(name, timeout_s=0):
        tried.append(name)
        return None if name == "osmesa" else "EGL display unavailable"

    monkeypatch.setattr(render, "probe_gl_backend", probe)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    assert render._auto_select() == "osmesa"
    assert tried == ["egl", "osmesa"]

    monkeypatch.setattr(render, "probe_gl_backend", lambda name, timeout_s=0: f"{name} broken")
    with pytest.raises(render.GLBackendError, match="libosmesa6") as err:
        render._auto_select()
    assert "libegl1 libopengl0 libgl1-mesa-dri" in str(err.value)
    assert "egl: egl broken" in str(err.value)

    monkeypatch.setenv("PYOPENGL_PLATFORM", "glx")
    with pytest.raises(render.GLBackendError, match="PYOPENGL_PLATFORM='glx'"):
        render._auto_select()


def test_disabled_gl_is_an_error(monkeypatch):
    monkeypatch.setattr(render, "_selected_backend", None)
    monkeypatch.setenv("MUJOCO_GL", "off")
    with pytest.raises(render.GLBackendError, match="disabled"):
        render.select_gl_backend()
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(render.GLBackendError, match="'vulkan' is not a backend"):
        render.select_gl_backend()


def test_selection_works_after_mujoco_was_imported(backend):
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
        print(render.select_gl_backend(), float(frame.std()))
        """
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    name, std = proc.stdout.split()
    assert name in render.AUTO_BACKENDS and float(std) > 1.0
    assert "Traceback" not in proc.stderr


def test_sweep_plan_is_reachable_smooth_and_returns_home():
    from needlebot.commands.render import SweepParams, plan_sweep
    from needlebot.kinematics import Geometry

    g = Geometry()
    params = SweepParams()
    t, tips, q = plan_sweep(params, g)
    assert len(t) == len(tips) == len(q) == round(params.duration_s / params.ts_s) + 1
    assert np.allclose(g.forward(q), tips, atol=1e-9)
    assert np.all(np.abs(q) <= g.q_max + 1e-12)
    # No jump between branches of the inverse: joint steps stay far below a millimetre.
    assert np.abs(np.diff(q, axis=0)).max() < 0.5e-3
    assert np.allclose(tips[0], [0, 0, -g.h]) and np.allclose(tips[-1], [0, 0, -g.h], atol=1e-12)
    # It does sweep: the tip goes out to the full radius and up by the full lift.
    assert np.hypot(tips[:, 0], tips[:, 1]).max() == pytest.approx(params.radius_m, rel=1e-3)
    assert tips[:, 2].max() == pytest.approx(-g.h + params.lift_m, rel=1e-3)
    with pytest.raises(ValueError, match="duration_s"):
        SweepParams(duration_s=0.0)


def test_render_command_writes_mp4_and_png(backend, tmp_path, capsys):
    from needlebot.cli import main

    out = tmp_path / "demo.mp4"
    args = ["render", "--out", str(out), "--duration-s", "0.5", "--fps", "20"]
    assert main([*args, "--width", "160", "--height", "120", "--camera", "closeup"]) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and str(out.with_suffix(".png")) in printed
    assert "frames/s" in printed
    with imageio.v2.get_reader(out, format="FFMPEG") as reader:
        frames = [f for f in reader]
    assert len(frames) == 11  # frames at 0, 0.05, ..., 0.5 s
    png = imageio.v3.imread(out.with_suffix(".png"))
    assert png.shape == (120, 160, 3) and png.reshape(-1, 3).std(axis=0).max() > 5.0


def test_render_command_bad_input(backend, tmp_path, capsys):
    from needlebot.cli import main

    assert main(["render", "--out", str(tmp_path / "a.mp4"), "--camera", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown camera 'nope'" in err and "closeup" in err
    assert main(["render", "--out", str(tmp_path / "a.avi")]) == 2
    assert ".mp4" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["render", "--width", "641"])
    assert exit_info.value.code == 2
    assert not list(tmp_path.iterdir())
