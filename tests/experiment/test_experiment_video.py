"""The experiment video: each case's frames show the whole robot (both blocks' pivots projected
into the camera's frame) and the tip close-up; the composed frame puts the cases side by side
with the inset and the strip plot; bad views are refused."""

import textwrap

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.experiment.assemble import case_setup
from needlebot.experiment.closeup import INSET_FOVY_DEG
from needlebot.experiment.spec import VideoSpec, load_experiment
from needlebot.experiment.video import (
    SITES,
    compose_frames,
    inset_scale,
    render_case,
    video_cases,
)
from needlebot.experiment.videocards import case_caption, title_texts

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
    setups = [case_setup(small_cfg, c, None, {}) for c in video_cases(small_cfg)]
    shown = [render_case(s, small_cfg.video, inset_span_m=0.01)[0] for s in setups]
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
    texts = " ".join(t.text for t in title_texts(small_cfg, setups))
    assert "pid-paper" in texts and "open-loop" in texts and "4 motors" in texts
    assert "0.1 s lead-in" in texts and "biopsy needle positioner" in texts
    # one close-up scale: the same scale bar in both panels and in every frame
    scales = np.concatenate([c.inset_px_per_mm for c in shown])
    assert np.all(np.isfinite(scales)) and np.allclose(scales, scales[0], rtol=1e-6)
    for c in shown:
        assert c.captions[0][1] == "0.1 s lead-in at rest, no delay model"  # PID, open loop


@pytest.mark.parametrize("span_mm", [0.1, 1.0, 10.0, 25.0, 80.0])
def test_close_up_scale_keeps_any_tip_within_the_span_in_view(span_mm):
    distance, fovy = inset_scale(span_mm * 1e-3)
    assert INSET_FOVY_DEG[0] <= fovy <= INSET_FOVY_DEG[1] and distance >= 0.03
    # a tip span_mm off the target, seen from the camera, stays inside the view's half-height
    half = np.degrees(np.arctan(span_mm * 1e-3 / (distance - span_mm * 1e-3)))
    assert half < 0.5 * fovy
    # the scale grows with the span (a bigger error, a wider view), never shrinks
    assert inset_scale(2 * span_mm * 1e-3)[1] >= fovy


def test_caption_names_the_link_delay_of_a_reach(small_cfg):
    """``reach --delay-ms 250`` puts the delay in the loop's link and runs the case at 0 ms:
    the caption takes the delay from the link."""
    import dataclasses

    from needlebot.link import preset

    link = preset("constant")
    link = dataclasses.replace(link, uplink=dataclasses.replace(link.uplink, delay_ms=250.0))
    cfg = dataclasses.replace(small_cfg, loop=dataclasses.replace(small_cfg.loop, link=link))
    setup = case_setup(cfg, video_cases(cfg)[0], None, {})
    assert setup.case.delay_ms == 0.0
    assert case_caption(setup)[0] == "pid-paper, TD = 250 ms"
    jittery = dataclasses.replace(
        cfg, loop=dataclasses.replace(cfg.loop, link=preset("jittery-250"))
    )
    setup = case_setup(jittery, video_cases(jittery)[0], None, {})
    assert case_caption(setup)[0] == "pid-paper, TD = 250 ± 50 ms, 1 % loss"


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
