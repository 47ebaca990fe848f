"""2-D overlays and compositing of (H, W, 3) uint8 frames (PIL, no GL): frames side by side and
stacked, an inset pasted in, a legend, a scale bar, a trail of projected points (the strip plot
is in :mod:`.strip`, the video's text cards in :mod:`.cards`). Every function returns a new
array and leaves its inputs alone."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from needlebot.core.errors import UserError
from needlebot.render.frames import check_frame, font

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class LegendEntry:
    """One legend line: a symbol (``"dot"`` or ``"line"``) in ``rgb`` and its label."""

    label: str
    rgb: RGB
    symbol: Literal["dot", "line"] = "dot"


def side_by_side(
    frames: Sequence[np.ndarray], gap_px: int = 4, gap_rgb: RGB = (255, 255, 255)
) -> np.ndarray:
    """Frames (H, W_i, 3) uint8 of equal height in a row, ``gap_px`` apart."""
    return _join(frames, gap_px, gap_rgb, axis=1)


def stack(
    frames: Sequence[np.ndarray], gap_px: int = 0, gap_rgb: RGB = (255, 255, 255)
) -> np.ndarray:
    """Frames (H_i, W, 3) uint8 of equal width one above the other, ``gap_px`` apart."""
    return _join(frames, gap_px, gap_rgb, axis=0)


def _join(frames: Sequence[np.ndarray], gap_px: int, gap_rgb: RGB, axis: int) -> np.ndarray:
    if len(frames) == 0:
        raise UserError("need at least one frame to join")
    for i, f in enumerate(frames):
        check_frame(f, f"frames[{i}]")
    other = 1 - axis
    sizes = {f.shape[other] for f in frames}
    if len(sizes) != 1:
        what = "height" if axis == 1 else "width"
        raise UserError(f"frames must have equal {what}, got {what}s {sorted(sizes)}")
    if gap_px < 0:
        raise UserError(f"gap_px must be >= 0, got {gap_px}")
    shape = [0, 0, 3]
    shape[other], shape[axis] = frames[0].shape[other], gap_px
    gap = np.empty(shape, np.uint8)
    gap[:] = np.asarray(gap_rgb, np.uint8)
    parts: list[np.ndarray] = []
    for i, f in enumerate(frames):
        if i and gap_px:
            parts.append(gap)
        parts.append(f)
    return np.ascontiguousarray(np.concatenate(parts, axis=axis))


def paste(
    frame: np.ndarray,
    inset: np.ndarray,
    xy: tuple[int, int],
    border_px: int = 2,
    border_rgb: RGB = (255, 255, 255),
) -> np.ndarray:
    """``frame`` with ``inset`` pasted with its top-left corner at ``xy`` (px) inside a border;
    the inset must fit."""
    check_frame(frame)
    check_frame(inset, "inset")
    x, y = xy
    h, w = inset.shape[:2]
    b = border_px
    if x - b < 0 or y - b < 0 or x + w + b > frame.shape[1] or y + h + b > frame.shape[0]:
        raise UserError(
            f"inset {w}x{h} px at {xy} (border {b} px) does not fit a "
            f"{frame.shape[1]}x{frame.shape[0]} px frame"
        )
    out = frame.copy()
    out[y - b : y + h + b, x - b : x + w + b] = np.asarray(border_rgb, np.uint8)
    out[y : y + h, x : x + w] = inset
    return out


def _draw(frame: np.ndarray):  # noqa: ANN202 - (PIL Image, ImageDraw)
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    return image, ImageDraw.Draw(image)


def draw_polyline(
    frame: np.ndarray, points_px: np.ndarray, rgb: RGB, width_px: int = 2, fade: bool = True
) -> np.ndarray:
    """``frame`` with a line through pixel points (N, 2) (x, y); NaN points break the line.
    With ``fade`` the older (first) segments are drawn darker."""
    check_frame(frame)
    pts = np.asarray(points_px, float).reshape(-1, 2)
    image, draw = _draw(frame)
    n = len(pts)
    finite = np.isfinite(pts).all(axis=1)
    ok = (finite[1:] & finite[:-1]).tolist()
    coords = pts.tolist()
    for i in range(1, n):
        if not ok[i - 1]:
            continue
        k = 0.35 + 0.65 * i / (n - 1) if fade else 1.0
        colour = (int(round(rgb[0] * k)), int(round(rgb[1] * k)), int(round(rgb[2] * k)))
        draw.line([tuple(coords[i - 1]), tuple(coords[i])], fill=colour, width=width_px)
    return np.asarray(image).copy()


def draw_marks(
    frame: np.ndarray, marks: Sequence[tuple[float, float, float, RGB, Literal["dot", "ring"]]]
) -> np.ndarray:
    """``frame`` with marks (x px, y px, radius px, RGB, ``"dot"`` or ``"ring"``); marks with a
    NaN position are skipped."""
    check_frame(frame)
    image, draw = _draw(frame)
    for x, y, r, rgb, kind in marks:
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        box = [x - r, y - r, x + r, y + r]
        if kind == "dot":
            draw.ellipse(box, fill=rgb, outline=(0, 0, 0))
        else:
            draw.ellipse(box, outline=rgb, width=2)
    return np.asarray(image).copy()


def draw_legend(
    frame: np.ndarray,
    entries: Sequence[LegendEntry],
    corner: Literal["top-left", "top-right", "bottom-left", "bottom-right"] = "bottom-left",
    font_px: int = 13,
    margin_px: int = 8,
) -> np.ndarray:
    """``frame`` with a boxed legend (one line per entry) in ``corner``."""
    check_frame(frame)
    if not entries:
        return frame.copy()
    f = font(font_px, mono=False)
    pad, sym, line_h = 5, font_px + 6, font_px + 5
    text_w = max(int(f.getlength(e.label)) for e in entries)
    box_w, box_h = pad * 3 + sym + text_w, pad * 2 + line_h * len(entries)
    x0 = margin_px if corner.endswith("left") else frame.shape[1] - margin_px - box_w
    y0 = margin_px if corner.startswith("top") else frame.shape[0] - margin_px - box_h
    x0, y0 = max(0, x0), max(0, y0)
    out = frame.copy()
    region = out[y0 : y0 + box_h, x0 : x0 + box_w].astype(np.float32)
    out[y0 : y0 + box_h, x0 : x0 + box_w] = (region * 0.35).astype(np.uint8)
    image, draw = _draw(out)
    for i, e in enumerate(entries):
        cy = y0 + pad + i * line_h + line_h // 2
        sx = x0 + pad
        if e.symbol == "dot":
            r = font_px // 3
            cx = sx + sym // 2
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=e.rgb)
        else:
            draw.line([(sx, cy), (sx + sym, cy)], fill=e.rgb, width=3)
        draw.text((sx + sym + pad, cy), e.label, font=f, fill=(255, 255, 255), anchor="lm")
    return np.asarray(image).copy()


def nice_length(max_value: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above ``max_value`` (> 0)."""
    if not max_value > 0:
        raise UserError(f"scale bar needs a positive length, got {max_value!r}")
    power = 10.0 ** math.floor(math.log10(max_value))
    return max(m * power for m in (1.0, 2.0, 5.0) if m * power <= max_value * (1 + 1e-9))


def draw_scale_bar(
    frame: np.ndarray,
    px_per_mm: float,
    max_fraction: float = 0.35,
    font_px: int = 12,
    margin_px: int = 8,
    rgb: RGB = (255, 255, 255),
) -> np.ndarray:
    """``frame`` with a scale bar (a round number of mm, at most ``max_fraction`` of the width)
    and its length, at the bottom right; ``px_per_mm`` is the image scale (px per mm)."""
    check_frame(frame)
    if not (math.isfinite(px_per_mm) and px_per_mm > 0):
        raise UserError(f"px_per_mm must be positive, got {px_per_mm!r}")
    length_mm = nice_length(max_fraction * frame.shape[1] / px_per_mm)
    bar_px = int(round(length_mm * px_per_mm))
    x1 = frame.shape[1] - margin_px
    x0, y = x1 - bar_px, frame.shape[0] - margin_px
    image, draw = _draw(frame)
    draw.rectangle([x0 - 4, y - font_px - 10, x1 + 4, y + 3], fill=(0, 0, 0))
    draw.line([(x0, y - 2), (x1, y - 2)], fill=rgb, width=3)
    for x in (x0, x1):
        draw.line([(x, y - 7), (x, y + 1)], fill=rgb, width=2)
    label = f"{length_mm:g} mm"
    draw.text(((x0 + x1) / 2, y - 6), label, font=font(font_px, mono=False), fill=rgb, anchor="mb")
    return np.asarray(image).copy()
