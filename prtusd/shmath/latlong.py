"""The UsdLux DomeLight latlong convention: the one home of the direction ↔ image mapping.

In the light frame the image centre looks toward +Z, ``u = 0.25`` toward +X
and the top row (row 0 as images are stored) toward +Y.
:func:`latlong_directions` maps texel centres to directions,
:func:`latlong_uv` is the inverse (direction → continuous ``(u, v)``, v = 0
at the top); :func:`latlong_texel` (nearest texel), :func:`latlong_bilinear`
(the background's filtered lookup) and :func:`project_latlong` (SH
projection) build on them. ``latlong_st`` in ``glsl/common.glsl`` is the GLSL
twin of :func:`latlong_uv` (tests/test_conventions.py compares them).
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath.sh import check_bands, eval_basis
from prtusd.shmath.texlookup import bilinear
from prtusd.shmath.vec import unit

# --------------------------------------------------------------------------
# latlong environments


def latlong_directions(height: int, width: int) -> np.ndarray:
    r"""Light-frame directions of latlong texel centres (UsdLux convention).

    Texel (row r, column c): u = (c + ½)/W, θ_y = π(r + ½)/H measured from
    +Y, direction :math:`(\sin\theta_y\sin 2\pi u,\ \cos\theta_y,\
    -\sin\theta_y\cos 2\pi u)`: u = ½ looks toward +Z (image centre),
    u = ¼ toward +X, row 0 toward +Y. Row 0 is the top row as images are
    stored (OpenImageIO order).

    Returns
    -------
    (H, W, 3) float64
    """
    theta = np.pi * (np.arange(height) + 0.5) / height
    u = (np.arange(width) + 0.5) / width
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    sp, cp = np.sin(2 * np.pi * u)[None, :], np.cos(2 * np.pi * u)[None, :]
    return np.stack(np.broadcast_arrays(st * sp, ct, -st * cp), axis=-1)


def latlong_solid_angles(height: int, width: int) -> np.ndarray:
    r"""Exact solid angle of one texel in each latlong row.

    :math:`\Delta\varphi\,(\cos\theta_{top} - \cos\theta_{bottom})` with
    Δφ = 2π/W and row r spanning θ_y ∈ [πr/H, π(r+1)/H]; the W·Σ over rows
    is 4π to rounding.

    Returns
    -------
    (H,) float64
    """
    edges = np.cos(np.pi * np.arange(height + 1) / height)
    return (2.0 * np.pi / width) * (edges[:-1] - edges[1:])


def project_latlong(image: np.ndarray, to_world: np.ndarray, bands: int,
                    rows_per_chunk: int | None = None) -> np.ndarray:
    """World-space SH projection of a latlong environment.

    ``coeffs = Σ_texels image · y(to_world @ d) · Ω`` with the directions of
    :func:`latlong_directions` and the exact per-texel solid angles of
    :func:`latlong_solid_angles` (a constant image gives √(4π)·c in
    coefficient 0 to rounding). Computed in float64.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array
        Radiance, row 0 the top row (+Y of the light frame). Must be finite.
    to_world : (3, 3) array
        Light frame → world rotation (``d_world = to_world @ d``). The mapped
        directions are renormalized, so a uniform scale is harmless;
        non-uniform scale would distort solid angles and is not compensated.
    bands : int
    rows_per_chunk : int, optional
        Rows evaluated at a time (memory bound); default keeps ~64k texels.

    Returns
    -------
    (B², ) or (B², C) float64
    """
    bands = check_bands(bands)
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise ValueError(f"latlong image must be (H, W) or (H, W, C), got {img.shape}.")
    if not np.all(np.isfinite(img)):
        raise ValueError("latlong image contains NaN or Inf values.")
    m = np.asarray(to_world, dtype=np.float64)
    if m.shape != (3, 3):
        raise ValueError(f"to_world must be (3, 3), got {m.shape}.")
    h, w = img.shape[:2]
    img3 = img.reshape(h, w, -1)
    omega = latlong_solid_angles(h, w)
    dirs_all = latlong_directions(h, w)
    k = bands * bands
    acc = np.zeros((k, img3.shape[2]), dtype=np.float64)
    step = rows_per_chunk or max(1, 65536 // max(w, 1))
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        d = unit(dirs_all[r0:r1].reshape(-1, 3) @ m.T)
        y = eval_basis(d, bands, np.float64)
        weighted = (img3[r0:r1].astype(np.float64) * omega[r0:r1, None, None]).reshape(-1, img3.shape[2])
        acc += y.T @ weighted
    return acc[:, 0] if img.ndim == 2 else acc


def latlong_uv(dirs_light: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Continuous latlong coordinates of light-frame directions (the inverse of :func:`latlong_directions`).

    The one direction → image mapping of the package: :func:`latlong_texel`,
    :func:`latlong_bilinear` and :meth:`prtusd.usd.light.DomeLight.radiance`
    build on it, and ``latlong_st`` in ``glsl/common.glsl`` is its GLSL twin
    (there ``t = 1 − v``: the image is uploaded bottom-up).

    :math:`u = (\pi - \operatorname{atan2}(x, z)) / 2\pi` (u = ½ toward +Z,
    u = ¼ toward +X), :math:`v = \arccos(y) / \pi` (v = 0 at the top row,
    +Y). Texel (row r, column c) covers ``u ∈ [c/W, (c+1)/W]``, ``v ∈ [r/H,
    (r+1)/H]``; in texel coordinates (centre of (r, c) at (c, r)) the point is
    ``(u·W − ½, v·H − ½)``.

    Parameters
    ----------
    dirs_light : (..., 3) array
        Unit directions in the light frame (not renormalized: ``arccos``
        reads ``y`` as ``cos θ_y``; see :func:`prtusd.shmath.vec.unit`).

    Returns
    -------
    u, v : (...) float64 each, in [0, 1]
    """
    d = np.asarray(dirs_light, dtype=np.float64)
    u = (math.pi - np.arctan2(d[..., 0], d[..., 2])) / (2.0 * math.pi)
    v = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / math.pi
    return u, v


def latlong_texel(dirs_light: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of the latlong texel that contains each light-frame direction.

    dirs_light : (N, 3) unit (:func:`latlong_uv`). Returns two (N,) int64 arrays.
    """
    u, v = latlong_uv(dirs_light)
    row = np.minimum((v * height).astype(np.int64), height - 1)
    col = np.floor(u * width).astype(np.int64) % width
    return row, col


def latlong_bilinear(image: np.ndarray, dirs_light: np.ndarray) -> np.ndarray:
    """Bilinear latlong lookup, as GL ``LINEAR`` with repeat in u and clamp to edge in v.

    What the renderer's background (``glsl/dome.frag``) fetches: the point
    :func:`latlong_uv` filtered by :func:`prtusd.shmath.texlookup.bilinear`.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array, row 0 the top row (+Y)
    dirs_light : (N, 3) unit light-frame directions

    Returns
    -------
    (N, C) float64
    """
    h, w = image.shape[:2]
    u, v = latlong_uv(dirs_light)
    return bilinear(image, u * w - 0.5, v * h - 0.5, wrap_x=True)
