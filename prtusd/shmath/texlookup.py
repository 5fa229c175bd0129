"""Bilinear texture lookups on the CPU, the GL ``LINEAR`` filter in numpy.

Images are (H, W, C) arrays in image row order (row 0 is the top, as
OpenImageIO reads them). Lookups take continuous *texel coordinates*
``(x, y)``: texel (row r, column c) has its centre at ``(c, r)``, so
``x = u·W − ½`` and, for USD ``st`` whose (0, 0) is the lower-left of the
image, ``y = (1 − t)·H − ½`` (:func:`st_to_texel`). Each axis either wraps
(``repeat``) or clamps to the edge texel (``CLAMP_TO_EDGE``).

One implementation (:func:`bilinear`; :func:`sample_st` for ``st``) serves
the material textures (:func:`prtusd.usd.material.sample_albedo`), the
environment's background (:func:`prtusd.shmath.latlong.latlong_bilinear`),
the T0 fetch at secondary hits (:mod:`prtusd.bake.interreflection`) and the
renderer's per-vertex fetch, so their filters cannot drift apart.
"""

from __future__ import annotations

import numpy as np


def st_to_texel(st: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """USD texture coordinates (N, 2) → texel coordinates ``(x, y)`` (N,) each."""
    st = np.asarray(st, dtype=np.float64)
    return st[:, 0] * width - 0.5, (1.0 - st[:, 1]) * height - 0.5


def _index(i: np.ndarray, size: int, wrap: bool) -> np.ndarray:
    return np.mod(i, size) if wrap else np.clip(i, 0, size - 1)


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray, *, wrap_x: bool = False,
             wrap_y: bool = False) -> np.ndarray:
    """Bilinear samples of ``image`` at texel coordinates.

    Parameters
    ----------
    image : (H, W) or (H, W, ...) array, rows top-first
    x, y : (N,) float arrays, texel coordinates (centre of texel (r, c) at (c, r))
    wrap_x, wrap_y : bool
        Repeat along that axis instead of clamping to the edge.

    Returns
    -------
    (N, C) float64, C the product of the trailing dimensions (1 for 2-D images).
    """
    h, w = image.shape[:2]
    tex = image.reshape(h, w, -1)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    xa, xb = _index(x0, w, wrap_x), _index(x0 + 1, w, wrap_x)
    ya, yb = _index(y0, h, wrap_y), _index(y0 + 1, h, wrap_y)

    def at(r, c):
        return tex[r, c].astype(np.float64, copy=False)

    top = (1.0 - fx) * at(ya, xa) + fx * at(ya, xb)
    bottom = (1.0 - fx) * at(yb, xa) + fx * at(yb, xb)
    return (1.0 - fy) * top + fy * bottom


def sample_st(image: np.ndarray, st: np.ndarray, *, wrap_s: bool = False, wrap_t: bool = False) -> np.ndarray:
    """Bilinear lookup at USD ``st``: what GL's ``texture()`` returns with ``LINEAR``.

    The one st-space lookup: the renderer's per-vertex transfer fetch, the
    T0 fetch at secondary hits of the T1 bake and the diffuseColor texture
    sampling all call it. The GL side uploads the same image bottom-up
    (:func:`prtusd.render.packing.gl_rows`), so a shader's ``texture(tex,
    st)`` filters the same four texels with the same weights.

    Parameters
    ----------
    image : (H, W) or (H, W, ...) array
        Image row order (row 0 = top, t ≈ 1).
    st : (N, 2) array
        ``(s, t)`` with (0, 0) the lower-left corner of the image
        (:func:`st_to_texel`).
    wrap_s, wrap_t : bool
        Repeat along that axis (GL ``REPEAT``) instead of clamping to the edge
        texel (``CLAMP_TO_EDGE``).

    Returns
    -------
    (N, C) float64, C the product of the trailing dimensions.
    """
    h, w = image.shape[:2]
    x, y = st_to_texel(st, h, w)
    return bilinear(image, x, y, wrap_x=wrap_s, wrap_y=wrap_t)
