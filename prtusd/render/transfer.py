"""CPU side of shading data: light SH, unshadowed transfer, bilinear fetches.

Conventions
-----------
- SH as in :mod:`prtusd.sh` (index ``l(l+1)+m``, +Z polar, no
  Condon–Shortley phase); the GLSL of ``glsl/sh.glsl`` evaluates the same
  basis.
- Light: ``L = scale · project_latlong(image, to_world, B)``, (k, 3) RGB,
  world space; a dome without an image is the constant radiance ``scale``,
  ``L_0 = √(4π)·scale``.
- Transfer textures are given in image row order (row 0 = top = v ≈ 1, as
  :func:`prtusd.textures.read_sh_texture` returns them) and uploaded
  *bottom-up* (:func:`gl_rows`), so GL's t = 0 is the image's bottom row and
  the USD ``st`` convention ((0, 0) = lower-left) holds without a flip in
  the shaders.
- :func:`sample_bilinear` reproduces GL's ``LINEAR`` filter with
  ``CLAMP_TO_EDGE`` on that bottom-up layout (texel centres at
  ``(i + ½)/W``), so per-vertex shading fetches what a fragment at the
  vertex's UV would.
- Inter-reflection vectors T1 ``(…, k, 3)`` (per unit light scale) are packed
  by :func:`pack_interreflection` into the RGBA layers of
  ``glsl/interreflection.glsl``: one layer ``(T1_00 R, G, B, 0)`` for
  ``method="diffuse"``; ``3·⌈k/4⌉`` layers, channel-major (layer
  ``c·⌈k/4⌉ + j`` = coefficients ``4j … 4j+3`` of channel c), for TP/TPFL.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from .. import sh
from ..scene import DomeLight


def light_coefficients(dome: DomeLight, bands: int) -> np.ndarray:
    """(k, 3) float64 SH of the dome's radiance in world space, scale applied."""
    scale = np.broadcast_to(np.asarray(dome.scale, dtype=np.float64), (3,))
    k = bands * bands
    if dome.image is None:
        out = np.zeros((k, 3))
        out[0] = math.sqrt(4.0 * math.pi) * scale
        return out
    image = np.asarray(dome.image, dtype=np.float64)
    if image.ndim == 2:
        image = image[..., None]
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    coeffs = sh.project_latlong(image[..., :3], np.asarray(dome.to_world, dtype=np.float64), bands)
    return coeffs * scale[None, :]


def dome_key(dome: DomeLight, bands: int) -> str:
    """A digest of what :func:`light_coefficients` reads (to re-project only on change)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(str(bands).encode())
    h.update(np.ascontiguousarray(dome.scale, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(dome.to_world, dtype=np.float64).tobytes())
    if dome.image is not None:
        img = np.ascontiguousarray(dome.image)
        h.update(str(img.shape).encode())
        h.update(img.tobytes())
    return h.hexdigest()


def cosine_zonal_factors(bands: int) -> np.ndarray:
    """(B,) float32 ``√(4π/(2l+1))·z_l`` of the clamped cosine (``u_cosine_zonal``)."""
    l = np.arange(bands)
    return (np.sqrt(4.0 * np.pi / (2 * l + 1)) * sh.clamped_cosine_zonal(bands)).astype(np.float32)


def unshadowed_transfer(normals: np.ndarray, bands: int) -> np.ndarray:
    """(N, k) float32 transfer of an unoccluded surface: the clamped cosine rotated to n."""
    n = np.asarray(normals, dtype=np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    return sh.rotate_zonal(sh.clamped_cosine_zonal(bands), n, dtype=np.float64).astype(np.float32)


def gl_rows(image_rows: np.ndarray) -> np.ndarray:
    """Image row order (row 0 = top) → GL upload order (row 0 = bottom, t ≈ 0)."""
    return np.ascontiguousarray(np.asarray(image_rows)[::-1])


def sample_bilinear(image_rows: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear fetch of a texture at USD ``st`` coordinates, as GL's LINEAR + CLAMP_TO_EDGE.

    Parameters
    ----------
    image_rows : (H, W, C) array
        Texture in image row order (row 0 = top).
    uv : (N, 2) array
        ``(u, v)`` with (0, 0) the lower-left corner of the image.

    Returns
    -------
    (N, C) float32
    """
    tex = np.asarray(image_rows)[::-1]  # bottom-up: row j has centre t = (j + ½)/H
    h, w = tex.shape[:2]
    uv = np.asarray(uv, dtype=np.float64)
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    t = tex.astype(np.float64, copy=False)
    top = (1 - fx) * t[yb, xa] + fx * t[yb, xb]
    bottom = (1 - fx) * t[ya, xa] + fx * t[ya, xb]
    return ((1 - fy) * bottom + fy * top).astype(np.float32)


def fit_coefficients(data: np.ndarray, k: int) -> np.ndarray:
    """Zero-pad or truncate the last axis of ``data`` to ``k`` coefficients."""
    have = data.shape[-1]
    if have == k:
        return data
    if have > k:
        return data[..., :k]
    pad = np.zeros(data.shape[:-1] + (k - have,), dtype=data.dtype)
    return np.concatenate([data, pad], axis=-1)


def interreflection_layers(k: int, method: str) -> int:
    """RGBA layers of one packed T1 vector (``T1_LAYERS`` of glsl/common.glsl)."""
    return 1 if method == "diffuse" else 3 * ((k + 3) // 4)


def pack_interreflection(t1: np.ndarray, k: int, method: str) -> np.ndarray:
    """T1 ``(…, k', 3)`` → ``(…, 4·layers)`` float32 in the layout of glsl/interreflection.glsl.

    Parameters
    ----------
    t1 : (..., k', 3) array
        Inter-reflection coefficients per colour channel; zero-padded or
        truncated to ``k`` coefficients.
    k : int
        Coefficients of the shaders (B²).
    method : {"diffuse", "tp", "tpfl"}
        ``diffuse`` keeps T1_00 alone (module docs).

    Returns
    -------
    (..., 4·layers) float32
        Layer j is ``out[..., 4j:4j+4]``.
    """
    t1 = np.asarray(t1, dtype=np.float32)
    lead = t1.shape[:-2]
    if method == "diffuse":
        out = np.zeros(lead + (4,), dtype=np.float32)
        out[..., :3] = t1[..., 0, :]
        return out
    vec4s = (k + 3) // 4
    per_channel = fit_coefficients(np.swapaxes(t1, -1, -2), k)          # (..., 3, k)
    out = np.zeros(lead + (3, 4 * vec4s), dtype=np.float32)
    out[..., :k] = per_channel
    return out.reshape(lead + (12 * vec4s,))
