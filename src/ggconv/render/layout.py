"""Layout of the pictures: image sizes, captions (PIL's built-in font, nothing downloaded), colour
bars, panels and the grid of panels."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..errors import GGConvError
from .colormap import ColumnStyle, apply_lut, colormap_lut

_MAX_PIXELS = 40_000_000
_MAX_PANELS_PER_ROW = 5


def parse_size(size: Any) -> tuple[int, int]:
    """``(W, H)``, ``"WxH"`` or a single int (square) -> validated ``(W, H)``.

    Args:
        size: a ``(width, height)`` pair, a string ``"WxH"`` (also ``"W*H"``, or ``"N"`` for a
            square), or one integer (a square).

    Returns:
        The width and height in pixels.

    Raises:
        GGConvError: the size does not parse, a side is below 8 pixels, or the image would hold
            more than 40,000,000 pixels.
    """
    if isinstance(size, str):
        parts = size.lower().replace("*", "x").split("x")
        try:
            size = tuple(int(p) for p in parts)
        except ValueError:
            raise GGConvError(f"bad size {size!r}; write it as WxH, e.g. 800x600") from None
        if len(size) == 1:
            size = (size[0], size[0])
    elif isinstance(size, (int, np.integer)):
        size = (int(size), int(size))
    try:
        w, h = (int(s) for s in size)
    except (TypeError, ValueError):
        raise GGConvError(f"bad size {size!r}; give (width, height)") from None
    if w < 8 or h < 8 or w * h > _MAX_PIXELS:
        raise GGConvError(
            f"image size {w}x{h} out of range (each side at least 8, at most {_MAX_PIXELS:,} pixels)"
        )
    return w, h


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)  # Pillow >= 10.1 with FreeType: scalable
    except (TypeError, OSError, ImportError):
        return ImageFont.load_default()


def caption_height(size: tuple[int, int]) -> int:
    """The height of a caption strip under a view of ``size``: 6% of its shorter side (at least 14) plus 6.

    Args:
        size: ``(width, height)`` of one view.

    Returns:
        The strip's height in pixels.
    """
    return int(max(14, round(min(size) * 0.06))) + 6


def draw_text_centered(image: np.ndarray, text: str, top: int, height: int) -> np.ndarray:
    """Write ``text`` in black, centred across ``image`` in the band of rows from ``top``, ``height`` high.

    The font is PIL's built-in one (nothing downloaded), sized to the band.

    Args:
        image: the (H, W, 3) uint8 image to write on (not changed).
        text: the text.
        top: the band's first row.
        height: the band's height in pixels.

    Returns:
        A new (H, W, 3) uint8 image with the text.
    """
    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    font = _font(max(10, height - 6))
    box = draw.textbbox((0, 0), text, font=font)
    w, h = box[2] - box[0], box[3] - box[1]
    x = max(0, (image.shape[1] - w) // 2) - box[0]
    y = top + max(0, (height - h) // 2) - box[1]
    draw.text((x, y), text, fill=(0, 0, 0), font=font)
    return np.asarray(img)


def _format_value(x: float) -> str:
    return f"{x:.3g}"


def colorbar_strip(width: int, height: int, colormap: str, style: ColumnStyle) -> np.ndarray:
    """A horizontal colour bar (half the width, at least 8 pixels) with its end values written beside it.

    Args:
        width: the strip's width in pixels.
        height: the strip's height in pixels (the bar takes half of it, at least 4).
        colormap: ``"sequential"`` draws viridis, the others ``bwr``.
        style: the column's range; ``lo`` is written left of the bar, ``hi`` right of it.

    Returns:
        The (height, width, 3) uint8 strip on a white background.
    """
    strip = np.full((height, width, 3), 255, np.uint8)
    bar_w = max(8, int(width * 0.5))
    x0 = (width - bar_w) // 2
    t = np.linspace(0.0, 1.0, bar_w)
    lut = colormap_lut("viridis" if colormap == "sequential" else "bwr")
    colors = np.rint(apply_lut(lut, t) * 255).astype(np.uint8)
    bar_h = max(4, height // 2)
    y0 = (height - bar_h) // 2
    strip[y0 : y0 + bar_h, x0 : x0 + bar_w] = colors[None]
    img = Image.fromarray(strip)
    draw = ImageDraw.Draw(img)
    font = _font(max(9, height - 8))
    for text, anchor_x, align in (
        (_format_value(style.lo), x0 - 4, "right"),
        (_format_value(style.hi), x0 + bar_w + 4, "left"),
    ):
        box = draw.textbbox((0, 0), text, font=font)
        w, h = box[2] - box[0], box[3] - box[1]
        x = anchor_x - w if align == "right" else anchor_x
        draw.text((x - box[0], (height - h) // 2 - box[1]), text, fill=(0, 0, 0), font=font)
    return np.asarray(img)


def grid(panels: list[np.ndarray], ncols: int) -> np.ndarray:
    """Panels of one size in a grid, row by row, on a white background.

    Args:
        panels: the (h, w, 3) uint8 panels, all the size of the first.
        ncols: panels per row.

    Returns:
        The (rows h, ncols w, 3) uint8 image; the last row's empty places stay white.
    """
    ph, pw = panels[0].shape[:2]
    nrows = math.ceil(len(panels) / ncols)
    out = np.full((nrows * ph, ncols * pw, 3), 255, np.uint8)
    for i, p in enumerate(panels):
        r, c = divmod(i, ncols)
        out[r * ph : (r + 1) * ph, c * pw : (c + 1) * pw] = p
    return out


def grid_columns(k: int) -> int:
    """How many of ``k`` panels go in one row: all of them up to 5, else as evenly as rows of at most 5 allow.

    Args:
        k: the number of panels.

    Returns:
        The number of columns of the grid.
    """
    if k <= _MAX_PANELS_PER_ROW:
        return k
    rows = math.ceil(k / _MAX_PANELS_PER_ROW)
    return math.ceil(k / rows)


def panel(
    views: list[np.ndarray], caption: str | None, size: tuple[int, int], colorbar: np.ndarray | None = None
) -> np.ndarray:
    """One panel: its views side by side, then its caption strip and its colour bar below.

    Args:
        views: the (H, W, 3) uint8 views, all of one height.
        caption: the caption, written under the views; None: no caption strip.
        size: ``(width, height)`` of one view (sets the caption strip's height).
        colorbar: a strip as wide as the views together (:func:`colorbar_strip`), put at the
            bottom; None (the default): none.

    Returns:
        The panel as an uint8 image.
    """
    body = np.concatenate(views, axis=1)
    parts = [body]
    if caption is not None:
        h = caption_height(size)
        strip = np.full((h, body.shape[1], 3), 255, np.uint8)
        parts.append(draw_text_centered(strip, str(caption), 0, h))
    if colorbar is not None:
        parts.append(colorbar)
    return np.concatenate(parts, axis=0)
