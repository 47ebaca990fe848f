"""2-D overlays: joins, inset, legend, marks, scale bar, strip plot, title card."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot import render
from needlebot.core.errors import UserError


def _grey(h: int = 120, w: int = 160, v: int = 90) -> np.ndarray:
    return np.full((h, w, 3), v, np.uint8)


def test_side_by_side_and_stack() -> None:
    left, right = np.full((4, 3, 3), 10, np.uint8), np.full((4, 5, 3), 200, np.uint8)
    both = render.side_by_side([left, right], gap_px=2, gap_rgb=(1, 2, 3))
    assert both.shape == (4, 10, 3) and np.all(both[:, 3:5] == (1, 2, 3))
    assert np.all(both[:, :3] == 10) and np.all(both[:, 5:] == 200)
    tall = render.stack([both, np.zeros((3, 10, 3), np.uint8)])
    assert tall.shape == (7, 10, 3) and np.all(tall[4:] == 0)
    with pytest.raises(UserError, match="equal height"):
        render.side_by_side([left, np.zeros((5, 3, 3), np.uint8)])
    with pytest.raises(UserError, match="uint8"):
        render.stack([left.astype(float)])


def test_paste_places_the_inset_with_a_border() -> None:
    out = render.paste(_grey(), np.zeros((20, 30, 3), np.uint8), (100, 80), border_px=2)
    assert np.all(out[80:100, 100:130] == 0) and np.all(out[78, 98:132] == 255)
    assert np.all(out[:70] == 90)
    with pytest.raises(UserError, match="does not fit"):
        render.paste(_grey(), np.zeros((20, 30, 3), np.uint8), (140, 80))


def test_legend_marks_and_polyline_change_only_their_area() -> None:
    base = _grey()
    entries = [
        render.LegendEntry("tip", (230, 13, 13)),
        render.LegendEntry("trail", (255, 210, 40), "line"),
    ]
    legend = render.draw_legend(base, entries, "bottom-left")
    changed = np.any(legend != base, axis=2)
    assert changed[60:, :80].sum() > 200 and not changed[:40].any()
    reds = (legend[..., 0] > 200) & (legend[..., 1] < 40)
    assert reds.sum() > 10
    marks = render.draw_marks(
        base, [(40.0, 30.0, 5, (0, 255, 0), "ring"), (np.nan, 1.0, 3, (0, 0, 0), "dot")]
    )
    assert marks[30, 35, 1] == 255 and marks[30, 40, 1] == 90  # a ring: hollow
    line = render.draw_polyline(
        base, np.array([[10, 10], [150, 10], [np.nan, 5], [150, 100]]), (255, 0, 0), fade=False
    )
    assert line[10, 80, 0] > 200 and np.all(line[60, 10] == 90)


def test_scale_bar_length_follows_the_image_scale() -> None:
    assert render.overlay.nice_length(7.3) == 5 and render.overlay.nice_length(0.34) == 0.2
    base = _grey()
    bar = render.draw_scale_bar(base, px_per_mm=10.0)  # at most 0.35 * 160 px = 5.6 mm -> 5 mm
    white = np.all(bar[-12:, :] > 240, axis=2)
    cols = np.nonzero(white.any(axis=0))[0]
    assert 48 <= cols.max() - cols.min() <= 54
    with pytest.raises(UserError, match="px_per_mm"):
        render.draw_scale_bar(base, 0.0)


def test_strip_plot_draws_each_series_in_its_colour() -> None:
    t = np.linspace(0, 5, 200)
    series = [
        render.Series("paper", t, np.abs(np.sin(t)), (0, 114, 178)),
        render.Series("delay-aware", t, 0.2 + 0 * t, (213, 94, 0)),
    ]
    img = render.strip_plot(series, 400, 120, (0.0, 10.0), "y_a error (mm)", t_now_s=5.0)
    assert img.shape == (120, 400, 3) and img.dtype == np.uint8
    blue = np.all(img == (0, 114, 178), axis=2)
    orange = np.all(img == (213, 94, 0), axis=2)
    assert blue.sum() > 100 and orange.sum() > 100
    # the data end at t = 5 s, the axis at 10 s: the right half of the plot area stays empty
    assert not blue[30:, 230:].any()
    with pytest.raises(UserError, match="increase"):
        render.strip_plot(series, 400, 120, (1.0, 1.0), "e")


def test_title_card_has_text() -> None:
    card = render.title_card(320, 240, "paper MPC vs delay-aware MPC", ["TD = 250 ms"])
    assert card.shape == (240, 320, 3)
    bright = np.all(card > 200, axis=2)
    assert bright.sum() > 200 and not bright[:40].any()


def test_strip_plot_ticks_are_round_and_a_flat_trace_gets_its_own_axis() -> None:
    assert render.nice_ticks(-9.79, 9.79, 4) == [-5.0, 0.0, 5.0]
    assert render.nice_ticks(-9.79, 9.79, 3) == [-5.0, 0.0, 5.0]  # never a lone 0
    assert render.nice_ticks(-6.9, 6.9, 2) == [-5.0, 0.0, 5.0]
    assert render.nice_ticks(0.0, 1.0, 4) == [0.0, 0.25, 0.5, 0.75, 1.0]
    t = np.linspace(0, 10, 500)
    big = render.Series("paper", t, 9.0 * np.sin(t), (0, 114, 178))
    small = render.Series("delay-aware", t, 0.05 * np.sin(t), (213, 94, 0))
    spans = {}
    for twin in (False, True):
        img = render.strip_plot([big, small], 600, 160, (0.0, 10.0), "y_a error (mm)", twin=twin)
        rows = np.nonzero(np.all(img[30:-30] == (213, 94, 0), axis=2).any(axis=1))[0]
        spans[twin] = rows.max() - rows.min()
    assert spans[False] <= 4 and spans[True] > 40  # flat on the shared axis, a sine on its own
    # every tick label inside the image: none cut at the left or right edge
    for img_ in (render.strip_plot([small], 300, 120, (0.0, 10.0), "e", y_min=-0.25, y_max=0.25),):
        assert (
            not (img_[:, :2] < 120).all(axis=2).any() and not (img_[:, -2:] < 120).all(axis=2).any()
        )
    # the x label sits alone on the bottom line, centred, clear of the tick labels above it
    img = render.strip_plot([big, small], 600, 160, (0.0, 10.0), "y_a error (mm)", twin=True)
    ink = np.nonzero((img[-13:] < 120).all(axis=2).any(axis=0))[0]
    assert ink.size and ink.min() > 250 and ink.max() < 350
