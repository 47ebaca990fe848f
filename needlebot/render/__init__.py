"""Headless rendering: GL back end (:mod:`.gl`), frames (:mod:`.frames`), 2-D overlays
(:mod:`.overlay`), the strip plot (:mod:`.strip`), text cards (:mod:`.cards`), the experiment
video's composed frame (:mod:`.compose`), files and recording (:mod:`.video`).

>>> with FrameRenderer(model, RenderSettings()) as renderer, \\
...         VideoWriter("renders/run.mp4", VideoSettings(fps=30)) as video:
...     recorder = Recorder(renderer, video, fps=30)
...     for k in range(1000):
...         plant.step(...)
...         recorder.record(plant.data, plant.time_s, caption=lambda: f"t = {plant.time_s:.2f} s")
"""

from needlebot.render.cards import CardText, draw_card, layout_card, table_text, title_card
from needlebot.render.compose import (
    CASE_RGB,
    TARGET_RGB,
    TIP_RGB,
    TRAIL_RGB,
    CaseView,
    Layout,
    Panel,
    compose_frame,
    legend_entries,
    target_marker,
    tip_inset,
)
from needlebot.render.frames import (
    CaptionStyle,
    FrameRenderer,
    LookAt,
    Marker,
    RenderSettings,
    check_frame,
    draw_caption,
    project_points,
)
from needlebot.render.gl import (
    AUTO_BACKENDS,
    DEBIAN_PACKAGES,
    GLBackendError,
    install_hint,
    select_backend,
)
from needlebot.render.overlay import (
    LegendEntry,
    draw_legend,
    draw_marks,
    draw_polyline,
    draw_scale_bar,
    paste,
    side_by_side,
    stack,
)
from needlebot.render.strip import Series, nice_ticks, strip_plot
from needlebot.render.video import FrameSink, Recorder, VideoSettings, VideoWriter, write_png

__all__ = [
    "AUTO_BACKENDS",
    "CASE_RGB",
    "DEBIAN_PACKAGES",
    "TARGET_RGB",
    "TIP_RGB",
    "TRAIL_RGB",
    "CaptionStyle",
    "CardText",
    "CaseView",
    "FrameRenderer",
    "FrameSink",
    "GLBackendError",
    "Layout",
    "LegendEntry",
    "LookAt",
    "Marker",
    "Panel",
    "Recorder",
    "RenderSettings",
    "Series",
    "VideoSettings",
    "VideoWriter",
    "check_frame",
    "compose_frame",
    "draw_caption",
    "draw_card",
    "draw_legend",
    "draw_marks",
    "draw_polyline",
    "draw_scale_bar",
    "install_hint",
    "layout_card",
    "legend_entries",
    "nice_ticks",
    "paste",
    "project_points",
    "select_backend",
    "side_by_side",
    "stack",
    "strip_plot",
    "table_text",
    "target_marker",
    "tip_inset",
    "title_card",
    "write_png",
]
