"""The experiment's video: the cases that ``[video]`` names re-run with renderers attached, side
by side, with a title card, captions, the tip close-up and a strip plot of each case's y_a error.

Runs are deterministic for a seed, so re-running a case with renderers reproduces the logged run
exactly. Each case renders in a worker of the one process pool (one set of renderers per case,
frames only at the video's rate); the parent composes the frames and writes the MP4.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core.errors import UserError
from needlebot.experiment.assemble import (
    CaseSetup,
    case_reference,
    case_setup,
    make_plant,
    run_setup,
)
from needlebot.experiment.closeup import inset_scale, tip_span_m, video_span_m
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import (
    Case,
    ExperimentConfig,
    VideoSpec,
    first_target,
    parse_video_case,
)
from needlebot.identification.arx import PlantModel
from needlebot.jobs.pool import pool_map
from needlebot.loop import LoopLog

#: The view name of the tip close-up inset in ``[video].views``.
TIP_VIEW = "tip"
#: Sites whose pixel positions each frame records (both blocks' pivots and the needle tip).
SITES = ("pivot_a", "pivot_b", "tip")
#: How long the title card and the end card are shown (s), and the tip trail in the close-up (s).
TITLE_S = 6.0
END_S = 5.0
TRAIL_S = 1.0
#: The title and end cards' PNGs, beside the MP4 (``renders/paper_table1_title.png``, ...).
CARD_SUFFIXES = ("_title.png", "_end.png")
#: x264 speed preset of the experiment video (encoding runs beside the composing).
PRESET = "veryfast"


@dataclass(frozen=True)
class CaseFrames:
    """One case's rendered video frames and the history its strip plot needs.

    Attributes:
        label: the case as captioned (``"label, TD = 250 ms"``).
        frame_t_s: (F,) time of each frame (s, 0 = end of the lead-in).
        mains: F (H, W, 3) uint8 camera views (several cameras one above the other).
        insets: F (h, w, 3) uint8 tip close-ups, or None without the ``tip`` view.
        captions: F caption line tuples (case, TD, t, tip error).
        sites_px: (F, len(SITES), 2) pixel positions of :data:`SITES` in the first camera view.
        tip_inset_px: (F, 2) pixel position of the tip in the close-up (NaN without it).
        inset_px_per_mm: (F,) the close-up's scale at the target (px/mm; NaN without it).
        t_s: (N,) control instants (s); ya_error_mm: (N,) reference minus block a's y (mm).
        lead_in_s: the case's lead-in before t = 0 (s), not part of the frames.
        render_fps: frames rendered per second of wall time.
    """

    label: str
    frame_t_s: np.ndarray
    mains: list[np.ndarray]
    insets: list[np.ndarray] | None
    captions: list[tuple[str, ...]]
    sites_px: np.ndarray
    tip_inset_px: np.ndarray
    inset_px_per_mm: np.ndarray
    t_s: np.ndarray
    ya_error_mm: np.ndarray
    lead_in_s: float
    render_fps: float


def _targets(setup: CaseSetup) -> tuple[np.ndarray, np.ndarray]:
    """(block reference (N, 4) m, tip target (N, 3) m) of a case, one row per control instant."""
    ref, _, tip_target = case_reference(setup, setup.case.target_mm)
    targets = (
        setup.geometry.forward(ref) if tip_target is None else np.tile(tip_target, (len(ref), 1))
    )
    return ref, targets


def render_case(
    setup: CaseSetup, video: VideoSpec, inset_span_m: float | None = None
) -> tuple[CaseFrames, CaseResult, LoopLog]:
    """Run one case with renderers attached and render its frames at ``video.fps``; also the
    run's result and log. The tip close-up shows ``inset_span_m`` (m) around the target in
    every frame (default: the case's largest tip error, :func:`tip_span_m`)."""
    from needlebot.experiment.videocards import case_caption
    from needlebot.render import CaseView, FrameRenderer, RenderSettings, stack

    views = video.shown_views
    cameras = [v for v in views if v != TIP_VIEW]
    with_tip = TIP_VIEW in views
    ref, targets = _targets(setup)
    n_frames = int(np.floor(setup.loop.duration_s * video.fps + 1e-9)) + 1
    frame_t = np.arange(n_frames) / video.fps
    head = case_caption(setup)
    label = head[0]
    span = tip_span_m(setup) if inset_span_m is None else inset_span_m
    distance, fovy = inset_scale(span)
    out: dict[str, list[Any]] = {
        k: [] for k in ("main", "inset", "caption", "sites", "tip", "scale")
    }
    t_hist: list[float] = []
    err_hist: list[float] = []
    state: dict[str, Any] = {"next": 0, "render_s": 0.0, "rendered": 0}

    def settings(camera: str) -> RenderSettings:
        return RenderSettings(
            width=video.width, height=video.height, camera=camera, shadows=video.shadows
        )

    def observer(plant: Any, k: int, t_s: float) -> None:
        if "view" not in state:
            state["view"] = CaseView(
                plant.model, settings(cameras[0]), trail_s=TRAIL_S, ts_s=setup.loop.ts_s
            )
            state["extra"] = [FrameRenderer(plant.model, settings(c)) for c in cameras[1:]]
            model = plant.model
            state["site_ids"] = [model.site(name).id for name in SITES]
        view = state["view"]
        i = min(k, len(targets) - 1)
        tip = plant.tip_m()
        err_ya_mm = (ref[i, 1] - plant.blocks_m()[1]) * 1e3
        view.observe(t_s, tip, err_ya_mm)
        t_hist.append(t_s)
        err_hist.append(err_ya_mm)
        if state["next"] >= n_frames or t_s < frame_t[state["next"]] - 1e-9:
            return
        t0 = time.perf_counter()
        target = targets[i]
        tip_mm = float(np.linalg.norm(tip - target) * 1e3)
        caption = (*head, f"t = {t_s:5.2f} s", f"tip error (3-D) = {tip_mm:6.3f} mm")
        if with_tip:
            panel = view.panel(label, plant.data, tip, target, caption, fovy, distance)
            main, inset = panel.main, panel.inset
            out["tip"].append(view.inset.project(tip[None])[0])
            out["scale"].append(view.inset.px_per_m(target) * 1e-3)
        else:
            from needlebot.render import target_marker

            main = view.main.render(plant.data, markers=(target_marker(target),))
            inset = None
            out["tip"].append(np.full(2, np.nan))
            out["scale"].append(np.nan)
        out["sites"].append(view.main.project(plant.data.site_xpos[state["site_ids"]]))
        if state["extra"]:
            from needlebot.render import target_marker

            marks = (target_marker(target),)
            main = stack([main, *(r.render(plant.data, markers=marks) for r in state["extra"])])
        state["render_s"] += time.perf_counter() - t0
        state["rendered"] += 1
        # a frame per due frame time (repeated when control instants are sparser than frames)
        while state["next"] < n_frames and t_s >= frame_t[state["next"]] - 1e-9:
            out["main"].append(main)
            out["inset"].append(inset)
            out["caption"].append(caption)
            state["next"] += 1
        for extra in ("sites", "tip", "scale"):
            while len(out[extra]) < len(out["main"]):
                out[extra].append(out[extra][-1])

    try:
        result, log = run_setup(setup, observer=observer)
    finally:
        if "view" in state:
            state["view"].close()
            for r in state["extra"]:
                r.close()
    out["t"], out["err"] = t_hist, err_hist
    frames = _case_frames(label, frame_t, out, with_tip, setup, state)
    return frames, result, log


def _case_frames(
    label: str,
    frame_t: np.ndarray,
    out: dict[str, list[Any]],
    with_tip: bool,
    setup: CaseSetup,
    state: dict[str, Any],
) -> CaseFrames:
    """:class:`CaseFrames` from what :func:`render_case`'s observer recorded."""
    n = len(out["main"])
    if n == 0:
        raise UserError(f"video: case {label} produced no frames")
    return CaseFrames(
        label=label,
        frame_t_s=frame_t[:n],
        mains=out["main"],
        insets=out["inset"] if with_tip else None,
        captions=out["caption"],
        sites_px=np.asarray(out["sites"]),
        tip_inset_px=np.asarray(out["tip"]),
        inset_px_per_mm=np.asarray(out["scale"], float),
        t_s=np.asarray(out["t"]),
        ya_error_mm=np.asarray(out["err"]),
        lead_in_s=setup.loop_params().lead_in_s,
        render_fps=state["rendered"] / max(state["render_s"], 1e-9),
    )


def _render_job(args: tuple[CaseSetup, VideoSpec, float]) -> CaseFrames:
    """Process-pool entry: :func:`render_case`'s frames."""
    if multiprocessing.parent_process() is not None:
        # one rasteriser thread per worker (Mesa's llvmpipe reads this when the worker makes
        # its first GL context): the pool runs a worker per core already, and llvmpipe's own
        # threads wait on each other when they share the cores
        os.environ.setdefault("LP_NUM_THREADS", "1")
    return render_case(*args)[0]


def compose_frames(
    shown: list[CaseFrames], duration_s: float, fps: float
) -> tuple[Callable[[int], np.ndarray], int]:
    """(frame i -> composed (H, W, 3) uint8 frame, number of frames) of the cases side by
    side, with the legend and the strip plot of every case's y_a error up to frame i."""
    from needlebot.render import Layout, Panel, compose_frame

    n = min(len(c.mains) for c in shown)
    layout = Layout(
        t_range_s=(0.0, duration_s),
        strip_height_px=max(100, shown[0].mains[0].shape[0] // 3 // 2 * 2),
        error_label="y_a error (mm)",
        trail_s=TRAIL_S,
        twin=True,
    )
    top = 1.08 * max(float(np.abs(c.ya_error_mm).max(initial=0.0)) for c in shown) or 1.0
    layout = replace(layout, error_min_mm=-top, error_max_mm=top)  # fixed axis: no jumps
    ends = [np.searchsorted(c.t_s, c.frame_t_s[:n] + 1e-9, side="right") for c in shown]

    def frame(i: int) -> np.ndarray:
        panels = [
            Panel(
                c.label,
                c.mains[i],
                None if c.insets is None else c.insets[i],
                c.captions[i],
                c.t_s[: e[i]],
                c.ya_error_mm[: e[i]],
            )
            for c, e in zip(shown, ends, strict=True)
        ]
        return compose_frame(panels, float(shown[0].frame_t_s[i]), layout)

    return frame, n


def write_frames(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """Write ``frames`` as an MP4 at ``path`` and the middle frame as a PNG beside it (the
    renderer writes both atomically)."""
    from needlebot.render import VideoSettings, VideoWriter, write_png

    if not frames:
        raise UserError(f"no frames to write to {path}")
    path = Path(path)
    with VideoWriter(path, VideoSettings(fps=fps)) as writer:  # atomic: appears when closed
        for frame in frames:
            writer.append(frame)
    write_png(path.with_suffix(".png"), frames[len(frames) // 2])
    return path


def render_setup(
    setup: CaseSetup, video: VideoSpec
) -> tuple[list[np.ndarray], float, CaseResult, LoopLog]:
    """Composed frames of one case (its panel, legend and strip plot; no title card), the render
    rate (frames/s), the run's result and its log."""
    frames_of, result, log = render_case(setup, video)  # the inset's scale: the run's largest error
    frame, n = compose_frames([frames_of], setup.loop.duration_s, video.fps)
    return [frame(i) for i in range(n)], frames_of.render_fps, result, log


def video_path(cfg: ExperimentConfig) -> Path:
    """Where the experiment's MP4 goes."""
    return Path(cfg.video.path.format(name=cfg.name))


def video_cases(cfg: ExperimentConfig) -> list[Case]:
    """The cases the video shows (errors name an unknown label or a view that is neither a
    camera of the model nor ``tip``)."""
    out = []
    labels = {c.label for c in cfg.controllers}
    for text in cfg.video.cases:
        label, delay = parse_video_case(text)
        if label not in labels:
            raise UserError(f"video.cases: {text!r} names no controller labelled {label!r}")
        out.append(Case(label, delay, first_target(cfg)))
    if out:
        model = make_plant(cfg).model
        cameras = [model.camera(i).name for i in range(model.ncam)]
        for v in cfg.video.shown_views:
            if v != TIP_VIEW and v not in cameras:
                raise UserError(
                    f"video.views: {v!r} is neither 'tip' nor a camera of the model ({cameras})"
                )
    return out


def write_video(
    cfg: ExperimentConfig,
    model: PlantModel | None,
    tuned: dict,
    log: Callable[[str], None] = print,
    jobs: int = 1,
    results: list[CaseResult] | None = None,
) -> Path:
    """Render the cases named in ``cfg.video.cases`` (each in a worker), write the MP4 (a title
    card, the cases side by side, an end card of the run's Table 1 from ``results`` when given),
    a PNG of the middle frame and of each card beside it. Returns the MP4 path."""
    from needlebot.experiment.videocards import end_texts, title_texts
    from needlebot.render import VideoSettings, VideoWriter, draw_card, write_png

    path = video_path(cfg)
    cases_shown = video_cases(cfg)
    setups = [case_setup(cfg, c, model, tuned) for c in cases_shown]
    log(
        "video: rendering "
        + ", ".join(f"{c.label} at TD = {c.delay_ms:g} ms" for c in cases_shown)
        + (f" in {min(jobs, len(cases_shown))} processes" if jobs > 1 else "")
        + " ..."
    )
    t0 = time.perf_counter()
    span = video_span_m(setups, results, jobs)  # one close-up scale for every panel
    args = [(s, cfg.video, span) for s in setups]
    shown: list[CaseFrames] = pool_map(_render_job, args, n_workers=jobs)
    t_render = time.perf_counter()
    for c in shown:
        log(f"  {c.label}: {len(c.mains)} frames, {c.render_fps:.1f} rendered frames/s")
    frame, n = compose_frames(shown, cfg.loop.duration_s, cfg.video.fps)
    first = frame(0)
    h, w = first.shape[:2]
    cards = [(draw_card(w, h, title_texts(cfg, setups)), TITLE_S)]
    ending = end_texts(cfg, results or [], [c.label for c in cases_shown])
    if ending is not None:
        cards.append((draw_card(w, h, ending), END_S))
    settings = VideoSettings(fps=cfg.video.fps, preset=PRESET)
    with VideoWriter(path, settings) as writer:  # atomic: appears when closed
        for _ in range(int(round(TITLE_S * cfg.video.fps))):
            writer.append(cards[0][0])
        middle = first
        for i in range(n):
            composed = first if i == 0 else frame(i)
            if i == n // 2:
                middle = composed
            writer.append(composed)
        for card, seconds in cards[1:]:
            for _ in range(int(round(seconds * cfg.video.fps))):
                writer.append(card)
    write_png(path.with_suffix(".png"), middle)
    for (card, _), suffix in zip(cards, CARD_SUFFIXES, strict=False):
        write_png(path.with_name(path.stem + suffix), card)
    log(
        f"video: wrote {path} ({writer.frame_count} frames: {TITLE_S:g} s title card, "
        f"{n} of the run"
        + (f", {END_S:g} s end card" if len(cards) > 1 else "")
        + f") and its PNGs; {t_render - t0:.1f} s running and "
        f"rendering the cases, {time.perf_counter() - t_render:.1f} s composing and encoding"
    )
    return path
