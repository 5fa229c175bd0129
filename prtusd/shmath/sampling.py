"""Deterministic sample patterns: a counter-based RNG and stratified directions.

Determinism (docs/conventions.md): a texel's rays depend only on ``(seed, prim key,
texel index, sample index)``, never on tiles, threads or shards. The RNG is a
counter-based hash (SplitMix64's finalizer, Steele et al., "Fast splittable
pseudorandom number generators", OOPSLA 2014): ``hash(key)`` is a pure
function, so any texel can be sampled on any worker.

Per texel the ``N`` sample points are a 2-D Hammersley set
``(i/N, radical_inverse_2(i))`` (a (0, m, 2)-net when N is a power of two)
with a per-texel Cranley–Patterson rotation ``(u + s) mod 1`` drawn from the
hash, which keeps the stratification and makes the texels' estimates
independent. They map to cosine-weighted directions (Malley's method: a
uniform disk point lifted to the hemisphere, pdf ``cos θ / π``) about the
texel's normal, in the orthonormal frame of Duff et al., "Building an
Orthonormal Basis, Revisited", JCGT 6(1), 2017.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finalizer on uint64 arrays (wrapping arithmetic)."""
    x = np.asarray(x, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def string_key(text: str) -> int:
    """A stable 64-bit key for a string (the bake's prim key hashes the prim's topology): first 8 bytes of SHA-256."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def hash_key(seed: int, prim_key: int, texels: np.ndarray, stream: int = 0) -> np.ndarray:
    """(n,) uint64 hashes of ``(seed, prim_key, texel, stream)``."""
    base = mix64(np.uint64(seed & 0xFFFFFFFFFFFFFFFF) ^ mix64(np.uint64(prim_key)))
    base = mix64(base ^ np.uint64(stream))
    return mix64(base ^ np.asarray(texels, dtype=np.uint64))


def to_unit(h: np.ndarray) -> np.ndarray:
    """uint64 hashes → float64 uniforms in [0, 1) from their top 53 bits."""
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def radical_inverse2(i: np.ndarray) -> np.ndarray:
    """Van der Corput sequence in base 2 for uint32 indices."""
    b = np.asarray(i, dtype=np.uint32)
    b = ((b << np.uint32(16)) | (b >> np.uint32(16)))
    b = ((b & np.uint32(0x55555555)) << np.uint32(1)) | ((b & np.uint32(0xAAAAAAAA)) >> np.uint32(1))
    b = ((b & np.uint32(0x33333333)) << np.uint32(2)) | ((b & np.uint32(0xCCCCCCCC)) >> np.uint32(2))
    b = ((b & np.uint32(0x0F0F0F0F)) << np.uint32(4)) | ((b & np.uint32(0xF0F0F0F0)) >> np.uint32(4))
    b = ((b & np.uint32(0x00FF00FF)) << np.uint32(8)) | ((b & np.uint32(0xFF00FF00)) >> np.uint32(8))
    return b.astype(np.float64) * (1.0 / 4294967296.0)


def hammersley(n: int) -> np.ndarray:
    """(n, 2) float64 Hammersley points in [0, 1)²."""
    i = np.arange(n, dtype=np.uint32)
    return np.stack([(i.astype(np.float64) + 0.5) / n, radical_inverse2(i)], axis=1)


def texel_points(n: int, seed: int, prim_key: int, texels: np.ndarray) -> np.ndarray:
    """(t, n, 2) float64 rotated Hammersley points for each texel index."""
    base = hammersley(n)
    shift = np.stack([to_unit(hash_key(seed, prim_key, texels, 1)),
                      to_unit(hash_key(seed, prim_key, texels, 2))], axis=1)
    pts = base[None, :, :] + shift[:, None, :]
    return pts - np.floor(pts)


#: Duff's frame branches on the sign of n_z; normals within this of n_z = 0 take the n_z ≥ 0 branch, so
#: the float rounding of a rotated normal (an axis-aligned face: n_z exactly 0, or ±1e-9) picks the
#: same tangent frame, hence the same ray pattern (transfer stored in the prim's frame, docs/conventions.md).
FRAME_BRANCH_TOLERANCE = 1e-6


def orthonormal_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent and bitangent for unit normals, (t, 3) each (Duff et al. 2017; branch at
    ``n_z ≥ −FRAME_BRANCH_TOLERANCE``)."""
    n = np.asarray(normals, dtype=np.float64)
    sign = np.where(n[:, 2] >= -FRAME_BRANCH_TOLERANCE, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    s = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, s


def cosine_directions(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Cosine-weighted directions (t, n, 3) float32 about unit ``normals`` (t, 3).

    ``points`` (t, n, 2) in [0, 1)²: radius √u₀, angle 2πu₁ on the unit disk,
    lifted to the hemisphere (Malley's method), pdf cos θ / π.
    """
    r = np.sqrt(points[..., 0])
    phi = 2.0 * np.pi * points[..., 1]
    x = r * np.cos(phi)
    y = r * np.sin(phi)
    z = np.sqrt(np.maximum(0.0, 1.0 - points[..., 0]))
    t, s = orthonormal_frames(normals)
    d = (x[..., None] * t[:, None, :] + y[..., None] * s[:, None, :]
         + z[..., None] * np.asarray(normals, dtype=np.float64)[:, None, :])
    return d.astype(np.float32)


def _pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    base = hammersley(n)
    phi = 2.0 * np.pi * base[:, 1]
    return base[:, 0].astype(np.float32), np.cos(phi).astype(np.float32), np.sin(phi).astype(np.float32)


_PATTERNS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def base_pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unrotated pattern of :func:`texel_directions`: (n,) float32 ``u₀``, ``cos φ``, ``sin φ`` (cached)."""
    if n not in _PATTERNS:
        _PATTERNS[n] = _pattern(n)
    return _PATTERNS[n]


def texel_directions(n: int, seed: int, prim_key: int, texels: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(t, n, 3) float32 cosine-weighted ray directions of each texel.

    Equal (to float32 rounding) to ``cosine_directions(texel_points(...),
    normals)`` but about 10× faster, which the bake needs to keep up with
    Embree: the Cranley–Patterson shift of the azimuth coordinate is a
    rotation of the texel's tangent frame (φ + 2πs), applied once per texel,
    and the azimuth's cosines and sines of the base pattern are computed once
    per sample count. Only the radial shift, two square roots and a 3×3
    frame product remain per ray.
    """
    u0, cphi, sphi = base_pattern(n)
    normals = np.asarray(normals, dtype=np.float64)
    s0 = to_unit(hash_key(seed, prim_key, texels, 1)).astype(np.float32)
    alpha = 2.0 * np.pi * to_unit(hash_key(seed, prim_key, texels, 2))
    ca, sa = np.cos(alpha)[:, None], np.sin(alpha)[:, None]
    t, s = orthonormal_frames(normals)
    frame = np.stack([ca * t + sa * s, ca * s - sa * t, normals], axis=1).astype(np.float32)  # (t, 3, 3)
    u = u0[None, :] + s0[:, None]
    u -= (u >= 1.0).astype(np.float32)
    local = np.empty(u.shape + (3,), dtype=np.float32)
    r = np.sqrt(u)
    np.multiply(r, cphi[None, :], out=local[..., 0])
    np.multiply(r, sphi[None, :], out=local[..., 1])
    np.sqrt(np.maximum(1.0 - u, 0.0), out=local[..., 2])
    return np.matmul(local, frame)


def uniform_sphere(u: np.ndarray) -> np.ndarray:
    """(N, 2) uniforms → (N, 3) directions uniform on the sphere (pdf 1/(4π))."""
    u = np.asarray(u, dtype=np.float64)
    z = 1.0 - 2.0 * u[:, 0]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
