"""Frames to files: H.264 MP4 (:class:`VideoWriter`), PNG (:func:`write_png`), both written
through :func:`needlebot.core.atomic.atomic_path`; and :class:`Recorder`, which a loop calls every
control instant and which renders only when a video frame is due."""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from needlebot.core.atomic import atomic_path
from needlebot.core.errors import UserError
from needlebot.render.frames import FrameRenderer, Marker, check_frame

if TYPE_CHECKING:  # pragma: no cover
    import mujoco


@dataclass(frozen=True)
class VideoSettings:
    """H.264/yuv420p encoding: frame rate (frames/s), x264 CRF (0-51) and speed preset."""

    fps: float = 30.0
    crf: int = 23
    preset: str = "medium"

    def __post_init__(self) -> None:
        if not math.isfinite(self.fps) or self.fps <= 0:
            raise UserError(f"VideoSettings.fps must be positive, got {self.fps!r}")
        if not 0 <= self.crf <= 51:
            raise UserError(f"VideoSettings.crf must be within 0..51, got {self.crf!r}")


class VideoWriter:
    """An MP4 file written frame by frame; a context manager.

    The file appears at ``path`` only when the writer closes without an error, so an interrupted
    run leaves no truncated video. Frames must all have the first one's even size.
    """

    def __init__(
        self, path: str | os.PathLike[str], settings: VideoSettings = VideoSettings()
    ) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise UserError(f"video path must end in .mp4, got {str(self.path)!r}")
        self.settings = settings
        self._stack = contextlib.ExitStack()
        self._gen: Any = None
        self._size: tuple[int, int] = (0, 0)
        self.frame_count = 0

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame."""
        check_frame(frame)
        height, width = frame.shape[:2]
        if self._gen is None:
            if width % 2 or height % 2:
                raise UserError(f"H.264/yuv420p needs even frame sizes, got {width}x{height} px")
            self._open(width, height)
        elif (width, height) != self._size:
            raise UserError(
                f"frame size {width}x{height} px differs from the video's "
                f"{self._size[0]}x{self._size[1]} px"
            )
        self._gen.send(np.ascontiguousarray(frame))
        self.frame_count += 1

    def _open(self, width: int, height: int) -> None:
        import imageio_ffmpeg

        tmp = self._stack.enter_context(atomic_path(self.path))
        gen = imageio_ffmpeg.write_frames(
            str(tmp),
            (width, height),
            fps=self.settings.fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=None,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=[
                "-crf",
                str(self.settings.crf),
                "-preset",
                self.settings.preset,
                "-movflags",
                "+faststart",
            ],
        )
        gen.send(None)  # start ffmpeg
        self._gen, self._size = gen, (width, height)

    def close(self) -> None:
        """Finish the file and move it into place; a video without frames is an error."""
        if self._gen is None:
            raise UserError(f"no frames were written to {self.path}")
        gen, self._gen = self._gen, None
        gen.close()
        self._stack.close()

    def abort(self) -> None:
        """Stop writing and remove the unfinished file."""
        gen, self._gen = self._gen, None
        try:
            if gen is not None:
                gen.close()
        finally:
            self._stack.__exit__(RuntimeError, RuntimeError("aborted"), None)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_png(path: str | os.PathLike[str], frame: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 frame as a PNG file (atomically); returns the path."""
    from PIL import Image

    check_frame(frame)
    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(frame).save(tmp, format="PNG")
    return path


class FrameSink(Protocol):
    """Anything frames can be appended to: a :class:`VideoWriter`, or a plain list."""

    def append(self, frame: np.ndarray) -> None: ...


#: Tolerance (in frame periods) when deciding whether a frame is due, against float round-off.
_FRAME_SLACK = 1e-6


class Recorder:
    """Samples a simulation at a video frame rate: call :meth:`record` every control instant.

    Frame ``k`` shows the simulation at the first call with ``time_s >= start_time_s + k / fps``;
    when calls are sparser than frames, the frame is repeated so the video keeps real time.

    Attributes:
        frames_rendered: frames rendered (each costs a GL render).
        frames_written: frames appended to the sink (repeats included).
        render_wall_s: wall time spent rendering and captioning (s).
        last_frame: the most recent frame, or None.
    """

    def __init__(
        self,
        renderer: FrameRenderer | None,
        sink: FrameSink,
        fps: float = VideoSettings.fps,
        start_time_s: float = 0.0,
    ) -> None:
        if not math.isfinite(fps) or fps <= 0:
            raise UserError(f"fps must be positive, got {fps!r}")
        self.renderer = renderer
        self.sink = sink
        self.fps = float(fps)
        self.start_time_s = float(start_time_s)
        self.frames_rendered = 0
        self.frames_written = 0
        self.render_wall_s = 0.0
        self.last_frame: np.ndarray | None = None

    def due(self, time_s: float) -> int:
        """How many frames a call at ``time_s`` (s) would append."""
        slots = math.floor((time_s - self.start_time_s) * self.fps + _FRAME_SLACK) + 1
        return max(0, slots - self.frames_written)

    def record(
        self,
        data: mujoco.MjData | None,
        time_s: float,
        caption: str | Sequence[str] | Callable[[], str | Sequence[str]] | None = None,
        markers: Iterable[Marker] = (),
        make_frame: Callable[[], np.ndarray] | None = None,
    ) -> int:
        """Render a frame if one is due at ``time_s`` (s); returns the frames appended.

        The frame is ``make_frame()`` if given (e.g. a composed frame), else the renderer's
        frame of ``data`` with ``caption`` (a callable is evaluated only when a frame is due).
        """
        n = self.due(time_s)
        if n == 0:
            return 0
        start = time.perf_counter()
        if make_frame is not None:
            frame = make_frame()
        elif self.renderer is not None:
            text = caption() if callable(caption) else caption
            frame = self.renderer.render(data, caption=text, markers=markers)
        else:
            raise UserError("Recorder.record needs make_frame when it has no FrameRenderer")
        self.render_wall_s += time.perf_counter() - start
        self.frames_rendered += 1
        for _ in range(n):
            self.sink.append(frame)
        self.frames_written += n
        self.last_frame = frame
        return n

    @property
    def render_fps(self) -> float:
        """Frames rendered per wall second spent rendering (nan before the first frame)."""
        if self.frames_rendered == 0 or self.render_wall_s <= 0:
            return float("nan")
        return self.frames_rendered / self.render_wall_s
