"""The experiment video: each case's frames show the whole robot (both blocks' pivots projected
into the camera's frame) and the tip close-up; the composed frame puts the cases side by side
with the inset and the strip plot; bad views are refused."""

import textwrap

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.experiment.assemble import case_setup
from needlebot.experiment.spec import VideoSpec, load_experiment
from needlebot.experiment.video import (
    SITES,
    compose_frames,
    inset_view,
    render_case,
    title_lines,
    video_cases,
)

SMALL = textwrap.dedent(
    """
    name = "small"
    seed = 1
    delays_ms = [0]

    [loop]
    duration_s = 0.3
    lead_in_s = 0.1

    [[controllers]]
    label = "pid-paper"

    [[controllers]]
    label = "open-loop"

    [video]
    cases = ["pid-paper@0", "open-loop@0"]
    views = ["robot", "tip"]
    width = 320
    height = 240
    fps = 10
    """
)


@pytest.fixture()
def small_cfg(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return load_experiment(path)


@pytest.mark.gl
def test_frames_show_both_blocks_and_the_tip_inset(small_cfg, gl_backend):
    shown = [
        render_case(case_setup(small_cfg, c, None, {}), small_cfg.video)[0]
        for c in video_cases(small_cfg)
    ]
    w, h = small_cfg.video.width, small_cfg.video.height
    for c in shown:
        assert len(c.mains) == 4 and np.allclose(c.frame_t_s, [0.0, 0.1, 0.2, 0.3])
        assert c.mains[0].shape == (h, w, 3) and c.lead_in_s == pytest.approx(0.1)
        px = c.sites_px  # (F, sites, 2) in the robot camera's frame
        for name in ("pivot_a", "pivot_b", "tip"):
            xy = px[:, SITES.index(name)]
            assert np.all((xy[:, 0] > 0) & (xy[:, 0] < w) & (xy[:, 1] > 0) & (xy[:, 1] < h)), name
        ih, iw = c.insets[0].shape[:2]
        assert iw < w and ih < h
        tip = c.tip_inset_px
        assert np.all((tip[:, 0] > 0) & (tip[:, 0] < iw) & (tip[:, 1] > 0) & (tip[:, 1] < ih))
    frame, n = compose_frames(shown, small_cfg.loop.duration_s, small_cfg.video.fps)
    assert n == 4
    composed = frame(2)
    assert composed.shape[1] >= 2 * w and composed.shape[0] > h  # side by side, strip below
    # the second case's inset sits inside its panel, at the bottom right (6 px margin)
    inset = shown[1].insets[2]
    ih, iw = inset.shape[:2]
    right = composed[:h, -w:]
    assert np.array_equal(right[h - ih - 6 : h - 6, w - iw - 6 : w - 6], inset)
    title, lines = title_lines(small_cfg, shown)
    assert "pid-paper" in title and "open-loop" in title
    assert any("lead-in of 0.1 s" in line for line in lines)


@pytest.mark.parametrize("err_mm", [0.0, 1.0, 10.0, 25.0, 80.0])
def test_close_up_keeps_tip_and_target_in_view(err_mm):
    target = np.array([0.0, 0.0, -0.05])
    for direction in np.eye(3):  # sideways, and along the close-up's line of sight too
        tip = target + direction * err_mm * 1e-3
        centre, distance, fovy = inset_view(tip, target)
        assert np.allclose(centre, 0.5 * (tip + target)) and 45.0 <= fovy <= 120.0
        # angle of either point from the line of sight, seen from anywhere at that distance
        half = np.degrees(np.arctan(0.5 * err_mm * 1e-3 / (distance - 0.5 * err_mm * 1e-3)))
        assert half < 0.5 * fovy


def test_views_are_checked(small_cfg):
    with pytest.raises(UserError, match="video.views"):
        VideoSpec(views=("tip",))
    with pytest.raises(UserError, match="video.views"):
        VideoSpec(views=("robot", "robot"))
    assert VideoSpec().shown_views == ("robot", "tip")
    import dataclasses

    bad = dataclasses.replace(
        small_cfg, video=dataclasses.replace(small_cfg.video, views=("nope", "tip"))
    )
    with pytest.raises(UserError, match="'nope' is neither 'tip' nor a camera"):
        video_cases(bad)
