"""``needlebot render``: a scripted sweep of the workspace, rendered headless to MP4 and PNG.

The needle tip follows a spiral of reachable targets (out from home and back, rising towards the
blocks while it goes out). The targets are turned into joint coordinates by ``Geometry.inverse``
and fed to the plant by the open-loop controller through the closed loop's ``run_loop`` (no
feedback: the plant's own dynamics show). Each frame shows the whole robot with the target, an
inset close-up of the tip with its recent trail and a scale bar, a legend, and a strip plot of
the tip's distance from the target.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from needlebot.core.errors import UserError

if TYPE_CHECKING:
    import numpy as np

    from needlebot.kinematics import Geometry

#: Default length of the sweep (s) and its control period (s).
DEFAULT_DURATION_S = 6.0
TS_S = 0.01
#: Longest sweep (s): its frames and log are held in memory.
MAX_SWEEP_S = 600.0
#: Largest frame side (px): a frame is width x height x 3 bytes, and GL render buffers are
#: limited (commonly to 8192 or 16384 px).
MAX_SIDE_PX = 4096
#: RenderSettings' and VideoSettings' defaults, repeated here so that the parser imports nothing
#: heavy (a test checks that they agree).
DEFAULT_WIDTH_PX = 640
DEFAULT_HEIGHT_PX = 480
DEFAULT_CAMERA = ""
DEFAULT_FPS = 30.0
#: Highest frame rate accepted (frames per simulated second).
MAX_FPS = 240.0
#: Length of the tip's trail in the inset (s).
TRAIL_S = 1.0


@dataclass(frozen=True)
class SweepPath:
    """The scripted tip path's shape (SI); its timing is the loop's (``LoopParams``).

    Over ``s = t / duration`` in [0, 1]: radius ``radius_m * sin(pi s)``, azimuth
    ``2 pi turns s``, height ``-h + lift_m * sin(pi s)**2``. It starts and ends at home (tip at
    (0, 0, -h), needle vertical). The defaults stay inside the default geometry's travel with the
    inverse kinematics' preferred (block a first) solution all along, so the joint path is smooth.

    Attributes:
        turns: number of turns of the spiral.
        radius_m: largest horizontal distance of the tip from the axis (m).
        lift_m: largest rise of the tip above its home height (m).
    """

    turns: float = 2.0
    radius_m: float = 0.018
    lift_m: float = 0.005


def sweep_targets(path: SweepPath, t_s: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Tip targets (N, 3) (m) at times ``t_s`` (N,) (s) running from 0 to the sweep's end."""
    import numpy as np

    s = np.asarray(t_s, float) / float(t_s[-1])
    radius = path.radius_m * np.sin(np.pi * s)
    azimuth = 2.0 * np.pi * path.turns * s
    z = -geometry.h + path.lift_m * np.sin(np.pi * s) ** 2
    return np.column_stack([radius * np.cos(azimuth), radius * np.sin(azimuth), z])


def plan_sweep(
    path: SweepPath, geometry: Geometry, duration_s: float, ts_s: float = TS_S
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time (N,) (s), tip targets (N, 3) (m) and joint coordinates (N, 4) (m) of the sweep, one
    row per control period.

    Raises:
        UserError: a non-positive duration or period.
        UnreachableError: a target of the path is out of reach (the message names the limit).
    """
    import numpy as np

    for name, value in (("duration_s", duration_s), ("ts_s", ts_s)):
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"{name} must be a positive number of seconds, got {value!r}")
    t = np.arange(int(round(duration_s / ts_s)) + 1) * ts_s
    tips = sweep_targets(path, t, geometry)
    return t, tips, np.array([geometry.inverse(tip) for tip in tips])


def _even_positive(text: str) -> int:
    value = int(text)
    if value <= 0 or value % 2 or value > MAX_SIDE_PX:
        raise argparse.ArgumentTypeError(
            f"must be an even number of pixels in 2..{MAX_SIDE_PX}, got {value}"
        )
    return value


def _bounded(limit: float, unit: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        value = float(text)
        if not math.isfinite(value) or not 0 < value <= limit:
            raise argparse.ArgumentTypeError(f"must be in (0, {limit:g}] {unit}, got {text}")
        return value

    return parse


def renders(args: argparse.Namespace) -> bool:
    """The render command always renders."""
    return True


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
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
        help="PNG of the middle frame (default: the MP4 path with .png)",
    )
    p.add_argument(
        "--duration-s",
        type=_bounded(MAX_SWEEP_S, "s"),
        default=DEFAULT_DURATION_S,
        help="length of the sweep in s (default: %(default)s)",
    )
    p.add_argument(
        "--fps",
        type=_bounded(MAX_FPS, "frames/s"),
        default=DEFAULT_FPS,
        help="video frames per second (default: %(default)s)",
    )
    p.add_argument(
        "--width",
        type=_even_positive,
        default=DEFAULT_WIDTH_PX,
        help="main view width in px, even (default: %(default)s)",
    )
    p.add_argument(
        "--height",
        type=_even_positive,
        default=DEFAULT_HEIGHT_PX,
        help="main view height in px, even (default: %(default)s)",
    )
    p.add_argument(
        "--camera",
        default=DEFAULT_CAMERA,
        help="camera of the model to render from; 'free' for the free camera "
        "(default: the model's first camera)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the plant's sensor noise")
    p.set_defaults(func=run)
    return p


def _caption(t_s: float, tip_m: np.ndarray, target_m: np.ndarray) -> list[str]:
    import numpy as np

    err_mm = float(np.linalg.norm(tip_m - target_m)) * 1e3
    tip_mm = ", ".join(f"{v * 1e3:+7.2f}" for v in tip_m)
    return [
        f"needlebot sweep (open loop)   t = {t_s:5.2f} s",
        f"tip    ({tip_mm}) mm",
        f"error  {err_mm:6.3f} mm to target",
    ]


def _even(value: int) -> int:
    return max(2, value // 2 * 2)


def run(args: argparse.Namespace) -> int:
    from needlebot.core.outputs import check_output_file

    out = check_output_file(args.out, "--out", (".mp4",))
    png = Path(args.png) if args.png is not None else out.with_suffix(".png")
    check_output_file(png, "--png", (".png",))

    import numpy as np

    from needlebot.controllers.base import ControlContext
    from needlebot.controllers.registry import create
    from needlebot.kinematics import Geometry
    from needlebot.loop import LoopParams, run_loop
    from needlebot.plant import Plant
    from needlebot.render import (
        CaseView,
        Layout,
        Recorder,
        RenderSettings,
        VideoSettings,
        VideoWriter,
        compose_frame,
        write_png,
    )

    geometry = Geometry()
    t, tips, q_plan = plan_sweep(SweepPath(), geometry, args.duration_s)
    loop = LoopParams(ts_s=TS_S, duration_s=float(t[-1]), seed=args.seed)
    plant = Plant(geometry=geometry, seed=args.seed)
    u_min, u_max = plant.u_limits_rad()
    context = ControlContext(
        ts_s=TS_S, geometry=geometry, m_per_rad=plant.m_per_rad, u_min_rad=u_min, u_max_rad=u_max
    )
    controller = create("open-loop", context)
    settings = RenderSettings(width=args.width, height=args.height, camera=args.camera)
    layout = Layout(
        t_range_s=(0.0, float(t[-1])),
        strip_height_px=max(60, _even(args.height // 4)),
        error_label="tip error (mm)",
        trail_s=TRAIL_S,
    )
    video = VideoSettings(fps=args.fps)
    middle: list[np.ndarray] = []
    wall0 = time.perf_counter()
    with (
        CaseView(plant.model, settings, trail_s=TRAIL_S, ts_s=TS_S) as view,
        VideoWriter(out, video) as writer,
    ):
        recorder = Recorder(None, writer, fps=video.fps)

        def observer(plant: Plant, k: int, t_s: float) -> None:
            tip = plant.tip_m()
            view.observe(t_s, tip, float(np.linalg.norm(tip - tips[k])) * 1e3)

            def frame() -> np.ndarray:
                caption = _caption(t_s, tip, tips[k])
                panel = view.panel("open loop", plant.data, tip, tips[k], caption)
                composed = compose_frame([panel], t_s, layout)
                if not middle and t_s >= t[-1] / 2 - 1e-9:
                    middle.append(composed)
                return composed

            recorder.record(plant.data, t_s, make_frame=frame)

        log = run_loop(plant, controller, q_plan, loop, observer=observer)
        if recorder.last_frame is not None:
            write_png(png, middle[0] if middle else recorder.last_frame)
    wall = time.perf_counter() - wall0
    size = recorder.last_frame.shape if recorder.last_frame is not None else (0, 0)
    print(
        f"wrote {out} ({recorder.frames_written} frames, {video.fps:g} fps, "
        f"{size[1]}x{size[0]} px, camera {view.main.camera_name!r}, MUJOCO_GL={view.main.backend})"
    )
    print(f"wrote {png} (frame at t = {t[-1] / 2:.2f} s)")
    print(
        f"render: {recorder.render_fps:.1f} composed frames/s ({recorder.frames_rendered} frames "
        f"in {recorder.render_wall_s:.2f} s); whole run {wall:.2f} s wall for {t[-1]:g} s "
        f"simulated; largest tip lag behind the open-loop target "
        f"{np.linalg.norm(log.tip_m - tips, axis=1).max() * 1e3:.2f} mm"
    )
    return 0
