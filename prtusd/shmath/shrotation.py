"""Batches of SH rotations: the light rotated into thousands of prim frames per frame.

:func:`rotate_coefficients` gives ``rotation_matrix(R_n) @ coeffs`` for a
batch of rotations without forming the matrices one by one, and
:func:`band_rotation_matrices` the diagonal blocks of
:func:`prtusd.shmath.sh.rotation_matrix` band by band (the Ivanic–Ruedenberg
recurrence, vectorized over the batch). Conventions are
:mod:`prtusd.shmath.sh`'s: ``D(R)`` maps the coefficients of ``f`` to those
of ``f ∘ R⁻¹``; the renderer's prim-frame light ``L(R ω)`` is
``rotate_coefficients(L, Rᵀ)``.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath import sh

# Batches of rotations from this size on use the recurrence (its Python loop over m is
# fixed overhead; the quadrature is cheaper for a few rotations).
_RECURRENCE_BATCH = 32


def band_rotation_matrices(R: np.ndarray, bands: int) -> list[np.ndarray]:
    r"""The diagonal blocks of :func:`~prtusd.shmath.sh.rotation_matrix` for a batch of rotations, band by band.

    The Ivanic–Ruedenberg recurrence (J. Phys. Chem. 100, 1996; erratum 102,
    1998; as google/spherical-harmonics writes it for this basis), vectorized
    over the batch: band 1 is ``R`` with its axes in basis order (y, z, x),
    band l comes from band l-1 and band 1 through the u, v, w coefficients,
    one (N, 2l+1) row per m. Cost ``O(N·Σ(2l+1)²)``, a few ms for 10,000
    rotations at 5 bands. Proper rotations only (det +1: the recurrence
    starts from band 1); ``tests/test_render_frame.py`` holds every block to
    :func:`~prtusd.shmath.sh.rotation_matrix`'s convention-free quadrature.

    Parameters
    ----------
    R : (3, 3) or (N, 3, 3) array
        Proper rotations.
    bands : int

    Returns
    -------
    list of (N, 2l+1, 2l+1) float64, l = 0 … B-1
        ``D^{(l)}_{m'm}`` at ``[:, m'+l, m+l]``.
    """
    return [np.moveaxis(b, -1, 0) for b in _band_blocks(R, sh.check_bands(bands))]


def _band_blocks(R: np.ndarray, bands: int) -> list[np.ndarray]:
    """:func:`band_rotation_matrices` with the batch last: (2l+1, 2l+1, N) per band."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    n = R.shape[0]
    axes = [1, 2, 0]                                   # m = -1, 0, 1 ↔ y, z, x
    r1 = np.ascontiguousarray(np.moveaxis(R[:, axes][:, :, axes], 0, -1))    # (3, 3, N): the batch last
    blocks = [np.ones((1, 1, n)), r1]
    for l in range(2, bands):
        blocks.append(_next_band(blocks[-1], r1, l))
    return blocks[:bands]


def _next_band(prev: np.ndarray, r1: np.ndarray, l: int) -> np.ndarray:
    """Band l's (2l+1, 2l+1, N) block from band l-1's and band 1's (:func:`band_rotation_matrices`)."""
    n, size = prev.shape[-1], 2 * l + 1
    cache: dict[tuple[int, int], np.ndarray] = {}

    def p(i: int, a: int) -> np.ndarray:            # P(i, a, b) for b = -l … l, (2l+1, N)
        if (i, a) not in cache:
            row = prev[a + l - 1]
            lo, mid, hi = r1[i + 1, 0], r1[i + 1, 1], r1[i + 1, 2]
            out = np.empty((size, n))
            np.multiply(mid, row, out=out[1:-1])
            out[-1] = hi * row[-1] - lo * row[0]
            out[0] = hi * row[0] + lo * row[-1]
            cache[(i, a)] = out
        return cache[(i, a)]

    nn = np.arange(-l, l + 1)
    denom = np.where(np.abs(nn) == l, 2.0 * l * (2 * l - 1), (l + nn) * (l - nn)).astype(np.float64)[:, None]
    block = np.zeros((size, size, n))
    for m in range(-l, l + 1):
        d, am = float(m == 0), abs(m)
        acc = block[m + l]
        if am < l:                                       # u = 0 at |m| = l
            acc += np.sqrt((l + m) * (l - m) / denom) * p(0, m)
        v = 0.5 * np.sqrt((1 + d) * (l + am - 1.0) * (l + am) / denom) * (1 - 2 * d)
        if m == 0:
            acc += v * (p(1, 1) + p(-1, -1))
        elif m == 1:
            acc += v * p(1, 0) * np.sqrt(2.0)
        elif m == -1:
            acc += v * p(-1, 0) * np.sqrt(2.0)
        elif m > 0:
            acc += v * (p(1, m - 1) - p(-1, -m + 1))
        else:
            acc += v * (p(1, m + 1) + p(-1, -m - 1))
        if 0 < am < l - 1:                               # w = 0 at m = 0 and |m| ≥ l-1
            w = -0.5 * np.sqrt((l - am - 1.0) * (l - am) / denom)
            acc += w * (p(1, m + 1) + p(-1, -m - 1) if m > 0 else p(1, m - 1) - p(-1, -m + 1))
    return block


def rotate_coefficients(coeffs: np.ndarray, R: np.ndarray) -> np.ndarray:
    r"""``rotation_matrix(R_n) @ coeffs`` for a batch of rotations, without forming the matrices.

    Batches of at least :data:`_RECURRENCE_BATCH` proper rotations go band by
    band through :func:`band_rotation_matrices`; smaller ones (or improper
    matrices) through the quadrature below. The coefficients of ``f ∘ R_n⁻¹`` are
    :math:`\int y_i(\omega)\,f(R_n^{T}\omega)\,d\omega`; with ``f`` band-limited
    to B bands the integrand has degree ≤ 2(B-1), so the quadrature of
    :func:`~prtusd.shmath.sh.rotation_matrix` is exact (to rounding) and the whole batch is two
    matrix products over its nodes: ``O(N·Q·k·C)`` with Q ≈ 2B² nodes
    (10,000 rotations of a 5-band RGB light take milliseconds).

    Parameters
    ----------
    coeffs : (k,) or (k, C) array
        ``f``'s coefficients, k = B².
    R : (3, 3) or (N, 3, 3) array
        Orthogonal matrices (proper or not; not checked: this is the hot path).

    Returns
    -------
    (N, k, C) float64, or (k, C) / (k,) for a single ``R`` as ``coeffs`` is shaped
        The rotated coefficients; a lobe about ``d`` goes to a lobe about ``R_n d``.
    """
    coeffs = np.asarray(coeffs, dtype=np.float64)
    single = np.ndim(R) == 2
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    flat = coeffs.reshape(coeffs.shape[0], -1)
    bands = sh.bands_of(flat.shape[0])
    if R.shape[0] >= _RECURRENCE_BATCH and np.all(np.linalg.det(R) > 0):
        out = np.empty((flat.shape[1], flat.shape[0], R.shape[0]))          # (C, k, N): the batch last
        for l, block in enumerate(_band_blocks(R, bands)):
            band = slice(l * l, (l + 1) ** 2)
            for c in range(flat.shape[1]):
                out[c, band] = np.einsum("ijn,j->in", block, flat[band, c])
        out = np.moveaxis(out, (0, 1, 2), (2, 1, 0))
        return out if coeffs.ndim == 2 else out[..., 0]
    dirs, w = sh.quadrature(2 * (bands - 1))
    y = sh.eval_basis(dirs, bands, np.float64)                               # (Q, k)
    y_rot = sh.eval_basis(np.einsum("qa,nab->nqb", dirs, R), bands, np.float64)   # y(R_nᵀ ω_q)
    values = y_rot @ flat                                                 # (N, Q, C): f(R_nᵀ ω_q)
    out = np.einsum("qk,nqc->nkc", y * w[:, None], values)
    if single:
        return out[0].reshape(coeffs.shape)
    return out if coeffs.ndim == 2 else out[..., 0]
