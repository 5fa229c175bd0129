"""Legends of the ramp PNGs: the colour ramp, its ends as numbers, the unit, and marked values.

A PNG of a heat-mapped view (``render --aov density`` or ``error``) or of an
AO map (``inspect --thumbnails``) says what its colours mean in the picture
itself: a dark box with the title and unit, the ramp from ``lo`` (left) to
``hi`` (right) as :func:`ramp_colours` draws the image, the two numbers
under its ends, and a white tick over the ramp at each of ``marks`` (the
density view marks the densities that ``prt:bake:decisions`` records, so a
colour in the frame can be held against what the bake aimed at).

The text is drawn by OpenImageIO (``ImageBufAlgo.render_text`` with the
fonts its wheels bundle), a dependency prtusd always has, so the legend
needs no matplotlib; an OpenImageIO built without FreeType cannot draw it
and the PNG is refused in one line naming that. A frame too small to hold
the box (under :data:`MIN_WIDTH` × :data:`MIN_HEIGHT` pixels) gets none.
The box is drawn over the image's bottom-left corner (a frame keeps its
size), or, with ``below``, in a strip appended under it (a thumbnail keeps
its texel-to-pixel mapping). Same inputs, same pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import OpenImageIO as oiio

from prtusd.core.errors import PrtError
from prtusd.shmath.color import srgb_encode

#: Height of the legend box in pixels, and the smallest image that gets one.
BOX_HEIGHT = 46
MIN_WIDTH, MIN_HEIGHT = 160, 2 * BOX_HEIGHT
#: Font size of the legend's text (pixels), its colour and the box's (display values).
FONT_SIZE = 12
TEXT, BOX = (1.0, 1.0, 1.0), (0.06, 0.06, 0.07)
#: Where the ramp bar lies in the box: rows, and the margin left and right (pixels).
BAR_ROWS, MARGIN = (18, 29), 8


def ramp_colours(t: np.ndarray, ramp: str) -> np.ndarray:
    """Linear RGB of the ramps for ``t`` in [0, 1]: ``heat`` (black, red, yellow, white-ish) or ``grey``."""
    t = np.clip(np.asarray(t, np.float64), 0.0, 1.0)[..., None]
    if ramp == "grey":
        return np.repeat(t, 3, axis=-1)
    return np.concatenate([np.clip(1.5 * t, 0, 1), np.clip(1.5 * t - 0.5, 0, 1),
                           np.clip(0.8 - 1.6 * abs(t - 0.3), 0, 1)], -1)


@dataclass(frozen=True)
class Legend:
    """What a legend says: ``title`` (with its unit), the ramp's ends, its colours, marked values."""

    title: str
    lo: float
    hi: float
    ramp: str = "heat"
    marks: tuple[float, ...] = ()
    below: bool = False


def _number(x: float) -> str:
    return f"{x:.3g}"


def _text(buf, x: int, y: int, text: str, align: str = "left") -> None:
    if not oiio.ImageBufAlgo.render_text(buf, x, y, text, FONT_SIZE, "", TEXT, align, "baseline"):
        raise PrtError("cannot draw the PNG's legend: this OpenImageIO draws no text (built without FreeType): "
                       f"{oiio.geterror().strip() or buf.geterror().strip()}; write an .exr instead")


def legend_box(legend: Legend, width: int) -> np.ndarray:
    """(BOX_HEIGHT, width, 3) uint8 display pixels of the legend (module docs)."""
    box = np.empty((BOX_HEIGHT, width, 3), np.float32)
    box[:] = BOX
    span = legend.hi - legend.lo
    x0, x1 = MARGIN, width - MARGIN
    t = (np.arange(x0, x1) - x0 + 0.5) / (x1 - x0)
    box[BAR_ROWS[0]:BAR_ROWS[1], x0:x1] = srgb_encode(ramp_colours(t, legend.ramp))[None]
    for mark in legend.marks:
        if span > 0 and legend.lo <= mark <= legend.hi:
            x = x0 + int(round((mark - legend.lo) / span * (x1 - x0 - 1)))
            box[BAR_ROWS[0] - 3:BAR_ROWS[1] + 3, max(x - 1, 0):x + 1] = TEXT
    buf = oiio.ImageBuf(np.ascontiguousarray(box))
    _text(buf, x0, 13, legend.title + ("  (ticks: decided)" if legend.marks else ""))
    _text(buf, x0, BOX_HEIGHT - 4, _number(legend.lo))
    _text(buf, x1, BOX_HEIGHT - 4, _number(legend.hi), "right")
    pixels = np.asarray(buf.get_pixels(oiio.FLOAT), np.float64).reshape(BOX_HEIGHT, width, 3)
    return np.rint(np.clip(pixels, 0.0, 1.0) * 255.0).astype(np.uint8)


def draw_legend(pixels: np.ndarray, legend: Legend) -> np.ndarray:
    """``pixels`` (H, W, 3 or 4 uint8) with the legend in its corner, or in a strip under it (``below``)."""
    h, w = pixels.shape[:2]
    if w < MIN_WIDTH or (h < MIN_HEIGHT and not legend.below):
        return pixels
    out = np.array(pixels, copy=True)
    if legend.below:
        strip = np.zeros((BOX_HEIGHT, w, out.shape[2]), np.uint8)
        if out.shape[2] == 4:
            strip[..., 3] = 255
        out = np.concatenate([out, strip], axis=0)
        h = out.shape[0]
        box_w, left, top = w, 0, h - BOX_HEIGHT
    else:
        box_w, left, top = min(w - 8, 240), 4, h - BOX_HEIGHT - 4
    out[top:top + BOX_HEIGHT, left:left + box_w, :3] = legend_box(legend, box_w)
    if out.shape[2] == 4:
        out[top:top + BOX_HEIGHT, left:left + box_w, 3] = 255
    return out
