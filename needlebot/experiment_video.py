"""The experiment's video: selected cases re-run with a renderer attached, side by side.

Runs are deterministic for a seed, so re-running a case with a recorder reproduces the logged
run exactly; rendering happens only at the video frame rate.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from needlebot.arx import PlantModel
from needlebot.config import to_dict
from needlebot.experiment import Case, ExperimentConfig, run_case
from needlebot.loop import LoopLog


def parse_video_case(text: str) -> tuple[str, float]:
    """``"label@delay_ms"`` -> (label, delay in ms)."""
    label, sep, delay = text.rpartition("@")
    if not sep or not label:
        raise ValueError(f"video case {text!r} must look like 'label@delay_ms', e.g. 'mpc@250'")
    try:
        return label, float(delay)
    except ValueError:
        raise ValueError(f"video case {text!r}: delay {delay!r} is not a number of ms") from None


def render_case(
    cfg: ExperimentConfig, case: Case, model: PlantModel | None, tuned: dict
) -> tuple[list[np.ndarray], dict, LoopLog]:
    """Frames (one per video frame) of a case, captioned with case, time and tip error; also the
    run's summary and log."""
    from needlebot.experiment import case_reference
    from needlebot.render import FrameRenderer, Marker, Recorder, RenderSettings

    ref, _, tip_target = case_reference(cfg, case.target_mm)
    targets = (
        cfg.geometry.forward(ref) if tip_target is None else np.tile(tip_target, (len(ref), 1))
    )
    frames: list[np.ndarray] = []
    settings = RenderSettings(
        width=cfg.video.width,
        height=cfg.video.height,
        camera=cfg.video.camera,
        shadows=cfg.video.shadows,
    )
    holder: dict = {}

    def observer(plant, k, t):
        if "rec" not in holder:
            holder["renderer"] = FrameRenderer(plant.model, settings)
            holder["rec"] = Recorder(holder["renderer"], frames, fps=cfg.video.fps)
        tip = plant.tip_m()
        err_mm = float(np.linalg.norm(tip - targets[min(k, len(targets) - 1)]) * 1e3)
        holder["rec"].record(
            plant.data,
            t,
            markers=(Marker(tuple(targets[min(k, len(targets) - 1)]), radius_m=0.0015),),
            caption=lambda: [
                f"{case.label}, TD = {case.delay_ms:g} ms",
                f"t = {t:5.2f} s",
                f"tip error = {err_mm:6.3f} mm",
            ],
        )

    try:
        summary, log = run_case(cfg, case, model, tuned, observer=observer)
    finally:
        if "renderer" in holder:
            holder["renderer"].close()
    summary["render_fps"] = holder["rec"].render_fps if "rec" in holder else float("nan")
    return frames, summary, log


def write_frames(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """Write ``frames`` as an MP4 at ``path`` and the middle frame as a PNG beside it."""
    from needlebot.render import VideoSettings, VideoWriter, write_png

    if not frames:
        raise ValueError(f"no frames to write to {path}")
    with VideoWriter(path, VideoSettings(fps=fps)) as writer:
        for frame in frames:
            writer.append(frame)
    write_png(path.with_suffix(".png"), frames[len(frames) // 2])
    return path


def _render_job(args) -> tuple[np.ndarray, float]:
    """Process-pool entry: render one case from plain data; (frames (F, H, W, 3), render fps)."""
    from needlebot.config import build

    cfg_dict, model_dict, tuned, case = args
    cfg = build(ExperimentConfig, cfg_dict)
    model = None if model_dict is None else PlantModel.from_dict(model_dict)
    frames, summary, _ = render_case(cfg, case, model, tuned)
    return np.asarray(frames), float(summary["render_fps"])


def write_video(
    cfg: ExperimentConfig, model: PlantModel | None, tuned: dict, log=print, jobs: int = 1
) -> Path:
    """Render the cases named in ``cfg.video.cases`` and write the MP4 (two cases side by side,
    otherwise one after the other) and a PNG of the middle frame. Returns the MP4 path."""
    from needlebot.render import side_by_side

    path = Path(cfg.video.path.format(name=cfg.name))
    target = None
    if cfg.reference.kind == "tip-steps":
        target = tuple(cfg.reference.targets_mm[0])
    video_cases = []
    for text in cfg.video.cases:
        label, delay = parse_video_case(text)
        if label not in {c.label for c in cfg.controllers}:
            raise ValueError(f"video case {text!r}: no controller labelled {label!r}")
        video_cases.append(Case(label, delay, target))
    log(
        "video: rendering "
        + ", ".join(f"{c.label} at TD = {c.delay_ms:g} ms" for c in video_cases)
        + (f" in {min(jobs, len(video_cases))} processes" if jobs > 1 else "")
        + " ..."
    )
    args = [
        (to_dict(cfg), None if model is None else model.to_dict(), tuned, c) for c in video_cases
    ]
    if jobs > 1 and len(video_cases) > 1:
        ctx = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=min(jobs, len(video_cases)), mp_context=ctx) as pool:
            outputs = list(pool.map(_render_job, args))
    else:
        outputs = [_render_job(a) for a in args]
    all_frames = []
    for case, (frames, fps) in zip(video_cases, outputs, strict=True):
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
