"""The video's strip plot: time series over a fixed time axis, with round y ticks, the axis
labels clear of the ticks, and a second (right) y axis for series too small to see on the
first, so that a nearly flat trace still shows its shape."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from needlebot.core.errors import UserError
from needlebot.render.frames import font
from needlebot.render.overlay import RGB, nice_length

#: A series whose largest |value| is below this fraction of the largest series' goes to the
#: right axis (when ``strip_plot(..., twin=True)``).
TWIN_FRACTION = 0.1
AXIS_RGB = (120, 120, 120)
TEXT_RGB = (50, 50, 50)


@dataclass(frozen=True)
class Series:
    """A time series for :func:`strip_plot`: times (N,) (s), values (N,), label and colour."""

    label: str
    t_s: np.ndarray
    values: np.ndarray
    rgb: RGB
    width_px: int = 2


def nice_bound(value: float) -> float:
    """The smallest 1, 2, 2.5, 5 or 10 times a power of ten at or above ``value`` (> 0)."""
    if not value > 0:
        return 1.0
    power = 10.0 ** math.floor(math.log10(value))
    return min(m * power for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * power >= value * (1 - 1e-9))


def nice_ticks(lo: float, hi: float, n: int = 4) -> list[float]:
    """About ``n + 1`` (at least 3) round tick values within [lo, hi], 1, 2, 2.5 or 5 times a
    power of ten apart (:func:`nice_bound` of the range / ``n``, smaller when that gives fewer
    than 3)."""
    if not hi > lo:
        return [lo]
    step = nice_bound((hi - lo) / max(1, n))
    while True:
        first = math.ceil(lo / step - 1e-9) * step
        ticks = [float(v) for v in np.arange(first, hi + step * 1e-6, step)]
        if len(ticks) >= 3 or step < (hi - lo) * 1e-3:
            return ticks
        step = nice_length(step * 0.999)  # the next smaller round step: at least 3 ticks


def _tick_text(v: float, step: float) -> str:
    """``v`` with as many decimals as the tick step needs (0.25 -> 2, 5 -> 0)."""
    decimals = next((d for d in range(7) if abs(round(step, d) - step) <= 1e-9 * step), 6)
    text = f"{v:.{decimals}f}"
    return "0" if float(text) == 0 else text


def _range(values: list[np.ndarray], y_min: float | None, y_max: float | None) -> tuple:
    finite = [v[np.isfinite(v)] for v in values]
    data_max = max((float(v.max()) for v in finite if v.size), default=1.0)
    data_min = min((float(v.min()) for v in finite if v.size), default=0.0)
    hi = y_max if y_max is not None else (data_max if data_max > 0 else 1.0)
    lo = y_min if y_min is not None else min(0.0, data_min)
    return lo, hi if hi > lo else lo + 1.0


def split_twin(series: Sequence[Series]) -> tuple[list[Series], list[Series]]:
    """(left-axis series, right-axis series): the right gets those whose largest |value| is
    below :data:`TWIN_FRACTION` of the largest series' (never every series)."""
    peak = [float(np.nanmax(np.abs(s.values), initial=0.0)) for s in series]
    top = max(peak, default=0.0)
    right = [s for s, p in zip(series, peak, strict=True) if top > 0 and p < TWIN_FRACTION * top]
    left = [s for s in series if all(s is not r for r in right)]
    return left, right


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
    twin: bool = False,
) -> np.ndarray:
    """An (height, width, 3) uint8 plot of time series over ``t_range_s`` (s): axes with round
    ticks, the y label and a legend above the plot, the x label below the ticks, a cursor at
    ``t_now_s``. The left axis runs from ``y_min`` (default: 0, or the data's minimum if
    negative) to ``y_max`` (default: the data's maximum). With ``twin``, series too small for
    that axis (:func:`split_twin`) are drawn dashed against their own right axis (symmetric about
    0, ticks in their colour, "(right axis)" in the legend)."""
    if width < 120 or height < 60:
        raise UserError(f"strip plot needs at least 120x60 px, got {width}x{height}")
    t0, t1 = t_range_s
    if not t1 > t0:
        raise UserError(f"t_range_s must increase, got {t_range_s}")
    left_s, right_s = split_twin(series) if twin else (list(series), [])
    lo, hi = _range([np.asarray(s.values, float) for s in left_s], y_min, y_max)
    r_peak = max((float(np.nanmax(np.abs(s.values), initial=0.0)) for s in right_s), default=0)
    r_top = nice_bound(1.08 * r_peak) if right_s else 1.0
    from PIL import Image, ImageDraw

    fs = max(10, min(13, height // 12))
    f = font(fs, mono=False)
    image = Image.new("RGB", (width, height), background_rgb)
    draw = ImageDraw.Draw(image)
    top, bottom = fs + 12, 2 * fs + 12
    ph = height - top - bottom
    ticks = nice_ticks(lo, hi, max(3, ph // (3 * fs)))
    r_ticks = nice_ticks(-r_top, r_top, max(3, ph // (3 * fs))) if right_s else []
    step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
    r_step = r_ticks[1] - r_ticks[0] if len(r_ticks) > 1 else 1.0
    left = 12 + int(max(f.getlength(_tick_text(v, step)) for v in ticks))
    right = 12 + int(max((f.getlength(_tick_text(v, r_step)) for v in r_ticks), default=2))
    pw = width - left - right

    def px(t: np.ndarray, v: np.ndarray, a: float, b: float) -> np.ndarray:
        x = left + (np.asarray(t, float) - t0) / (t1 - t0) * pw
        y = top + (1.0 - (np.clip(np.asarray(v, float), a, b) - a) / (b - a)) * ph
        return np.column_stack([x, y])

    draw.rectangle([left, top, left + pw, top + ph], outline=AXIS_RGB)
    for level in ticks:
        ((_, y),) = px(np.array([t0]), np.array([level]), lo, hi)
        draw.line([(left - 3, y), (left + pw, y)], fill=(222, 222, 222))
        draw.text((left - 5, y), _tick_text(level, step), font=f, fill=TEXT_RGB, anchor="rm")
    if right_s:
        colour = right_s[0].rgb if len(right_s) == 1 else TEXT_RGB
        for level in r_ticks:
            ((_, y),) = px(np.array([t0]), np.array([level]), -r_top, r_top)
            draw.line([(left + pw, y), (left + pw + 3, y)], fill=colour)
            draw.text(
                (left + pw + 5, y), _tick_text(level, r_step), font=f, fill=colour, anchor="lm"
            )
    t_step = nice_length((t1 - t0) / max(2, pw // (10 * fs)))
    for tick in np.arange(math.ceil(t0 / t_step) * t_step, t1 + 1e-9, t_step):
        ((x, _),) = px(np.array([tick]), np.array([lo]), lo, hi)
        draw.line([(x, top + ph), (x, top + ph + 3)], fill=AXIS_RGB)
        draw.text((x, top + ph + 4), f"{tick:g}", font=f, fill=TEXT_RGB, anchor="mt")
    draw.text((left + pw / 2, height - 3), "t (s)", font=f, fill=TEXT_RGB, anchor="mb")
    for s, (a, b) in [(s, (lo, hi)) for s in left_s] + [(s, (-r_top, r_top)) for s in right_s]:
        ts, v = np.asarray(s.t_s, float), np.asarray(s.values, float)
        keep = (ts >= t0) & (ts <= t1) & np.isfinite(v)
        if keep.sum() >= 2:
            pts = [tuple(p) for p in px(ts[keep], v[keep], a, b)]
            if any(s is r for r in right_s):
                for k in range(0, len(pts) - 1, 2):  # dashed: every other segment
                    draw.line(pts[k : k + 2], fill=s.rgb, width=s.width_px)
            else:
                draw.line(pts, fill=s.rgb, width=s.width_px, joint="curve")
    if t_now_s is not None and t0 <= t_now_s <= t1:
        ((x, _),) = px(np.array([t_now_s]), np.array([lo]), lo, hi)
        draw.line([(x, top), (x, top + ph)], fill=(90, 90, 90), width=1)
    _legend(draw, f, y_label, left_s, right_s, width, top)
    return np.asarray(image).copy()


def _legend(
    draw: Any, f: Any, y_label: str, left_s: list, right_s: list, width: int, top: int
) -> None:
    """The y label, then one entry per series, on the line above the plot (entries that do not
    fit the width are left out rather than cut)."""
    y = top // 2
    draw.text((4, y), y_label, font=f, fill=(20, 20, 20), anchor="lm")
    x = 16 + int(f.getlength(y_label))
    for s in left_s + right_s:
        text = s.label + (" (right axis, dashed)" if any(s is r for r in right_s) else "")
        need = 24 + int(f.getlength(text))
        if x + need > width - 4:
            break
        draw.line([(x, y), (x + 16, y)], fill=s.rgb, width=3)
        draw.text((x + 20, y), text, font=f, fill=(20, 20, 20), anchor="lm")
        x += need + 12
