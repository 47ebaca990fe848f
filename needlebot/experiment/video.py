"""The experiment's video: selected cases re-run with a renderer attached, side by side.

Runs are deterministic for a seed, so re-running a case with a recorder reproduces the logged
run exactly; rendering happens only at the video frame rate. The render jobs run in the
runner's process pool.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.arx import PlantModel
from needlebot.errors import UserError
from needlebot.experiment.assemble import CaseSetup, case_reference, case_setup, run_setup
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, ExperimentConfig, first_target, parse_video_case
from needlebot.loop import LoopLog
from needlebot.pool import pool_map


def render_setup(
    setup: CaseSetup, video: Any
) -> tuple[list[np.ndarray], float, CaseResult, LoopLog]:
    """Frames (one per video frame) of a case, captioned with case, time and tip error; also
    the render rate (frames/s), the run's result and its log. ``video``: a ``VideoSpec``."""
    from needlebot.render import FrameRenderer, Marker, Recorder, RenderSettings

    case = setup.case
    ref, _, tip_target = case_reference(setup, case.target_mm)
    targets = (
        setup.geometry.forward(ref) if tip_target is None else np.tile(tip_target, (len(ref), 1))
    )
    frames: list[np.ndarray] = []
    settings = RenderSettings(
        width=video.width, height=video.height, camera=video.camera, shadows=video.shadows
    )
    holder: dict = {}

    def observer(plant: Any, k: int, t: float) -> None:
        if "rec" not in holder:
            holder["renderer"] = FrameRenderer(plant.model, settings)
            holder["rec"] = Recorder(holder["renderer"], frames, fps=video.fps)
        tip = plant.tip_m()
        target = targets[min(k, len(targets) - 1)]
        err_mm = float(np.linalg.norm(tip - target) * 1e3)
        holder["rec"].record(
            plant.data,
            t,
            markers=(Marker(tuple(target), radius_m=0.0015),),
            caption=lambda: [
                f"{case.label}, TD = {case.delay_ms:g} ms",
                f"t = {t:5.2f} s",
                f"tip error = {err_mm:6.3f} mm",
            ],
        )

    try:
        result, log = run_setup(setup, observer=observer)
    finally:
        if "renderer" in holder:
            holder["renderer"].close()
    fps = holder["rec"].render_fps if "rec" in holder else float("nan")
    return frames, fps, result, log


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


def _render_job(args: tuple[CaseSetup, Any]) -> tuple[np.ndarray, float]:
    """Process-pool entry: render one case; (frames (F, H, W, 3), render fps)."""
    frames, fps, _, _ = render_setup(*args)
    return np.asarray(frames), float(fps)


def video_path(cfg: ExperimentConfig) -> Path:
    """Where the experiment's MP4 goes."""
    return Path(cfg.video.path.format(name=cfg.name))


def video_cases(cfg: ExperimentConfig) -> list[Case]:
    """The cases the video shows (errors name an unknown label)."""
    out = []
    labels = {c.label for c in cfg.controllers}
    for text in cfg.video.cases:
        label, delay = parse_video_case(text)
        if label not in labels:
            raise UserError(f"video.cases: {text!r} names no controller labelled {label!r}")
        out.append(Case(label, delay, first_target(cfg)))
    return out


def write_video(
    cfg: ExperimentConfig,
    model: PlantModel | None,
    tuned: dict,
    log: Callable[[str], None] = print,
    jobs: int = 1,
) -> Path:
    """Render the cases named in ``cfg.video.cases`` and write the MP4 (two cases side by side,
    otherwise one after the other) and a PNG of the middle frame. Returns the MP4 path."""
    from needlebot.render import side_by_side

    path = video_path(cfg)
    shown = video_cases(cfg)
    log(
        "video: rendering "
        + ", ".join(f"{c.label} at TD = {c.delay_ms:g} ms" for c in shown)
        + (f" in {min(jobs, len(shown))} processes" if jobs > 1 else "")
        + " ..."
    )
    args = [(case_setup(cfg, c, model, tuned), cfg.video) for c in shown]
    outputs = pool_map(_render_job, args, n_workers=jobs)
    all_frames = []
    for case, (frames, fps) in zip(shown, outputs, strict=True):
        log(f"  {case.label}: {len(frames)} frames, {fps:.1f} rendered frames/s")
        all_frames.append(list(frames))
    if len(all_frames) == 2:
        n = min(len(f) for f in all_frames)
        composed = [side_by_side([all_frames[0][i], all_frames[1][i]]) for i in range(n)]
    else:
        composed = [frame for frames in all_frames for frame in frames]
    write_frames(path, composed, cfg.video.fps)
    log(f"video: wrote {path} ({len(composed)} frames) and {path.with_suffix('.png')}")
    return path
