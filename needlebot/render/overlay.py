"""2-D overlays and compositing of (H, W, 3) uint8 frames (PIL, no GL): frames side by side and
stacked, an inset pasted in, a legend, a scale bar, a trail of projected points, a strip plot of
time series, and a title card. Every function returns a new array and leaves its inputs alone."""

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


@dataclass(frozen=True)
class Series:
    """A time series for :func:`strip_plot`: times (N,) (s), values (N,), label and colour."""

    label: str
    t_s: np.ndarray
    values: np.ndarray
    rgb: RGB
    width_px: int = 2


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


def strip_plot(
    series: Sequence[Series],
    width: int,
    height: int,
    t_range_s: tuple[float, float],
    y_label: str,
    t_now_s: float | None = None,
    y_max: float | None = None,
    background_rgb: RGB = (250, 250, 250),
    y_min: float | None = None,
) -> np.ndarray:
    """An (height, width, 3) uint8 plot of time series over ``t_range_s`` (s): axes with ticks,
    a legend, a cursor at ``t_now_s``. The y axis runs from ``y_min`` (default: 0, or the
    data's minimum if negative) to ``y_max`` (default: the data's maximum)."""
    if width < 80 or height < 40:
        raise UserError(f"strip plot needs at least 80x40 px, got {width}x{height}")
    t0, t1 = t_range_s
    if not t1 > t0:
        raise UserError(f"t_range_s must increase, got {t_range_s}")
    finite = [np.asarray(s.values, float) for s in series]
    finite = [v[np.isfinite(v)] for v in finite]
    data_max = max((float(v.max()) for v in finite if v.size), default=1.0)
    data_min = min((float(v.min()) for v in finite if v.size), default=0.0)
    hi = y_max if y_max is not None else (data_max if data_max > 0 else 1.0)
    lo = y_min if y_min is not None else min(0.0, data_min)
    hi = hi if hi > lo else lo + 1.0
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), background_rgb)
    draw = ImageDraw.Draw(image)
    f = font(11, mono=False)
    left, right, top, bottom = 46, 34, 22, 18
    pw, ph = width - left - right, height - top - bottom

    def to_px(t: np.ndarray, v: np.ndarray) -> np.ndarray:
        x = left + (np.asarray(t, float) - t0) / (t1 - t0) * pw
        y = top + (1.0 - (np.clip(np.asarray(v, float), lo, hi) - lo) / (hi - lo)) * ph
        return np.column_stack([x, y])

    draw.rectangle([left, top, left + pw, top + ph], outline=(120, 120, 120))
    for level in (lo, 0.0 if lo < 0.0 < hi else 0.5 * (lo + hi), hi):
        ((_, y),) = to_px(np.array([t0]), np.array([level]))
        draw.line([(left - 3, y), (left + pw, y)], fill=(215, 215, 215))
        draw.text((left - 5, y), f"{level:.3g}", font=f, fill=(60, 60, 60), anchor="rm")
    step = nice_length((t1 - t0) / 4)
    for tick in np.arange(math.ceil(t0 / step) * step, t1 + 1e-9, step):
        ((x, _),) = to_px(np.array([tick]), np.array([lo]))
        draw.line([(x, top + ph), (x, top + ph + 3)], fill=(120, 120, 120))
        draw.text((x, top + ph + 4), f"{tick:g}", font=f, fill=(60, 60, 60), anchor="mt")
    draw.text((left + pw + 6, top + ph + 4), "t (s)", font=f, fill=(60, 60, 60), anchor="lt")
    draw.text((4, 4), y_label, font=f, fill=(30, 30, 30), anchor="lt")
    for s in series:
        ts, v = np.asarray(s.t_s, float), np.asarray(s.values, float)
        keep = (ts >= t0) & (ts <= t1) & np.isfinite(v)
        if keep.sum() >= 2:
            pts = to_px(ts[keep], v[keep])
            draw.line([tuple(p) for p in pts], fill=s.rgb, width=s.width_px, joint="curve")
    if t_now_s is not None and t0 <= t_now_s <= t1:
        ((x, _),) = to_px(np.array([t_now_s]), np.array([lo]))
        draw.line([(x, top), (x, top + ph)], fill=(90, 90, 90), width=1)
    x = 16 + int(f.getlength(y_label))
    for s in series:
        draw.line([(x, 10), (x + 16, 10)], fill=s.rgb, width=3)
        draw.text((x + 20, 10), s.label, font=f, fill=(30, 30, 30), anchor="lm")
        x += 32 + int(f.getlength(s.label))
    return np.asarray(image).copy()


def title_card(
    width: int,
    height: int,
    title: str,
    lines: Sequence[str] = (),
    background_rgb: RGB = (24, 28, 36),
) -> np.ndarray:
    """An (height, width, 3) uint8 card: ``title`` large and centred, ``lines`` below it."""
    if width < 16 or height < 16:
        raise UserError(f"title card needs at least 16x16 px, got {width}x{height}")
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), background_rgb)
    draw = ImageDraw.Draw(image)
    big = font(max(14, height // 14), mono=False)
    small = font(max(11, height // 28), mono=False)
    y = height * 0.32
    draw.text((width / 2, y), title, font=big, fill=(255, 255, 255), anchor="mm")
    y += height // 9
    for line in lines:
        draw.text((width / 2, y), line, font=small, fill=(200, 205, 215), anchor="mm")
        y += int(small.size * 1.6)
    return np.asarray(image).copy()
