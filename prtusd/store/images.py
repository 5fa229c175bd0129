"""Frames to files: frame numbering, EXR and PNG encoding, atomic writes.

Conventions
-----------
- Arrays are ``(H, W, C)`` float32 in image row order (row 0 = top), the
  order OpenImageIO writes.
- ``.exr``: linear float32 as rendered, no exposure, no tone curve (channels
  R, G, B, A for colour; Z for depth; N.x/N.y/N.z as X, Y, Z for normals;
  ``primId`` for prim ids, exact as float up to 2^24). Colour is
  premultiplied (associated) alpha, OpenEXR's convention.
- Alpha (:func:`file_color`, :data:`BACKGROUNDS`): a file's alpha says what
  was drawn, not what a mesh covers. ``dome`` and ``black`` backgrounds are
  drawn, so alpha is 1 everywhere (the sky or black shows in every viewer);
  ``transparent`` draws nothing behind the geometry, so alpha is the
  geometry's coverage and colour is the geometry's radiance alone.
- ``.png``: 8-bit sRGB. Colour is multiplied by ``2^exposure``, passed
  through the tone curve (``"none"``: clamp to [0, 1], the default, so a
  PNG shows the rendered radiance unchanged where it is below 1;
  ``"reinhard"``: ``x / (1 + x)`` per channel), then encoded with the sRGB
  transfer function (IEC 61966-2-1) and rounded (by an exact table lookup
  of the float32 value, :func:`_display_codes`). PNG stores straight
  (unassociated) alpha: where 0 < alpha < 1 the premultiplied colour is
  divided by alpha first (in linear radiance, before exposure and tone), and
  the file is written as unassociated so OpenImageIO leaves it alone;
  :func:`read_image` gives it back premultiplied, as OpenImageIO reads PNGs.
  Non-colour AOVs are
  visualized: depth as near = white → far = black over the finite range;
  normals as ``0.5 + 0.5·n``; prim ids as distinct colours (background
  black).
- Frame numbering: each run of ``#`` in the path is replaced by the frame
  number zero-padded to that many digits (``frame.####.png`` →
  ``frame.0012.png``); fractional frames keep their fraction
  (``0012.5``). A range of frames needs at least one ``#``.
- Files are written to a temporary name and renamed (:mod:`prtusd.core.output`), and
  carry no time stamps: the same frame gives the same bytes.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from prtusd.core.errors import PrtError
from prtusd.core.output import atomic_output
from prtusd.store.legend import Legend, draw_legend, ramp_colours
from prtusd.shmath.color import srgb_encode

TONE_CURVES = ("none", "reinhard")
BACKGROUNDS = ("dome", "black", "transparent")
"""What shows behind the geometry: the dome, opaque black, or nothing (alpha 0)."""
IMAGE_EXTENSIONS = (".exr", ".png")
#: zlib level and row filter (libpng's SUB) of PNGs: a 1080p frame in a third of the default's
#: (level 6, adaptive filters) time at the same size (benchmarks/frames.py; docs/performance.md).
PNG_LEVEL, PNG_FILTER = 4, 0x10
_HASHES = re.compile(r"#+")


def frame_path(pattern: str, frame: float | None) -> str:
    """``pattern`` with its ``#`` runs replaced by ``frame`` (see module docs)."""
    if not _HASHES.search(pattern):
        return pattern
    if frame is None:
        frame = 0
    whole = int(np.floor(frame))
    frac = float(frame) - whole

    def fill(m: re.Match) -> str:
        text = f"{whole:0{len(m.group(0))}d}" if whole >= 0 else f"-{-whole:0{len(m.group(0))}d}"
        if frac:
            text += f"{frac:.3f}".lstrip("0").rstrip("0")
        return text

    return _HASHES.sub(fill, pattern)


def check_output(pattern: str, frame_count: int) -> None:
    """PrtError unless ``pattern`` is an image path that can name ``frame_count`` frames."""
    ext = Path(pattern).suffix.lower()
    if ext not in IMAGE_EXTENSIONS:
        raise PrtError(f"cannot write {pattern}: the image must end in {' or '.join(IMAGE_EXTENSIONS)}")
    if frame_count > 1 and not _HASHES.search(Path(pattern).name):
        raise PrtError(f"{frame_count} frames need a frame number in the file name: put #### in {pattern}")


def file_color(color: np.ndarray, background: str) -> np.ndarray:
    """A colour frame (RGB + coverage alpha, the renderers' arrays) as files store it (module docs).

    ``dome``/``black``: alpha 1 everywhere (a copy); ``transparent``: as
    given (colour without background is already premultiplied by coverage).
    """
    if background not in BACKGROUNDS:
        raise PrtError(f"unknown background {background!r}; choose {', '.join(BACKGROUNDS)}")
    color = np.asarray(color, dtype=np.float32)
    if background == "transparent" or color.shape[-1] < 4:
        return color
    out = np.array(color, copy=True)
    out[..., 3] = 1.0
    return out


def tone_map(color: np.ndarray, exposure: float = 0.0, tone: str = "none") -> np.ndarray:
    """Linear radiance → display-linear [0, 1]: ``2^exposure`` then the tone curve."""
    if tone not in TONE_CURVES:
        raise PrtError(f"unknown tone curve {tone!r}; choose {', '.join(TONE_CURVES)}")
    x = np.asarray(color, dtype=np.float64) * (2.0 ** float(exposure))
    if tone == "reinhard":
        x = np.maximum(x, 0.0)
        x = x / (1.0 + x)
    return np.clip(x, 0.0, 1.0)


def _codes_exact(x: np.ndarray, exposure: float, tone: str) -> np.ndarray:
    """8-bit display codes of float32 radiance: the definition (module docs), evaluated in float64."""
    return np.rint(srgb_encode(tone_map(x, exposure, tone)) * 255.0).astype(np.uint8)


#: Buckets of :func:`_code_table`: a float32 is looked up by its top 17 bits (sign, exponent, 8 mantissa bits).
_BUCKET_SHIFT = 15


@functools.lru_cache(maxsize=8)
def _code_table(exposure: float, tone: str):
    """(first code, threshold) per bucket of float32 bit patterns, or None where a bucket holds two steps.

    :func:`_codes_exact` is monotone in its float32 input and non-negative
    float32 bit patterns are ordered as their values, so each bucket of
    2¹⁵ consecutive patterns starts at one code and steps at most once (the
    codes are ≥ 0.4% apart in value, a bucket spans < 0.4%): the step is
    found by bisection on the bit patterns, and a lookup gives exactly the
    definition's code. Negative values are code 0 and +inf 255 (clipped, as
    the definition); NaN, which has no code, 255 (0 with the sign bit).
    """
    buckets = 1 << (32 - _BUCKET_SHIFT)
    half = buckets // 2                                   # the non-negative patterns; the rest is negative
    start = (np.arange(half, dtype=np.uint64) << _BUCKET_SHIFT).astype(np.uint32)
    last = start + np.uint32((1 << _BUCKET_SHIFT) - 1)
    finite = (start >> np.uint32(23)) < 255               # exponent 255: inf and NaN
    start, last = start[finite], last[finite]

    def code(bits):
        return _codes_exact(bits.view(np.float32), exposure, tone).astype(np.int64)
    lo, hi = code(start), code(last)
    if (hi - lo > 1).any():
        return None
    below, above = start.copy(), last.copy()              # code(below) = lo, code(above) = hi where a step is
    for _ in range(_BUCKET_SHIFT):
        mid = below + (above - below) // np.uint32(2)
        up = code(mid) > lo
        above = np.where(up, mid, above)
        below = np.where(up, below, mid)
    threshold = np.where(hi > lo, above.view(np.float32), np.float32(np.nan)).astype(np.float32)
    first = np.zeros(buckets, np.uint8)
    steps = np.full(buckets, np.nan, np.float32)          # NaN: no step (every comparison is false)
    first[: len(lo)], steps[: len(lo)] = lo, threshold
    first[len(lo): half] = _codes_exact(np.array([np.finfo(np.float32).max], np.float32), exposure, tone)[0]
    return first, steps


def _display_codes(rgb: np.ndarray, exposure: float, tone: str) -> np.ndarray:
    """:func:`_codes_exact` of float32 ``rgb`` by table lookup (the same bytes, a fraction of the time)."""
    table = _code_table(exposure, tone) if np.isfinite(exposure) else None
    if table is None or rgb.size < 4096:
        return _codes_exact(rgb, exposure, tone)
    first, steps = table
    bucket = np.ascontiguousarray(rgb).view(np.uint32) >> np.uint32(_BUCKET_SHIFT)
    return first[bucket] + (rgb >= steps[bucket]).astype(np.uint8)


def display_8bit(image: np.ndarray, aov: str = "color", exposure: float = 0.0, tone: str = "none") -> np.ndarray:
    """(H, W, C) AOV → (H, W, 3 or 4) uint8 for a PNG (see the module docs)."""
    image = np.asarray(image, dtype=np.float32)
    if aov == "color":
        rgb = image[..., :3]
        out = []
        if image.shape[-1] > 3:
            alpha = np.clip(image[..., 3:4], 0.0, 1.0)
            partial = (alpha > 0) & (alpha < 1)
            if partial.any():
                rgb = np.where(partial, rgb / np.where(partial, alpha, 1.0), rgb)   # straight alpha
            out.append(alpha)
        out = [np.full(a.shape, 255, np.uint8) if (a == 1.0).all() else np.rint(a.astype(np.float64) * 255.0)
               .astype(np.uint8) for a in out]                  # opaque (dome, black): no arithmetic
        out.insert(0, _display_codes(np.asarray(rgb, np.float32), float(exposure), tone))
        return np.concatenate(out, axis=-1) if len(out) > 1 else out[0]
    if aov == "depth":
        z = image[..., 0].astype(np.float64)
        finite = np.isfinite(z)
        vis = np.zeros_like(z)
        if finite.any():
            lo, hi = z[finite].min(), z[finite].max()
            span = hi - lo if hi > lo else 1.0
            vis[finite] = 1.0 - 0.8 * (z[finite] - lo) / span
        return np.rint(np.repeat(vis[..., None], 3, axis=-1) * 255.0).astype(np.uint8)
    if aov == "normal":
        n = image[..., :3].astype(np.float64)
        covered = np.linalg.norm(n, axis=-1, keepdims=True) > 0
        return np.rint(np.where(covered, 0.5 + 0.5 * n, 0.0) * 255.0).astype(np.uint8)
    if aov == "ao":
        return np.rint(np.repeat(srgb_encode(np.clip(image[..., :1], 0.0, 1.0)), 3, axis=-1) * 255.0).astype(np.uint8)
    if aov == "charts":                                    # each chart number its own colour (as primId)
        ids = np.rint(image[..., 0]).astype(np.int64)
        h = (ids * 2654435761) & 0xFFFFFF
        rgb = np.stack([(h >> 16) & 255, (h >> 8) & 255, h & 255], axis=-1) // 2 + 96
        if image.shape[-1] > 1:                            # the texel grid's weight darkens the colour
            rgb = rgb * (1.0 - 0.6 * np.clip(image[..., 1:2], 0.0, 1.0))
        return np.where((ids[..., None] > 0), np.rint(rgb), 0).astype(np.uint8)
    if aov in ("density", "error"):                        # heat ramp from 0 to the frame's largest value
        d = np.asarray(image[..., 0], np.float64)
        top = float(d.max()) if (d > 0).any() else 1.0
        ramp = ramp_colours(d / top, "heat")
        return np.rint(np.where(d[..., None] > 0, srgb_encode(ramp), 0.0) * 255.0).astype(np.uint8)
    if aov in DEBUG_PALETTES:
        palette = np.asarray(DEBUG_PALETTES[aov], np.float64)
        code = np.clip(np.rint(image[..., 0]).astype(np.int64), 0, len(palette) - 1)
        rgb = np.where((image[..., :1] < 0), 0.0, palette[code])           # −1: no prim (background)
        return np.rint(srgb_encode(rgb) * 255.0).astype(np.uint8)
    if aov == "primId":
        ids = image[..., 0].astype(np.int64)
        h = (ids * 2654435761) & 0xFFFFFF
        rgb = np.stack([(h >> 16) & 255, (h >> 8) & 255, h & 255], axis=-1)
        rgb = (rgb // 2 + 96).astype(np.uint8)
        rgb[ids < 0] = 0
        return rgb
    raise PrtError(f"unknown AOV {aov!r}")


#: Linear colours of the per-mesh debug views' values (prtusd/render/debugviews.py): ``bands`` 0…8 (0, no
#: texture, grey; then blue to red), ``stale`` 0 fresh green, 1 stale red, 2 unbaked grey.
DEBUG_PALETTES = {
    "bands": [(0.2, 0.2, 0.2), (0.05, 0.05, 0.6), (0.0, 0.25, 0.9), (0.0, 0.6, 0.8), (0.1, 0.7, 0.2),
              (0.7, 0.7, 0.0), (0.9, 0.4, 0.0), (0.85, 0.1, 0.05), (0.6, 0.0, 0.4)],
    "stale": [(0.1, 0.6, 0.1), (0.8, 0.05, 0.05), (0.25, 0.25, 0.25)],
}

_EXR_CHANNELS = {
    "color": ["R", "G", "B", "A"],
    "depth": ["Z"],
    "normal": ["X", "Y", "Z"],
    "primId": ["primId"],
    "ao": ["ao"], "bands": ["bands"], "stale": ["stale"], "charts": ["charts", "grid"], "density": ["density"],
    "error": ["error"],
}


#: The legend titles of the heat-mapped AOVs' PNGs (:mod:`prtusd.store.legend`; the ramp runs from 0).
RAMP_TITLES = {"density": "texels / world unit", "error": "max over RGB of |Lo - ref|, linear"}


def ramp_legend(image: np.ndarray, aov: str, marks=()) -> Legend:
    """The legend of a heat-mapped AOV's PNG: 0 to the frame's largest value (what :func:`display_8bit` maps)."""
    d = np.asarray(image[..., 0], np.float64)
    top = float(d.max()) if (d > 0).any() else 1.0
    return Legend(RAMP_TITLES[aov], 0.0, top, "heat", tuple(float(m) for m in marks))


def write_image(path: str | os.PathLike, image: np.ndarray, aov: str = "color",
                exposure: float = 0.0, tone: str = "none", half: bool = False,
                legend: Legend | None = None) -> Path:
    """Write one AOV image atomically.

    Parameters
    ----------
    path : path
        ``.exr`` (linear float32, or float16 with ``half``) or ``.png`` (8-bit, see the module docs).
    image : (H, W, C) float32
        Row 0 is the top of the image.
    aov : {"color", "depth", "normal", "primId"}
    exposure : float
        Stops, PNG only.
    tone : {"none", "reinhard"}
        PNG only.
    legend : Legend, optional
        PNG only: drawn into the picture (:mod:`prtusd.store.legend`); a
        ``density`` or ``error`` PNG gets :func:`ramp_legend` without one.

    Returns
    -------
    Path
    """
    path = Path(path)
    ext = path.suffix.lower()
    image = np.ascontiguousarray(image, dtype=np.float32)
    if ext == ".exr":
        pixels = image
        names = _EXR_CHANNELS[aov][: pixels.shape[-1]]
        spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], "half" if half else "float")
        spec.channelnames = tuple(names)
        if aov == "color" and pixels.shape[2] == 4:
            spec.alpha_channel = 3
        spec.attribute("compression", "zip")
    elif ext == ".png":
        pixels = display_8bit(image, aov, exposure, tone)
        if legend is None and aov in RAMP_TITLES:
            legend = ramp_legend(image, aov)
        if legend is not None:
            pixels = draw_legend(pixels, legend)
        spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], "uint8")
        spec.attribute("oiio:ColorSpace", "sRGB")
        spec.attribute("oiio:UnassociatedAlpha", 1)   # display_8bit already un-premultiplied
        spec.attribute("png:compressionLevel", PNG_LEVEL)
        spec.attribute("png:filter", PNG_FILTER)
    else:
        raise PrtError(f"cannot write {path}: the image must end in {' or '.join(IMAGE_EXTENSIONS)}")
    # An empty DateTime stops OpenImageIO from stamping the current time (EXR capDate): same frame, same bytes.
    spec.attribute("DateTime", "")
    with atomic_output(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise PrtError(f"cannot write {path}: {oiio.geterror().strip()}")
        try:
            if not out.write_image(pixels):
                raise PrtError(f"cannot write {path}: {out.geterror().strip()}")
        finally:
            out.close()
    return path


def read_image(path: str | os.PathLike) -> np.ndarray:
    """(H, W, C) float32 pixels of an image file (row 0 = top; PNG as stored, 0..1)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise PrtError(f"image {path} does not exist")
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise PrtError(f"cannot read image {path}: {buf.geterror().strip()}")
    pixels = buf.get_pixels(oiio.FLOAT)
    if pixels is None:
        raise PrtError(f"cannot read image {path}: {buf.geterror().strip()}")
    return np.asarray(pixels, dtype=np.float32).reshape(buf.spec().height, buf.spec().width, -1)
