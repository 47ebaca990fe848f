"""Headless rendering: GL back end (:mod:`.gl`), frames (:mod:`.frames`), 2-D overlays
(:mod:`.overlay`), the experiment video's composed frame (:mod:`.compose`), files and recording
(:mod:`.video`).

>>> with FrameRenderer(model, RenderSettings()) as renderer, \\
...         VideoWriter("renders/run.mp4", VideoSettings(fps=30)) as video:
...     recorder = Recorder(renderer, video, fps=30)
...     for k in range(1000):
...         plant.step(...)
...         recorder.record(plant.data, plant.time_s, caption=lambda: f"t = {plant.time_s:.2f} s")
"""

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
    Series,
    draw_legend,
    draw_marks,
    draw_polyline,
    draw_scale_bar,
    paste,
    side_by_side,
    stack,
    strip_plot,
    title_card,
)
from needlebot.render.video import FrameSink, Recorder, VideoSettings, VideoWriter, write_png

__all__ = [
    "AUTO_BACKENDS",
    "CASE_RGB",
    "DEBIAN_PACKAGES",
    "TARGET_RGB",
    "TIP_RGB",
    "TRAIL_RGB",
    "CaptionStyle",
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
    "draw_legend",
    "draw_marks",
    "draw_polyline",
    "draw_scale_bar",
    "install_hint",
    "legend_entries",
    "paste",
    "project_points",
    "select_backend",
    "side_by_side",
    "stack",
    "strip_plot",
    "target_marker",
    "tip_inset",
    "title_card",
    "write_png",
]
