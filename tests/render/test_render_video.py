"""VideoWriter, write_png and Recorder."""

from __future__ import annotations

import imageio
import mujoco
import numpy as np
import pytest

from needlebot import render
from needlebot.core.errors import UserError


@pytest.mark.gl
def test_video_roundtrip_frame_count_and_png(backend, scene, tmp_path) -> None:
    model, data = scene
    path = tmp_path / "sub" / "run.mp4"
    n_steps, ts_s, fps = 100, 0.01, 30.0  # 1 s of a 100 Hz loop -> frames at 0, 1/30, ... 0.99 s
    settings = render.RenderSettings(width=160, height=120, camera="iso")
    with (
        render.FrameRenderer(model, settings) as r,
        render.VideoWriter(path, render.VideoSettings(fps)) as video,
    ):
        rec = render.Recorder(r, video, fps=fps)
        for k in range(n_steps):
            data.qpos[0] = 0.05 * k
            mujoco.mj_forward(model, data)
            rec.record(data, k * ts_s, caption=lambda k=k: f"t = {k * ts_s:.2f} s")
        last = rec.last_frame
        assert not path.exists()  # appears only when complete
    assert rec.frames_rendered == rec.frames_written == 30
    assert [p.name for p in path.parent.iterdir()] == ["run.mp4"]
    with imageio.v2.get_reader(path, format="FFMPEG") as reader:
        meta = reader.get_meta_data()
        frames = [f for f in reader]
    assert len(frames) == 30 and frames[0].shape == (120, 160, 3)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(fps)
    assert np.abs(frames[-1].astype(float) - last).mean() < 6.0
    png = render.write_png(tmp_path / "frame.png", last)
    assert np.array_equal(imageio.v3.imread(png), last)


def test_recorder_samples_at_fps_and_repeats_for_slow_loops() -> None:
    made: list[int] = []

    def frame() -> np.ndarray:
        made.append(1)
        return np.zeros((2, 2, 3), np.uint8)

    sink: list[np.ndarray] = []
    rec = render.Recorder(None, sink, fps=30.0)
    for k in range(300):  # 3 s at 100 Hz
        rec.record(None, k * 0.01, make_frame=frame)
    assert len(sink) == rec.frames_rendered == 90 == len(made)
    slow = render.Recorder(None, [], fps=30.0)
    for k in range(11):  # 10 Hz loop up to 1 s: each call covers 3 frame periods
        slow.record(None, k * 0.1, make_frame=frame)
    assert slow.frames_rendered == 11 and slow.frames_written == 31 and slow.due(1.0) == 0
    with pytest.raises(UserError, match="make_frame"):
        render.Recorder(None, [], fps=30.0).record(None, 0.0)


def test_video_writer_rejects_bad_frames(tmp_path) -> None:
    with pytest.raises(UserError, match="even frame sizes"):
        with render.VideoWriter(tmp_path / "odd.mp4") as video:
            video.append(np.zeros((11, 16, 3), np.uint8))
    assert not list(tmp_path.iterdir())
    with pytest.raises(UserError, match="differs"):
        with render.VideoWriter(tmp_path / "mixed.mp4") as video:
            video.append(np.zeros((16, 16, 3), np.uint8))
            video.append(np.zeros((16, 18, 3), np.uint8))
    assert not list(tmp_path.iterdir())  # nothing, not even a temporary file, left behind
    with pytest.raises(UserError, match="uint8"):
        render.VideoWriter(tmp_path / "f.mp4").append(np.zeros((16, 16, 3), np.float32))
    with pytest.raises(UserError, match=r"\.mp4"):
        render.VideoWriter(tmp_path / "v.avi")
