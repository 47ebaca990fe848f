"""The composed experiment frame: a short clip of the robot with the new primitives."""

from __future__ import annotations

import imageio
import numpy as np
import pytest

from needlebot import render
from needlebot.core.errors import UserError

pytestmark = pytest.mark.gl


def test_clip_shows_both_blocks_and_the_tip_inset(backend, plant, tmp_path) -> None:
    """Two cases side by side; the camera projection puts both blocks and the tip in view and
    the inset's tip and target in the inset."""
    main_s = render.RenderSettings(width=320, height=240)
    inset_s = render.RenderSettings(width=120, height=90, show_sites=False)
    target = plant.tip_m() + np.array([0.001, 0.0, 0.0])
    layout = render.Layout(t_range_s=(0.0, 0.2), strip_height_px=80)
    path = tmp_path / "clip.mp4"
    trail: list[np.ndarray] = []
    errors: list[float] = []
    with (
        render.FrameRenderer(plant.model, main_s) as main,
        render.FrameRenderer(plant.model, inset_s) as inset,
        render.VideoWriter(path, render.VideoSettings(fps=20)) as video,
    ):
        for k in range(5):
            plant.set_command(plant.motor_angles_rad() + 0.2)
            plant.step(50)
            tip = plant.tip_m()
            trail.append(tip)
            errors.append(float(np.linalg.norm(tip - target)) * 1e3)
            t = np.arange(k + 1) * 0.05
            panels = [
                render.Panel(
                    label=name,
                    main=main.render(plant.data, markers=(render.target_marker(target),)),
                    inset=render.tip_inset(inset, plant.data, tip, target, np.array(trail)),
                    caption=[name, f"t = {t[-1]:.2f} s"],
                    error_t_s=t,
                    error_mm=np.array(errors) * scale,
                )
                for name, scale in (("a", 1.0), ("b", 0.5))
            ]
            frame = render.compose_frame(panels, float(t[-1]), layout)
            video.append(frame)
            blocks = main.project(
                np.array([plant.data.site(s).xpos for s in ("pivot_a", "pivot_b")])
            )
            tip_px = main.project(tip[None])
            marks = inset.project(np.vstack([target, tip]))
            for px in (blocks, tip_px):
                assert np.all((px >= 0) & (px < [320, 240]))
            assert np.all((marks >= 0) & (marks < [120, 90]))
            # the inset is centred on the target
            assert np.allclose(marks[0], [60, 45], atol=1.0)
    assert frame.shape == (240 + 80, 2 * 320 + layout.gap_px, 3)
    with imageio.v2.get_reader(path, format="FFMPEG") as reader:
        assert reader.count_frames() == 5
    # every panel carries an inset: bottom-right corner of each panel differs from a plain render
    with render.FrameRenderer(plant.model, main_s) as main:
        plain = main.render(plant.data, markers=(render.target_marker(target),))
    corner = frame[240 - 96 : 240 - 6, 320 - 126 : 320 - 6].astype(int)
    assert np.abs(corner - plain[240 - 96 : 240 - 6, 320 - 126 : 320 - 6]).mean() > 10


def test_compose_needs_panels() -> None:
    with pytest.raises(UserError, match="at least one panel"):
        render.compose_frame([], 0.0)


def test_case_view_keeps_history_and_makes_panels(backend, plant) -> None:
    target = plant.tip_m()
    with render.CaseView(plant.model, render.RenderSettings(width=160, height=120)) as view:
        assert view.inset.settings.width == 60 and not view.inset.settings.show_sites
        for k in range(3):
            plant.step(10)
            view.observe(0.01 * k, plant.tip_m(), 0.1 * k)
        panel = view.panel("case", plant.data, plant.tip_m(), target, ["case"])
    assert panel.main.shape == (120, 160, 3) and panel.inset.shape == (44, 60, 3)
    assert list(panel.error_mm) == [0.0, 0.1, 0.2] and list(panel.error_t_s) == [0.0, 0.01, 0.02]
