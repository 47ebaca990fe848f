"""``needlebot render``: a scripted sweep of the workspace, rendered headless to MP4 and PNG.

The needle tip follows a spiral of reachable targets (out from home and back, rising towards the
blocks while it goes out); each control period the targets are turned into joint coordinates by
``Geometry.inverse`` and into motor angles ``beta = q / m_per_rad``, which the motor drivers'
position servos follow (open loop: no controller, the plant's own dynamics show).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from needlebot.kinematics import Geometry
from needlebot.render import (
    FrameRenderer,
    GLBackendError,
    Marker,
    Recorder,
    RenderSettings,
    VideoSettings,
    VideoWriter,
    write_png,
)


@dataclass(frozen=True)
class SweepParams:
    """The scripted tip path (SI).

    The path over ``s = t / duration_s`` in [0, 1]: radius ``radius_m * sin(pi s)``, azimuth
    ``2 pi turns s``, height ``-h + lift_m * sin(pi s)**2``. It starts and ends at home (tip at
    (0, 0, -h), needle vertical). The defaults stay inside the default geometry's travel with the
    inverse kinematics' preferred (block a first) solution all along, so the joint path is smooth.

    Attributes:
        duration_s: length of the sweep (s).
        ts_s: control period at which the motor commands are updated (s).
        turns: number of turns of the spiral.
        radius_m: largest horizontal distance of the tip from the axis (m).
        lift_m: largest rise of the tip above its home height (m).
        png_time_s: time of the frame saved as PNG (s); negative: half the duration.
    """

    duration_s: float = 6.0
    ts_s: float = 0.01
    turns: float = 2.0
    radius_m: float = 0.018
    lift_m: float = 0.005
    png_time_s: float = -1.0

    def __post_init__(self) -> None:
        for name in ("duration_s", "ts_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        if self.png_time_s > self.duration_s:
            raise ValueError(
                f"png_time_s = {self.png_time_s} s is after the end of the sweep "
                f"({self.duration_s} s)"
            )


def sweep_targets(params: SweepParams, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """Time (N,) (s) and tip targets (N, 3) (m) of the sweep, one per control period."""
    n = int(round(params.duration_s / params.ts_s)) + 1
    t = np.arange(n) * params.ts_s
    s = t / params.duration_s
    radius = params.radius_m * np.sin(np.pi * s)
    azimuth = 2.0 * np.pi * params.turns * s
    z = -geometry.h + params.lift_m * np.sin(np.pi * s) ** 2
    return t, np.column_stack([radius * np.cos(azimuth), radius * np.sin(azimuth), z])


def plan_sweep(
    params: SweepParams, geometry: Geometry
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time (N,) (s), tip targets (N, 3) (m) and joint coordinates (N, 4) (m) of the sweep.

    Raises:
        UnreachableError: a target of the path is out of reach (the message names the limit).
    """
    t, tips = sweep_targets(params, geometry)
    q = np.array([geometry.inverse(tip) for tip in tips])
    return t, tips, q


def _even_positive(text: str) -> int:
    value = int(text)
    if value <= 0 or value % 2:
        raise argparse.ArgumentTypeError(f"must be a positive even number of pixels, got {value}")
    return value


def _positive(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    defaults_r, defaults_v, defaults_s = RenderSettings(), VideoSettings(), SweepParams()
    p = sub.add_parser(
        "render",
        help="render a scripted sweep of the workspace to MP4 and PNG (headless)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("renders/demo.mp4"),
        help="MP4 file to write (default: %(default)s)",
    )
    p.add_argument(
        "--png",
        type=Path,
        default=None,
        help="PNG frame to write (default: the MP4 path with .png)",
    )
    p.add_argument(
        "--duration-s",
        type=_positive,
        default=defaults_s.duration_s,
        help="length of the sweep in s (default: %(default)s)",
    )
    p.add_argument(
        "--fps",
        type=_positive,
        default=defaults_v.fps,
        help="video frames per second (default: %(default)s)",
    )
    p.add_argument(
        "--width",
        type=_even_positive,
        default=defaults_r.width,
        help="frame width in px, even (default: %(default)s)",
    )
    p.add_argument(
        "--height",
        type=_even_positive,
        default=defaults_r.height,
        help="frame height in px, even (default: %(default)s)",
    )
    p.add_argument(
        "--camera",
        default=defaults_r.camera,
        help="camera of the model to render from; 'free' for the free camera "
        "(default: the model's first camera)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the plant's sensor noise")
    p.set_defaults(func=run)
    return p


def _caption(t_s: float, tip_m: np.ndarray, target_m: np.ndarray) -> list[str]:
    err_mm = float(np.linalg.norm(tip_m - target_m)) * 1e3
    tip_mm = ", ".join(f"{v * 1e3:+7.2f}" for v in tip_m)
    return [
        f"needlebot sweep   t = {t_s:5.2f} s",
        f"tip    ({tip_mm}) mm",
        f"error  {err_mm:6.3f} mm to target",
    ]


def run(args: argparse.Namespace) -> int:
    from needlebot.plant import Plant

    out = Path(args.out)
    if out.suffix.lower() != ".mp4":
        raise ValueError(f"--out must be an .mp4 file, got {str(out)!r}")
    png = Path(args.png) if args.png is not None else out.with_suffix(".png")
    sweep = SweepParams(duration_s=args.duration_s)
    geometry = Geometry()
    t, tips, q_plan = plan_sweep(sweep, geometry)
    png_time = sweep.duration_s / 2 if sweep.png_time_s < 0 else sweep.png_time_s

    plant = Plant(geometry=geometry, seed=args.seed)
    n_sub = int(round(sweep.ts_s / plant.timestep_s))
    if n_sub < 1 or not math.isclose(n_sub * plant.timestep_s, sweep.ts_s, rel_tol=1e-9):
        raise ValueError(
            f"control period {sweep.ts_s} s is not a whole number of physics steps "
            f"({plant.timestep_s} s)"
        )
    settings = RenderSettings(width=args.width, height=args.height, camera=args.camera)
    video = VideoSettings(fps=args.fps)
    plant.reset(q_plan[0])
    worst_err = 0.0
    png_written = False
    wall0 = time.perf_counter()
    try:
        with FrameRenderer(plant.model, settings) as renderer, VideoWriter(out, video) as writer:
            recorder = Recorder(renderer, writer, fps=video.fps)
            for k in range(len(t)):
                plant.set_command(q_plan[k] / plant.m_per_rad)
                if k:
                    plant.step(n_sub)
                tip = plant.tip_m()
                worst_err = max(worst_err, float(np.linalg.norm(tip - tips[k])))
                recorder.record(
                    plant.data,
                    plant.time_s,
                    caption=lambda: _caption(plant.time_s, tip, tips[k]),  # noqa: B023
                    markers=[Marker(tuple(tips[k]))],
                )
                if (
                    not png_written
                    and plant.time_s >= png_time - 1e-9
                    and recorder.last_frame is not None
                ):
                    write_png(png, recorder.last_frame)
                    png_written = True
            if not png_written and recorder.last_frame is not None:
                write_png(png, recorder.last_frame)
    except GLBackendError as exc:
        print(f"needlebot render: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - wall0
    print(
        f"wrote {out} ({recorder.frames_written} frames, {video.fps:g} fps, "
        f"{settings.width}x{settings.height} px, camera {_camera_label(plant.model, renderer)}, "
        f"MUJOCO_GL={renderer.backend})"
    )
    print(f"wrote {png} (frame at t = {png_time:.2f} s)")
    print(
        f"render: {recorder.render_fps:.1f} frames/s ({recorder.frames_rendered} frames in "
        f"{recorder.render_wall_s:.2f} s); whole run {wall:.2f} s wall for {sweep.duration_s:g} s "
        f"simulated; largest tip lag behind the open-loop target {worst_err * 1e3:.2f} mm"
    )
    return 0


def _camera_label(model, renderer: FrameRenderer) -> str:  # noqa: ANN001 - mujoco.MjModel
    import mujoco

    if renderer.camera_id < 0:
        return "'free'"
    return repr(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, renderer.camera_id))
