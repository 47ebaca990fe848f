"""The experiment video's frame, built from the primitives: per case a main view with a caption,
a legend and an inset close-up of the tip (target, recent trail, scale bar), the cases side by
side, and below them a strip plot of each case's error over time."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from needlebot.core.errors import UserError
from needlebot.render.frames import (
    CaptionStyle,
    FrameRenderer,
    LookAt,
    Marker,
    RenderSettings,
    draw_caption,
)
from needlebot.render.overlay import (
    RGB,
    LegendEntry,
    draw_legend,
    draw_marks,
    draw_polyline,
    draw_scale_bar,
    paste,
    side_by_side,
    stack,
)
from needlebot.render.strip import Series, strip_plot

if TYPE_CHECKING:  # pragma: no cover
    import mujoco

#: Colours of what the video marks (RGB 0-255); the tip's is the model's ``tip`` material.
TIP_RGB: RGB = (230, 13, 13)
TARGET_RGB: RGB = (26, 230, 51)
TRAIL_RGB: RGB = (255, 210, 40)
#: Strip-plot colours of the cases, in order (colour-blind safe).
CASE_RGB: tuple[RGB, ...] = (
    (0, 114, 178),
    (213, 94, 0),
    (0, 158, 115),
    (204, 121, 167),
    (86, 180, 233),
    (230, 159, 0),
)


def target_marker(target_m: np.ndarray, radius_m: float = 0.0015) -> Marker:
    """The target as a translucent green sphere (radius in m)."""
    x, y, z = (float(v) for v in target_m)
    r, g, b = (c / 255 for c in TARGET_RGB)
    return Marker((x, y, z), radius_m, (r, g, b, 0.6))


def legend_entries(trail_s: float) -> tuple[LegendEntry, ...]:
    """Legend of every mark in the video; ``trail_s`` is the trail's length (s)."""
    return (
        LegendEntry("needle tip", TIP_RGB),
        LegendEntry("target", TARGET_RGB),
        LegendEntry(f"tip trail, last {trail_s:g} s (inset)", TRAIL_RGB, "line"),
        LegendEntry("block a (upper)", (38, 107, 217)),
        LegendEntry("block b (lower)", (230, 115, 26)),
    )


def tip_inset(
    renderer: FrameRenderer,
    data: mujoco.MjData,
    tip_m: np.ndarray,
    target_m: np.ndarray,
    trail_m: np.ndarray,
    distance_m: float = 0.03,
    azimuth_deg: float = 90.0,
    elevation_deg: float = -40.0,
    fovy_deg: float = 45.0,
    centre_m: np.ndarray | None = None,
) -> np.ndarray:
    """A close-up of the tip from ``renderer`` (sized for the inset; best with
    ``show_sites=False``), centred on the target (or ``centre_m``): the target as a green ring,
    the tip as a red dot, its recent positions ``trail_m`` (K, 3) (m, oldest first) as a fading
    line, and a scale bar in mm (at the target's depth)."""
    target = np.asarray(target_m, float)
    centre = target if centre_m is None else np.asarray(centre_m, float)
    view = LookAt(
        (float(centre[0]), float(centre[1]), float(centre[2])),
        distance_m,
        azimuth_deg,
        elevation_deg,
        fovy_deg,
    )
    frame = renderer.render(data, view=view)
    if len(trail_m) >= 2:
        frame = draw_polyline(frame, renderer.project(np.asarray(trail_m, float)), TRAIL_RGB, 2)
    (tx, ty), (px, py) = renderer.project(np.vstack([target, np.asarray(tip_m, float)]))
    frame = draw_marks(frame, [(tx, ty, 7, TARGET_RGB, "ring"), (px, py, 4, TIP_RGB, "dot")])
    frame = draw_scale_bar(frame, renderer.px_per_m(target) * 1e-3)
    style = CaptionStyle(font_px=12, margin_px=4, padding_px=3)
    return draw_caption(frame, "tip close-up (2-D view)", style)


@dataclass(frozen=True)
class Panel:
    """One case's view at one instant.

    Attributes:
        label: the case's name (legend of the strip plot).
        main: (H, W, 3) uint8 frame of the whole robot.
        inset: (h, w, 3) uint8 close-up (smaller than ``main``), or None.
        caption: lines drawn at the main frame's top left.
        error_t_s: (N,) times of the error history so far (s).
        error_mm: (N,) the error plotted in the strip (mm).
    """

    label: str
    main: np.ndarray
    inset: np.ndarray | None = None
    caption: Sequence[str] = ()
    error_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    error_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class Layout:
    """How :func:`compose_frame` arranges panels.

    Attributes:
        t_range_s: time axis of the strip plot (s).
        strip_height_px: height of the strip plot (px; 0: no strip).
        error_label: y label of the strip plot.
        error_max_mm: top of its y axis (mm); None follows the data.
        error_min_mm: bottom of its y axis (mm); None: 0, or the data's minimum if negative.
        trail_s: trail length named in the legend (s).
        legend: draw the marker legend on the first panel.
        gap_px: space between panels (px).
        twin: draw series too small for the strip's axis against a right axis of their own.
    """

    t_range_s: tuple[float, float] = (0.0, 10.0)
    strip_height_px: int = 150
    error_label: str = "y_a error (mm)"
    error_max_mm: float | None = None
    error_min_mm: float | None = None
    trail_s: float = 1.0
    legend: bool = True
    gap_px: int = 4
    twin: bool = False


def compose_frame(panels: Sequence[Panel], t_now_s: float, layout: Layout = Layout()) -> np.ndarray:
    """One video frame: the panels side by side, each main view with its caption and inset
    (bottom right), the legend on the first one, and the strip plot of every panel's error
    below. The result has even width and height."""
    if not panels:
        raise UserError("compose_frame needs at least one panel")
    views = []
    for i, p in enumerate(panels):
        frame = p.main
        if p.inset is not None:
            h, w = p.inset.shape[:2]
            frame = paste(frame, p.inset, (frame.shape[1] - w - 6, frame.shape[0] - h - 6))
        if p.caption:
            frame = draw_caption(frame, p.caption)
        if layout.legend and i == 0:
            frame = draw_legend(frame, legend_entries(layout.trail_s), "bottom-left")
        views.append(frame)
    row = side_by_side(views, gap_px=layout.gap_px)
    parts = [row]
    if layout.strip_height_px:
        series = [
            Series(p.label, p.error_t_s, p.error_mm, CASE_RGB[i % len(CASE_RGB)])
            for i, p in enumerate(panels)
        ]
        parts.append(
            strip_plot(
                series,
                row.shape[1],
                layout.strip_height_px,
                layout.t_range_s,
                layout.error_label,
                t_now_s=t_now_s,
                y_max=layout.error_max_mm,
                y_min=layout.error_min_mm,
                twin=layout.twin,
            )
        )
    out = stack(parts)
    return np.ascontiguousarray(out[: out.shape[0] // 2 * 2, : out.shape[1] // 2 * 2])


class CaseView:
    """What one case needs for its panels: a main renderer, an inset renderer, the tip's trail
    and the error history. Call :meth:`observe` at every control instant and :meth:`panel` when
    a video frame is due; a context manager that closes both renderers.

    Args:
        model: the plant's MuJoCo model.
        main: settings of the main view (default: ``RenderSettings()``).
        inset: settings of the tip inset (default: 3/8 of the main view's size, sites hidden).
        trail_s: length of the tip trail (s); ts_s: control period (s), to size the trail.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        main: RenderSettings | None = None,
        inset: RenderSettings | None = None,
        trail_s: float = 1.0,
        ts_s: float = 0.01,
    ) -> None:
        main = RenderSettings() if main is None else main
        if inset is None:
            w, h = max(2, main.width * 3 // 16 * 2), max(2, main.height * 3 // 16 * 2)
            inset = RenderSettings(width=w, height=h, show_sites=False)
        self.trail_s = trail_s
        self.main = FrameRenderer(model, main)
        try:
            self.inset = FrameRenderer(model, inset)
        except BaseException:
            self.main.close()
            raise
        self._trail: deque[np.ndarray] = deque(maxlen=max(2, int(round(trail_s / ts_s))))
        self._t: list[float] = []
        self._err: list[float] = []

    def observe(self, t_s: float, tip_m: np.ndarray, error_mm: float) -> None:
        """Record the tip (3,) (m) and the plotted error (mm) at control instant ``t_s`` (s)."""
        self._trail.append(np.asarray(tip_m, float).copy())
        self._t.append(float(t_s))
        self._err.append(float(error_mm))

    def panel(
        self,
        label: str,
        data: mujoco.MjData,
        tip_m: np.ndarray,
        target_m: np.ndarray,
        caption: Sequence[str],
        inset_fovy_deg: float = 45.0,
        inset_distance_m: float = 0.03,
        inset_centre_m: np.ndarray | None = None,
    ) -> Panel:
        """The case's :class:`Panel` now: main view with the target, tip inset (its camera
        ``inset_distance_m`` from ``inset_centre_m``, default the target, with a field of view
        of ``inset_fovy_deg``), history."""
        main = self.main.render(data, markers=(target_marker(np.asarray(target_m, float)),))
        trail = np.array(self._trail)
        inset = tip_inset(
            self.inset,
            data,
            tip_m,
            target_m,
            trail,
            distance_m=inset_distance_m,
            fovy_deg=inset_fovy_deg,
            centre_m=inset_centre_m,
        )
        return Panel(label, main, inset, tuple(caption), np.array(self._t), np.array(self._err))

    def close(self) -> None:
        """Close both renderers."""
        self.main.close()
        self.inset.close()

    def __enter__(self) -> CaseView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
