"""Headless rendering (SPEC §7): GL backend selection, frames, captions, MP4/PNG output.

There is no display on the build machines, so MuJoCo renders off-screen through EGL or OSMesa
(software llvmpipe, or the GPU where there is one). The pieces, each usable on its own:

- :func:`select_gl_backend` picks the backend (``MUJOCO_GL``) and makes MuJoCo use it, even when
  :mod:`mujoco` was imported before;
- :class:`FrameRenderer` turns an ``MjData`` into an (H, W, 3) uint8 frame, optionally with a
  caption (:func:`draw_caption`) and marker spheres; :func:`side_by_side` puts frames in a row;
- :class:`VideoWriter` writes H.264/yuv420p MP4 files, :func:`write_png` single frames;
- :class:`Recorder` is what a closed loop calls every control step: it renders only at the video
  frame rate, so the rendering cost is bounded by ``fps`` frames per simulated second.

>>> with FrameRenderer(model, RenderSettings(camera="iso")) as renderer, \\
...         VideoWriter("renders/run.mp4", VideoSettings(fps=30)) as video:
...     recorder = Recorder(renderer, video, fps=30)
...     for k in range(1000):
...         plant.step(...)
...         recorder.record(plant.data, plant.time_s, caption=lambda: f"t = {plant.time_s:.2f} s")
"""

from __future__ import annotations

import ctypes.util
import functools
import glob
import importlib
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import mujoco

#: Backends tried, in this order, when the user has not set ``MUJOCO_GL``.
AUTO_BACKENDS: tuple[str, ...] = ("egl", "osmesa")

#: The minimal Debian packages per headless backend (SPEC §7, tested on a bare Debian 12).
DEBIAN_PACKAGES: dict[str, tuple[str, ...]] = {
    "egl": ("libegl1", "libopengl0", "libgl1-mesa-dri"),
    "osmesa": ("libosmesa6",),
}

#: Shared libraries each backend loads, with the Debian package that ships them; used to say
#: which package is missing. ``None`` as library name marks Mesa's software DRI driver, which is a
#: file in a ``dri/`` folder rather than a library on the loader's path.
_BACKEND_LIBRARIES: dict[str, tuple[tuple[str | None, str, str], ...]] = {
    "egl": (
        ("EGL", "libEGL.so.1", "libegl1"),
        ("OpenGL", "libOpenGL.so.0", "libopengl0"),
        (None, "swrast_dri.so (Mesa's software driver)", "libgl1-mesa-dri"),
    ),
    "osmesa": (("OSMesa", "libOSMesa.so", "libosmesa6"),),
}
_DRI_GLOBS = (
    "/usr/lib/*/dri/swrast_dri.so",
    "/usr/lib/dri/swrast_dri.so",
    "/usr/lib64/dri/swrast_dri.so",
)

#: Values of ``MUJOCO_GL`` with which MuJoCo disables OpenGL altogether.
_DISABLED_VALUES = ("disable", "disabled", "off", "false", "0")

#: Values of ``MUJOCO_GL`` that MuJoCo accepts on Linux (others make ``import mujoco`` fail).
_VALID_USER_VALUES = ("egl", "osmesa", "glfw", "glx", "enable", "enabled", "on", "true", "1")

#: Seconds a backend probe (a child Python process) may take before it counts as failed.
PROBE_TIMEOUT_S = 120.0

#: The probe: create a context the way ``mujoco.Renderer`` does and render one tiny frame.
_PROBE_SCRIPT = """
import mujoco
model = mujoco.MjModel.from_xml_string(
    "<mujoco><worldbody><light pos='0 0 1'/><geom type='sphere' size='0.1'/></worldbody></mujoco>")
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
with mujoco.Renderer(model, 16, 16) as renderer:
    renderer.update_scene(data)
    frame = renderer.render()
assert frame.shape == (16, 16, 3), frame.shape
print("needlebot-gl-probe-ok")
"""

_selected_backend: str | None = None


class GLBackendError(RuntimeError):
    """No usable OpenGL backend for off-screen rendering; the message names what to install."""


# --------------------------------------------------------------------------- backend selection
def missing_backend_message(failures: Mapping[str, str]) -> str:
    """The error text when no backend works: why each failed and which packages to install.

    Args:
        failures: backend name (``"egl"``, ``"osmesa"``) -> one-line reason it failed.
    """
    lines = [
        "no OpenGL backend for headless rendering works on this machine "
        f"(tried MUJOCO_GL={', '.join(failures) or 'nothing'}).",
    ]
    for backend, reason in failures.items():
        lines.append(f"  {backend}: {reason}")
    lines.append("Install one backend's system packages (Debian/Ubuntu):")
    for backend, packages in DEBIAN_PACKAGES.items():
        lines.append(
            f"  MUJOCO_GL={backend}: apt-get install --no-install-recommends {' '.join(packages)}"
        )
    lines.append(
        "or set MUJOCO_GL to a backend that works here (egl, osmesa, glfw with a display)."
    )
    return "\n".join(lines)


def missing_packages(backend: str) -> list[str]:
    """Debian packages whose libraries for ``backend`` the dynamic loader cannot find."""
    missing = []
    for lib, _file, package in _BACKEND_LIBRARIES.get(backend, ()):
        if lib is None:
            found = any(glob.glob(pattern) for pattern in _DRI_GLOBS)
        else:
            found = ctypes.util.find_library(lib) is not None
        if not found:
            missing.append(package)
    return missing


def probe_gl_backend(backend: str, timeout_s: float = PROBE_TIMEOUT_S) -> str | None:
    """Try ``backend`` in a child Python process; None when it renders, else the reason (one line).

    A child process is needed because PyOpenGL binds its platform (EGL, OSMesa, GLX) once per
    process: a failed EGL attempt in this process would make OSMesa unusable afterwards.
    """
    missing = missing_packages(backend)
    if missing:
        return f"missing libraries; install {' '.join(missing)}"
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        return f"probe timed out after {timeout_s:.0f} s"
    if proc.returncode == 0 and "needlebot-gl-probe-ok" in proc.stdout:
        return None
    lines = [line.strip() for line in proc.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else f"probe exited with status {proc.returncode}"


def select_gl_backend() -> str:
    """Choose the OpenGL backend for off-screen rendering, make MuJoCo use it, return its name.

    A non-empty ``MUJOCO_GL`` set by the user is respected as it is. Otherwise EGL, then OSMesa,
    are probed in a child process and the first that renders wins; ``MUJOCO_GL`` and
    ``PYOPENGL_PLATFORM`` are then set in ``os.environ`` (so child processes inherit the choice
    without probing again), and if :mod:`mujoco` is already imported its GL context class is
    switched to the chosen backend. The result is cached for the process.

    Raises:
        GLBackendError: no backend works (the message names the Debian packages to install),
            rendering is disabled by ``MUJOCO_GL``, or PyOpenGL is already bound to another
            platform in this process.
    """
    global _selected_backend
    if _selected_backend is not None:
        return _selected_backend
    user_value = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user_value in _DISABLED_VALUES:
        raise GLBackendError(
            f"rendering is disabled by MUJOCO_GL={os.environ['MUJOCO_GL']!r}; "
            "unset it or set it to egl or osmesa"
        )
    if user_value:
        if user_value not in _VALID_USER_VALUES:
            raise GLBackendError(
                f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not a backend MuJoCo knows; use one of "
                f"{', '.join(_VALID_USER_VALUES)} (or leave it unset to choose automatically)"
            )
        backend = user_value
    else:
        backend = _auto_select()
    _activate(backend)
    _selected_backend = backend
    return backend


def _auto_select() -> str:
    candidates = AUTO_BACKENDS
    pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if pyopengl:
        # mujoco.egl / mujoco.osmesa refuse a PYOPENGL_PLATFORM other than their own.
        candidates = tuple(b for b in AUTO_BACKENDS if b == pyopengl)
        if not candidates:
            raise GLBackendError(
                f"PYOPENGL_PLATFORM={pyopengl!r} is set but MUJOCO_GL is not: MuJoCo's headless "
                "backends need PYOPENGL_PLATFORM unset or equal to MUJOCO_GL (egl or osmesa)"
            )
    failures: dict[str, str] = {}
    for backend in candidates:
        reason = probe_gl_backend(backend)
        if reason is None:
            return backend
        failures[backend] = reason
    raise GLBackendError(missing_backend_message(failures))


def _activate(backend: str) -> None:
    """Set the environment for ``backend`` and point an already imported MuJoCo at it."""
    os.environ["MUJOCO_GL"] = backend
    if backend in AUTO_BACKENDS and not os.environ.get("PYOPENGL_PLATFORM"):
        os.environ["PYOPENGL_PLATFORM"] = backend
    if "mujoco" not in sys.modules:
        return  # mujoco reads MUJOCO_GL when it is first imported
    # mujoco chose its GLContext class from MUJOCO_GL at import time (glfw when unset), and
    # mujoco.Renderer looks the class up in this module each time a renderer is created.
    from mujoco.rendering.classic import gl_context

    wanted = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}.get(backend, "mujoco.glfw")
    current = getattr(gl_context, "GLContext", None)
    if current is not None and getattr(current, "__module__", None) == wanted:
        return
    platform_module = sys.modules.get("OpenGL.platform")
    if platform_module is not None and backend in AUTO_BACKENDS:
        bound = type(getattr(platform_module, "PLATFORM", None)).__name__
        if not bound.lower().startswith(backend):
            raise GLBackendError(
                f"PyOpenGL is already bound to {bound} in this process, so MUJOCO_GL={backend} "
                f"cannot be used; start Python with MUJOCO_GL={backend} set"
            )
    try:
        module = importlib.import_module(wanted)
    except ImportError as exc:
        raise GLBackendError(f"cannot load MuJoCo's {backend} backend: {exc}") from exc
    import mujoco

    gl_context.GLContext = module.GLContext
    mujoco.GLContext = module.GLContext


def install_hint(backend: str) -> str:
    """One line naming the Debian packages for ``backend`` (or for both headless backends)."""
    if backend in DEBIAN_PACKAGES:
        return (
            f"for MUJOCO_GL={backend} install: apt-get install --no-install-recommends "
            f"{' '.join(DEBIAN_PACKAGES[backend])}"
        )
    return "; ".join(install_hint(b) for b in DEBIAN_PACKAGES)


# --------------------------------------------------------------------------- frames
@dataclass(frozen=True)
class RenderSettings:
    """How frames are rendered.

    Attributes:
        width: frame width (px); must be even for H.264 video.
        height: frame height (px); must be even for H.264 video.
        camera: name of a camera of the model; ``""`` takes the model's first camera (the free
            camera when the model has none); ``"free"`` the free camera looking at the model.
        shadows: render shadows (the model's ``<quality shadowsize>``); off is several times faster.
        reflections: render reflections of reflective materials.
    """

    width: int = 640
    height: int = 480
    camera: str = ""
    shadows: bool = True
    reflections: bool = True

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(
                    f"RenderSettings.{name} must be a positive integer (px), got {value!r}"
                )


@dataclass(frozen=True)
class CaptionStyle:
    """Look of the caption box drawn in the top-left corner of a frame.

    Attributes:
        font_px: font size (px).
        margin_px: distance of the box from the frame's edges (px).
        padding_px: space between the box's edge and the text (px).
        line_spacing_px: extra space between lines (px).
        text_rgb: text colour (0-255 each).
        box_rgb: box colour (0-255 each).
        box_alpha: box opacity, 0 (transparent) to 1 (opaque).
    """

    font_px: int = 16
    margin_px: int = 8
    padding_px: int = 6
    line_spacing_px: int = 4
    text_rgb: tuple[int, int, int] = (255, 255, 255)
    box_rgb: tuple[int, int, int] = (0, 0, 0)
    box_alpha: float = 0.6


@dataclass(frozen=True)
class Marker:
    """A sphere drawn into the scene (not part of the physics), e.g. a target.

    Attributes:
        pos_m: (3,) centre in world coordinates (m).
        radius_m: radius (m).
        rgba: colour and opacity, 0-1 each.
    """

    pos_m: tuple[float, float, float]
    radius_m: float = 0.001
    rgba: tuple[float, float, float, float] = (0.1, 0.9, 0.2, 0.8)


@functools.lru_cache(maxsize=8)
def _font(size_px: int):  # noqa: ANN202 - PIL font type
    from PIL import ImageFont

    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSansMono.ttf"
        return ImageFont.truetype(str(path), size_px)
    except (ImportError, OSError):
        return ImageFont.load_default(size=size_px)


def draw_caption(
    frame: np.ndarray, text: str | Sequence[str], style: CaptionStyle = CaptionStyle()
) -> np.ndarray:
    """A copy of ``frame`` (H, W, 3) uint8 with ``text`` (lines) in a box at the top left."""
    _check_frame(frame, "frame")
    if not isinstance(text, str):
        text = "\n".join(text)
    if not text:
        return frame.copy()
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    font = _font(style.font_px)
    x0 = y0 = style.margin_px
    left, top, right, bottom = draw.multiline_textbbox(
        (x0 + style.padding_px, y0 + style.padding_px),
        text,
        font=font,
        spacing=style.line_spacing_px,
    )
    x1 = min(frame.shape[1], right + style.padding_px)
    y1 = min(frame.shape[0], bottom + style.padding_px)
    out = np.asarray(image).copy()
    box = out[y0:y1, x0:x1].astype(np.float32)
    box = box * (1.0 - style.box_alpha) + np.asarray(style.box_rgb, np.float32) * style.box_alpha
    out[y0:y1, x0:x1] = np.clip(np.rint(box), 0, 255).astype(np.uint8)
    image = Image.fromarray(out)
    ImageDraw.Draw(image).multiline_text(
        (x0 + style.padding_px, y0 + style.padding_px),
        text,
        font=font,
        fill=tuple(style.text_rgb),
        spacing=style.line_spacing_px,
    )
    return np.asarray(image).copy()


def side_by_side(
    frames: Sequence[np.ndarray], gap_px: int = 4, gap_rgb: tuple[int, int, int] = (255, 255, 255)
) -> np.ndarray:
    """Frames (H, W_i, 3) uint8 of equal height in a row, gap_px apart: (H, sum W_i + gaps, 3)."""
    if len(frames) == 0:
        raise ValueError("side_by_side needs at least one frame")
    for i, f in enumerate(frames):
        _check_frame(f, f"frames[{i}]")
    heights = {f.shape[0] for f in frames}
    if len(heights) != 1:
        raise ValueError(
            f"side_by_side needs frames of equal height, got heights {sorted(heights)}"
        )
    if gap_px < 0:
        raise ValueError(f"gap_px must be >= 0, got {gap_px}")
    height = frames[0].shape[0]
    gap = np.empty((height, gap_px, 3), np.uint8)
    gap[:] = np.asarray(gap_rgb, np.uint8)
    parts: list[np.ndarray] = []
    for i, f in enumerate(frames):
        if i:
            parts.append(gap)
        parts.append(f)
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def _check_frame(frame: np.ndarray, name: str) -> None:
    if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] != 3:
        shape = getattr(frame, "shape", None)
        raise ValueError(f"{name} must be an (H, W, 3) uint8 array, got shape {shape}")
    if frame.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {frame.dtype}")


class FrameRenderer:
    """Off-screen frames of a MuJoCo model; a context manager that closes its GL resources.

    Selects the GL backend (:func:`select_gl_backend`) on creation. The model's off-screen buffer
    is enlarged when the frame is bigger than ``<visual><global offwidth/offheight>``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        settings: RenderSettings = RenderSettings(),
        caption_style: CaptionStyle = CaptionStyle(),
    ) -> None:
        import mujoco

        self.settings = settings
        self.caption_style = caption_style
        self.backend = select_gl_backend()
        self._model = model
        self._camera = self._resolve_camera(model, settings.camera)
        gl_global = model.vis.global_
        gl_global.offwidth = max(int(gl_global.offwidth), settings.width)
        gl_global.offheight = max(int(gl_global.offheight), settings.height)
        try:
            self._renderer = mujoco.Renderer(model, height=settings.height, width=settings.width)
        except Exception as exc:  # mujoco raises FatalError, ImportError or RuntimeError here
            raise GLBackendError(
                f"cannot create an OpenGL context with MUJOCO_GL={self.backend}: {exc}; "
                f"{install_hint(self.backend)}"
            ) from exc
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(settings.shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(settings.reflections)

    @staticmethod
    def _resolve_camera(model: mujoco.MjModel, name: str) -> int:
        """Camera id for ``name`` (-1: the free camera); see :class:`RenderSettings`."""
        import mujoco

        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        if name == "":
            return 0 if model.ncam else -1
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cam_id >= 0:
            return cam_id
        if name == "free":
            return -1
        available = ", ".join(repr(n) for n in names if n) or "none"
        raise ValueError(f"unknown camera {name!r}; the model's cameras: {available}, or 'free'")

    @property
    def camera_id(self) -> int:
        """Id of the camera rendered from (-1: the free camera)."""
        return self._camera

    def render(
        self,
        data: mujoco.MjData,
        caption: str | Sequence[str] | None = None,
        markers: Iterable[Marker] = (),
    ) -> np.ndarray:
        """The scene of ``data`` as an (H, W, 3) uint8 frame, with caption and markers if given."""
        import mujoco

        renderer = self._renderer
        if renderer is None:
            raise RuntimeError("FrameRenderer is closed")
        renderer.update_scene(data, camera=self._camera)
        scene = renderer.scene
        for marker in markers:
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=np.array([marker.radius_m, 0.0, 0.0]),
                pos=np.asarray(marker.pos_m, dtype=float),
                mat=np.eye(3).ravel(),
                rgba=np.asarray(marker.rgba, dtype=np.float32),
            )
            scene.ngeom += 1
        frame = renderer.render()
        if caption:
            frame = draw_caption(frame, caption, self.caption_style)
        return frame

    def close(self) -> None:
        """Free the GL context (idempotent); without it MuJoCo prints a traceback at exit."""
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()
            self._renderer = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()


# --------------------------------------------------------------------------- files
@dataclass(frozen=True)
class VideoSettings:
    """How videos are encoded (H.264 in MP4, yuv420p so that every player shows it).

    Attributes:
        fps: frames per second of the video (and of :class:`Recorder`'s sampling).
        crf: x264 constant rate factor, 0 (lossless) to 51 (worst); 23 is x264's default.
        preset: x264 speed/size preset (ultrafast ... veryslow).
    """

    fps: float = 30.0
    crf: int = 23
    preset: str = "medium"

    def __post_init__(self) -> None:
        if not math.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"VideoSettings.fps must be positive, got {self.fps!r}")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"VideoSettings.crf must be within 0..51, got {self.crf!r}")


def _partial_path(path: Path) -> Path:
    """Where a file is written before it is renamed into place (same folder, same suffix)."""
    return path.with_name(f".{path.stem}.partial{path.suffix}")


class VideoWriter:
    """An MP4 file (H.264, yuv420p) written frame by frame; a context manager.

    The file appears at ``path`` only when the writer closes without an error (it is written
    under a temporary name and renamed), so an interrupted run leaves no truncated video.
    All frames must have the size of the first, with even width and height.
    """

    def __init__(
        self, path: str | os.PathLike[str], settings: VideoSettings = VideoSettings()
    ) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"video path must end in .mp4, got {str(self.path)!r}")
        self.settings = settings
        self._partial = _partial_path(self.path)
        self._gen = None
        self._size: tuple[int, int] | None = None
        self.frame_count = 0

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame."""
        _check_frame(frame, "frame")
        height, width = frame.shape[:2]
        if self._gen is None:
            if width % 2 or height % 2:
                raise ValueError(
                    f"H.264/yuv420p needs even frame dimensions, got {width}x{height} px"
                )
            self._open(width, height)
        elif (width, height) != self._size:
            raise ValueError(
                f"frame size {width}x{height} px differs from the video's "
                f"{self._size[0]}x{self._size[1]} px"
            )
        self._gen.send(np.ascontiguousarray(frame))
        self.frame_count += 1

    def _open(self, width: int, height: int) -> None:
        import imageio_ffmpeg

        self.path.parent.mkdir(parents=True, exist_ok=True)
        gen = imageio_ffmpeg.write_frames(
            str(self._partial),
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
        self._gen = gen
        self._size = (width, height)

    def close(self) -> None:
        """Finish the file and move it into place; a video without frames is an error."""
        if self._gen is None:
            raise ValueError(f"no frames were written to {self.path}")
        gen, self._gen = self._gen, None
        gen.close()
        os.replace(self._partial, self.path)

    def abort(self) -> None:
        """Stop writing and delete the partial file."""
        gen, self._gen = self._gen, None
        if gen is not None:
            try:
                gen.close()
            finally:
                self._partial.unlink(missing_ok=True)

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

    _check_frame(frame, "frame")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = _partial_path(path)
    Image.fromarray(frame).save(partial, format="PNG")
    os.replace(partial, path)
    return path


# --------------------------------------------------------------------------- recording a run
class FrameSink(Protocol):
    """Anything frames can be appended to: a :class:`VideoWriter`, or a plain list."""

    def append(self, frame: np.ndarray) -> None: ...


#: Tolerance (in frame periods) when deciding whether a frame is due, against float round-off.
_FRAME_SLACK = 1e-6


class Recorder:
    """Samples a simulation at a video frame rate: call :meth:`record` every control step.

    Frame ``k`` shows the simulation at the first call with ``time_s >= start_time_s + k / fps``.
    When calls are sparser than frames (a control period longer than ``1 / fps``), the frame is
    repeated so the video plays in simulated real time.

    Attributes:
        frames_rendered: how many frames were rendered (each rendered frame costs a GL render).
        frames_written: how many frames went to the sink (repeats included).
        render_wall_s: wall time spent rendering and captioning (s).
        last_frame: the most recent frame, or None.
    """

    def __init__(
        self,
        renderer: FrameRenderer,
        sink: FrameSink,
        fps: float = VideoSettings.fps,
        start_time_s: float = 0.0,
    ) -> None:
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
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
        data: mujoco.MjData,
        time_s: float,
        caption: str | Sequence[str] | Callable[[], str | Sequence[str]] | None = None,
        markers: Iterable[Marker] = (),
    ) -> int:
        """Render ``data`` if a frame is due at ``time_s`` (s); returns the frames appended.

        ``caption`` may be a callable, evaluated only when a frame is rendered.
        """
        n = self.due(time_s)
        if n == 0:
            return 0
        start = time.perf_counter()
        text = caption() if callable(caption) else caption
        frame = self.renderer.render(data, caption=text, markers=markers)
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
