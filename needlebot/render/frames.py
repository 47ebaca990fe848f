"""Frames of a MuJoCo model: :class:`FrameRenderer` (one GL context, reused for every frame),
marker spheres, a free "look-at" view for close-ups, captions, and the projection of world
points to pixels with the camera a frame was rendered from."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from needlebot.core.errors import UserError
from needlebot.render.gl import create_context

if TYPE_CHECKING:  # pragma: no cover
    import mujoco


@dataclass(frozen=True)
class RenderSettings:
    """How frames are rendered; the defaults are the fast default look.

    Attributes:
        width, height: frame size (px); even for H.264 video.
        camera: a camera of the model; ``""`` the model's first camera (the free camera when it
            has none); ``"free"`` the free camera looking at the whole model.
        shadows: shadows of the lights that cast them (a second render pass; slower).
        shadow_size_px: side of the shadow map (px); 0 sizes it for the frame (the smallest
            power of two not below the frame's longer side; a smaller map shows blocky edges).
        reflections: reflections of reflective materials.
        multisamples: anti-aliasing samples per pixel (0: off; each sample costs fill rate).
        show_sites: draw the model's sites (e.g. the red tip ball); a close-up that marks the
            tip itself turns them off.
    """

    width: int = 640
    height: int = 480
    camera: str = ""
    shadows: bool = False
    shadow_size_px: int = 0
    reflections: bool = False
    multisamples: int = 0
    show_sites: bool = True

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise UserError(
                    f"RenderSettings.{name} must be a positive integer px, got {value!r}"
                )
        if self.shadow_size_px < 0 or self.multisamples < 0:
            raise UserError(
                f"RenderSettings.shadow_size_px ({self.shadow_size_px}) and multisamples "
                f"({self.multisamples}) must be >= 0"
            )

    @property
    def shadow_map_px(self) -> int:
        """The shadow map's side (px) actually used."""
        if self.shadow_size_px:
            return self.shadow_size_px
        return 1 << int(math.ceil(math.log2(max(self.width, self.height))))


@dataclass(frozen=True)
class CaptionStyle:
    """Look of a caption box (px, RGB 0-255, opacity 0-1)."""

    font_px: int = 16
    margin_px: int = 8
    padding_px: int = 6
    line_spacing_px: int = 4
    text_rgb: tuple[int, int, int] = (255, 255, 255)
    box_rgb: tuple[int, int, int] = (0, 0, 0)
    box_alpha: float = 0.6


@dataclass(frozen=True)
class Marker:
    """A sphere drawn into the scene (not part of the physics): centre (m), radius (m), RGBA."""

    pos_m: tuple[float, float, float]
    radius_m: float = 0.001
    rgba: tuple[float, float, float, float] = (0.1, 0.9, 0.2, 0.8)


@dataclass(frozen=True)
class LookAt:
    """A free camera aimed at a point, e.g. a close-up that follows the tip.

    Attributes:
        target_m: (3,) point looked at (m).
        distance_m: camera distance from it (m).
        azimuth_deg, elevation_deg: direction of view (MuJoCo's free-camera convention).
        fovy_deg: vertical field of view (deg).
    """

    target_m: tuple[float, float, float]
    distance_m: float = 0.04
    azimuth_deg: float = 90.0
    elevation_deg: float = -10.0
    fovy_deg: float = 45.0


def check_frame(frame: np.ndarray, name: str = "frame") -> None:
    """Raise UserError unless ``frame`` is an (H, W, 3) uint8 array."""
    if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] != 3:
        raise UserError(
            f"{name} must be an (H, W, 3) uint8 array, got shape {getattr(frame, 'shape', None)}"
        )
    if frame.dtype != np.uint8:
        raise UserError(f"{name} must have dtype uint8, got {frame.dtype}")


@functools.lru_cache(maxsize=256)
def font(size_px: int, mono: bool = True) -> Any:
    """A TrueType font (DejaVu, shipped with matplotlib) of ``size_px`` px; PIL's as fallback."""
    from PIL import ImageFont

    try:
        import matplotlib

        name = "DejaVuSansMono.ttf" if mono else "DejaVuSans.ttf"
        return ImageFont.truetype(
            str(Path(matplotlib.get_data_path(), "fonts", "ttf", name)), size_px
        )
    except (ImportError, OSError):
        return ImageFont.load_default(size=size_px)


def draw_caption(
    frame: np.ndarray,
    text: str | Sequence[str],
    style: CaptionStyle = CaptionStyle(),
    corner: tuple[int, int] | None = None,
) -> np.ndarray:
    """A copy of ``frame`` (H, W, 3) uint8 with ``text`` (lines) in a box; top left by default,
    else with the box's top-left corner at ``corner`` (x, y) px."""
    check_frame(frame)
    if not isinstance(text, str):
        text = "\n".join(text)
    if not text:
        return frame.copy()
    from PIL import Image, ImageDraw

    x0, y0 = corner if corner is not None else (style.margin_px, style.margin_px)
    origin = (x0 + style.padding_px, y0 + style.padding_px)
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    size = style.font_px
    while True:  # shrink the font until the lines fit the frame's width (down to 7 px)
        _, _, right, bottom = probe.multiline_textbbox(
            origin, text, font=font(size), spacing=style.line_spacing_px
        )
        if right + style.padding_px <= frame.shape[1] or size <= 7:
            break
        size -= 1
    if right + style.padding_px > frame.shape[1]:  # still too wide: cut each line short
        f, room = font(size), frame.shape[1] - origin[0] - style.padding_px
        text = "\n".join(_fit_line(line, f, room) for line in text.split("\n"))
        _, _, right, bottom = probe.multiline_textbbox(
            origin, text, font=f, spacing=style.line_spacing_px
        )
    x1 = min(frame.shape[1], right + style.padding_px)
    y1 = min(frame.shape[0], bottom + style.padding_px)
    out = frame.copy()
    box = out[y0:y1, x0:x1].astype(np.float32) * (1.0 - style.box_alpha)
    box += np.asarray(style.box_rgb, np.float32) * style.box_alpha
    out[y0:y1, x0:x1] = np.clip(np.rint(box), 0, 255).astype(np.uint8)
    image = Image.fromarray(out)
    ImageDraw.Draw(image).multiline_text(
        origin,
        text,
        font=font(size),
        fill=tuple(style.text_rgb),
        spacing=style.line_spacing_px,
    )
    return np.asarray(image).copy()


def _fit_line(line: str, f: Any, room_px: float) -> str:
    """``line`` cut short with an ellipsis so that it is at most ``room_px`` wide."""
    if f.getlength(line) <= room_px:
        return line
    while line and f.getlength(line + "…") > room_px:
        line = line[:-1]
    return line + "…"


def project_points(
    points_m: np.ndarray,
    cam_pos_m: np.ndarray,
    forward: np.ndarray,
    up: np.ndarray,
    fovy_deg: float,
    width: int,
    height: int,
) -> np.ndarray:
    """Pixel coordinates (N, 2) (x right, y down, px) of world points (N, 3) (m) seen by a
    pinhole camera at ``cam_pos_m`` looking along ``forward`` with ``up``, square pixels;
    points behind the camera get NaN."""
    pts = np.atleast_2d(np.asarray(points_m, dtype=float)) - np.asarray(cam_pos_m, dtype=float)
    f = np.asarray(forward, float) / np.linalg.norm(forward)
    u = np.asarray(up, float) - np.dot(up, f) * f
    u /= np.linalg.norm(u)
    r = np.cross(f, u)
    z = pts @ f
    focal_px = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_px = 0.5 * width + focal_px * (pts @ r) / z
        y_px = 0.5 * height - focal_px * (pts @ u) / z
    out = np.column_stack([x_px, y_px])
    out[z <= 0] = np.nan
    return out


class FrameRenderer:
    """Off-screen (H, W, 3) uint8 frames of a MuJoCo model; a context manager.

    One GL context, scene and pixel buffer serve every frame. ``<visual><quality>`` settings that
    the GL context reads (shadow map size, multisampling, buffer size) come from
    :class:`RenderSettings`; the model itself is left as it was.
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
        self._model = model
        self._camera_id = self._resolve_camera(model, settings.camera)
        self.backend, self._gl = create_context(settings.width, settings.height)
        quality, glob = model.vis.quality, model.vis.global_
        saved = (quality.shadowsize, quality.offsamples, glob.offwidth, glob.offheight)
        quality.shadowsize = settings.shadow_map_px
        quality.offsamples = settings.multisamples
        glob.offwidth = max(int(glob.offwidth), settings.width)
        glob.offheight = max(int(glob.offheight), settings.height)
        try:
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        finally:
            quality.shadowsize, quality.offsamples, glob.offwidth, glob.offheight = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 1000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(settings.shadows)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(settings.reflections)
        self._option = mujoco.MjvOption()
        if not settings.show_sites:
            self._option.sitegroup[:] = 0
        self._camera = mujoco.MjvCamera()
        self._rect = mujoco.MjrRect(0, 0, settings.width, settings.height)
        self._pixels = np.empty((settings.height, settings.width, 3), np.uint8)
        self._fovy_deg = 45.0
        self._closed = False

    @staticmethod
    def _resolve_camera(model: mujoco.MjModel, name: str) -> int:
        import mujoco

        if name == "":
            return 0 if model.ncam else -1
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cam_id >= 0:
            return int(cam_id)
        if name == "free":
            return -1
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        available = ", ".join(repr(n) for n in names if n) or "none"
        raise UserError(f"unknown camera {name!r}; the model's cameras: {available}, or 'free'")

    @property
    def camera_id(self) -> int:
        """Id of the camera rendered from (-1: the free camera)."""
        return self._camera_id

    @property
    def camera_name(self) -> str:
        """Name of the camera rendered from (``"free"`` for the free camera)."""
        import mujoco

        if self._camera_id < 0:
            return "free"
        return mujoco.mj_id2name(self._model, mujoco.mjtObj.mjOBJ_CAMERA, self._camera_id) or ""

    def _set_camera(self, view: LookAt | None) -> None:
        import mujoco

        cam, model = self._camera, self._model
        if view is not None:
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = view.target_m
            cam.distance = view.distance_m
            cam.azimuth = view.azimuth_deg
            cam.elevation = view.elevation_deg
            self._fovy_deg = view.fovy_deg
        elif self._camera_id >= 0:
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = self._camera_id
            self._fovy_deg = float(model.cam_fovy[self._camera_id])
        else:
            mujoco.mjv_defaultFreeCamera(model, cam)
            self._fovy_deg = float(model.vis.global_.fovy)

    def render(
        self,
        data: mujoco.MjData,
        caption: str | Sequence[str] | None = None,
        markers: Iterable[Marker] = (),
        view: LookAt | None = None,
    ) -> np.ndarray:
        """The scene of ``data`` as a new (H, W, 3) uint8 frame, from the settings' camera or
        from ``view``; with marker spheres and a caption if given."""
        import mujoco

        if self._closed:
            raise RuntimeError("FrameRenderer is closed")
        self._gl.make_current()
        self._set_camera(view)
        scene, model = self._scene, self._model
        if view is not None:
            # the free camera's field of view is the model's global fovy
            saved, model.vis.global_.fovy = model.vis.global_.fovy, view.fovy_deg
        mujoco.mjv_updateScene(
            model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, scene
        )
        if view is not None:
            model.vis.global_.fovy = saved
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
        mujoco.mjr_render(self._rect, scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        frame = np.ascontiguousarray(self._pixels[::-1])
        if caption:
            frame = draw_caption(frame, caption, self.caption_style)
        return frame

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Position (3,) (m), forward (3,), up (3,) and vertical field of view (deg) of the
        camera of the last rendered frame."""
        cams = self._scene.camera
        pos = 0.5 * (np.asarray(cams[0].pos) + np.asarray(cams[1].pos))
        return pos, np.asarray(cams[0].forward), np.asarray(cams[0].up), self._fovy_deg

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) (x, y px) of world points (N, 3) (m) in the last frame."""
        pos, forward, up, fovy = self.camera_pose()
        return project_points(
            points_m, pos, forward, up, fovy, self.settings.width, self.settings.height
        )

    def px_per_m(self, point_m: np.ndarray) -> float:
        """Image scale (px per m) at the depth of ``point_m`` (m) in the last frame."""
        pos, forward, _, fovy = self.camera_pose()
        depth = float(np.dot(np.asarray(point_m, float) - pos, forward / np.linalg.norm(forward)))
        return 0.5 * self.settings.height / math.tan(math.radians(fovy) / 2) / depth

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._context.free()
        self._gl.free()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
