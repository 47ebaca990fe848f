"""Full-frame text cards of a video (title card, end card) whose every text fits the frame: the
texts are wrapped at word boundaries to the frame's width and all fonts shrink together until
the block fits its height; a text that still does not fit at the smallest font is cut off at a
whole line with an ellipsis, never at the frame's edge."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from needlebot.core.errors import UserError
from needlebot.render.frames import font

RGB = tuple[int, int, int]
#: Smallest font a card shrinks to (px).
MIN_FONT_PX = 7
Role = Literal["title", "heading", "body", "mono"]
#: Font size of each role relative to the body text, and its colour.
ROLE_SCALE: dict[str, float] = {"title": 1.9, "heading": 1.15, "body": 1.0, "mono": 1.0}
ROLE_RGB: dict[str, RGB] = {
    "title": (255, 255, 255),
    "heading": (255, 214, 120),
    "body": (205, 210, 220),
    "mono": (235, 238, 245),
}


@dataclass(frozen=True)
class CardText:
    """One paragraph of a card: its text, its role (font and colour) and its alignment;
    ``"mono"`` paragraphs (tables) are never wrapped, only shrunk."""

    text: str
    role: Role = "body"
    align: Literal["centre", "left"] = "centre"


@dataclass(frozen=True)
class PlacedLine:
    """A line as drawn: text, font size (px), top-left corner (px), role."""

    text: str
    size_px: int
    x: float
    y: float
    role: str
    mono: bool


def _wrap(text: str, f: Any, max_w: float) -> list[str]:
    """``text`` in lines no wider than ``max_w`` px at font ``f`` (words longer than a line are
    broken between characters)."""
    lines: list[str] = []
    for para in text.split("\n"):
        line = ""
        for word in para.split(" "):
            trial = word if not line else f"{line} {word}"
            if f.getlength(trial) <= max_w:
                line = trial
                continue
            if line:
                lines.append(line)
            while f.getlength(word) > max_w and len(word) > 1:
                lo, hi = 1, len(word)  # the longest head that fits, by bisection
                while lo < hi:
                    mid = (lo + hi + 1) // 2
                    lo, hi = (mid, hi) if f.getlength(word[:mid]) <= max_w else (lo, mid - 1)
                lines.append(word[:lo])
                word = word[lo:]
            line = word
        lines.append(line)
    return lines


def _ellipsis(text: str, f: Any, max_w: float) -> str:
    while text and f.getlength(text + "…") > max_w:
        text = text[:-1]
    return text + "…"


def layout_card(
    width: int, height: int, texts: Sequence[CardText], body_px: float | None = None
) -> list[PlacedLine]:
    """Where every line of ``texts`` goes on a ``width`` x ``height`` px card: the block
    centred vertically inside a margin of 4 % of the smaller side, every line inside the
    margin. ``body_px`` is the largest body font tried (default height / 26)."""
    margin = max(2.0, 0.04 * min(width, height))
    max_w, max_h = width - 2 * margin, height - 2 * margin
    start = max(MIN_FONT_PX, int(body_px if body_px is not None else height / 26))

    def block(size: int) -> tuple[list, float]:
        rows = _place(texts, size, max_w)
        return rows, (rows[-1][1] + rows[-1][2] if rows else 0.0)

    placed, total = block(start)
    if total > max_h:  # the largest body font whose block fits, by bisection
        lo, hi = MIN_FONT_PX, start - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if block(mid)[1] <= max_h else (lo, mid - 1)
        placed, total = block(lo)
    out: list[PlacedLine] = []
    top = margin + max(0.0, (max_h - total) / 2)
    for text, y, h, px, role, mono, align, w in placed:
        if top + y + h > height - margin:  # at the smallest font: cut at a whole line
            if out:
                prev = out[-1]
                pf = font(prev.size_px, mono=prev.mono)
                text_w = pf.getlength(_ellipsis(prev.text, pf, max_w))
                x = prev.x if prev.x == margin else (width - text_w) / 2
                out[-1] = PlacedLine(
                    _ellipsis(prev.text, pf, max_w), prev.size_px, x, prev.y, prev.role, prev.mono
                )
            break
        x = margin if align == "left" else (width - w) / 2
        out.append(PlacedLine(text, px, x, top + y, role, mono))
    return out


def _place(
    texts: Sequence[CardText], body_px: float, max_w: float
) -> list[tuple[str, float, float, int, str, bool, str, float]]:
    """(line, y from the block's top, line height, font px, role, mono, align, width px) per
    line at body font ``body_px``; mono text too wide for ``max_w`` gets its own smaller font,
    and its lines share the paragraph's width (a table stays aligned)."""
    rows: list[tuple[str, float, float, int, str, bool, str, float]] = []
    y = 0.0
    for i, t in enumerate(texts):
        mono = t.role == "mono"
        px = max(MIN_FONT_PX, int(round(body_px * ROLE_SCALE[t.role])))
        f = font(px, mono=mono)
        if mono:
            while px > MIN_FONT_PX and max(f.getlength(s) for s in t.text.split("\n")) > max_w:
                px -= 1
                f = font(px, mono=True)
            lines = [
                s if f.getlength(s) <= max_w else _ellipsis(s, f, max_w) for s in t.text.split("\n")
            ]
        else:
            lines = _wrap(t.text, f, max_w)
        if i and t.role in ("heading", "title"):
            y += 0.6 * px
        elif i:
            y += 0.25 * px
        line_h = 1.3 * px
        block_w = max((f.getlength(s) for s in lines), default=0.0)
        for line in lines:
            w = block_w if mono else f.getlength(line)
            rows.append((line, y, line_h, px, t.role, mono, t.align, w))
            y += line_h
    return rows


def draw_card(
    width: int,
    height: int,
    texts: Sequence[CardText],
    background_rgb: RGB = (24, 28, 36),
    body_px: float | None = None,
) -> np.ndarray:
    """An (height, width, 3) uint8 card with ``texts`` laid out by :func:`layout_card`."""
    if width < 16 or height < 16:
        raise UserError(f"a card needs at least 16x16 px, got {width}x{height}")
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), background_rgb)
    draw = ImageDraw.Draw(image)
    for line in layout_card(width, height, texts, body_px):
        draw.text(
            (line.x, line.y),
            line.text,
            font=font(line.size_px, mono=line.mono),
            fill=ROLE_RGB[line.role],
            anchor="la",
        )
    return np.asarray(image).copy()


def title_card(
    width: int,
    height: int,
    title: str,
    lines: Sequence[str | CardText] = (),
    background_rgb: RGB = (24, 28, 36),
) -> np.ndarray:
    """An (height, width, 3) uint8 card: ``title`` large and centred, ``lines`` below it (plain
    strings are centred body text); every text wrapped and shrunk to fit the frame."""
    texts = [CardText(title, "title")] + [
        t if isinstance(t, CardText) else CardText(t) for t in lines
    ]
    return draw_card(width, height, texts, background_rgb)


def table_text(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A monospaced text table: columns padded to their widest cell, the first left-aligned,
    the others right-aligned, a rule under the header."""
    cols = [list(c) for c in zip(header, *rows, strict=True)] if rows else [[h] for h in header]
    widths = [max(len(s) for s in c) for c in cols]

    def fmt(cells: Sequence[str]) -> str:
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([fmt(header), rule, *(fmt(r) for r in rows)])
