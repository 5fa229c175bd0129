r"""SH tripling: the tensor :math:`C_{ijk} = \int y_i y_j y_k\,d\omega`, the triple product and TPFL.

The glossy shading of docs/conventions.md is ``Σ_ijk C_ijk L_i T_j ρ_k``
(TP); TPFL fixes the light, ``M_jk = Σ_i C_ijk L_i`` once per light change,
then ``Lo = Tᵀ M ρ`` per point. SH as in :mod:`prtusd.shmath.sh`.

Conventions
-----------
Computation
    :func:`tripling_dense` integrates the products by the quadrature of
    :func:`prtusd.shmath.sh.quadrature` of degree 3(B−1), exact for them, so
    entries are exact to float64 rounding; entries below
    :data:`TRIPLING_ZERO` are zero by the selection rules and set to 0, and
    every permutation of a triple takes the value of its sorted triple (the
    tensor, and hence M, is exactly symmetric).
Sparse storage
    :func:`tripling` (a :class:`Tripling`) stores the *full* list of non-zero
    entries over all ordered triples (every permutation present, no
    multiplicities to apply), sorted lexicographically by ``(i, j, k)``,
    read-only and cached per band count (1,158 entries for B = 5; the GPU
    buffer of :mod:`prtusd.render.glossy` keeps the unique sorted triples).
Products
    :func:`tpfl_matrix` gives M per colour channel, :func:`triple_product`
    the float64 reference of the whole sum.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from prtusd.shmath.sh import bands_of, check_bands, eval_basis, quadrature

#: Entries of the tripling tensor computed by quadrature below this are
#: zero by the selection rules: the quadrature is exact, so what remains of
#: a zero entry is float64 rounding of a few hundred terms (≲ 1e-15); the
#: smallest true non-zero for B ≤ 10 is above 1e-4.
TRIPLING_ZERO = 1.0e-12


# --------------------------------------------------------------------------
# tripling coefficients and the triple product


@dataclass(frozen=True, eq=False)
class Tripling:
    """Sparse tripling tensor ``C_ijk = ∫ y_i y_j y_k dω``.

    The **full** list of non-zero entries over ordered triples: every
    permutation of a non-zero (i, j, k) is present, so
    ``Σ_e value[e]·L[i[e]]·T[j[e]]·ρ[k[e]]`` is the triple product with no
    multiplicities. Sorted lexicographically by ``(i, j, k)``. Arrays are
    read-only (instances are cached and shared).

    Attributes
    ----------
    bands : int
    i, j, k : (nnz,) int32
    value : (nnz,) float64
    """

    bands: int
    i: np.ndarray
    j: np.ndarray
    k: np.ndarray
    value: np.ndarray

    @property
    def nnz(self) -> int:
        """Number of stored (non-zero) entries."""
        return int(self.value.shape[0])


@functools.lru_cache(maxsize=8)
def _tripling_dense_cached(bands: int) -> np.ndarray:
    k = bands * bands
    dirs, w = quadrature(3 * (bands - 1))
    y = eval_basis(dirs, bands, np.float64, method="general")
    yw = y * w[:, None]
    dense = np.empty((k, k, k))
    for i in range(k):  # k small matrix products: O(N k³) flops, k² memory each
        dense[i] = (yw * y[:, i:i + 1]).T @ y
    dense[np.abs(dense) < TRIPLING_ZERO] = 0.0
    # Make the symmetry exact (bitwise): every permutation takes the value
    # computed for its sorted triple, so M = Σ_i C_ijk L_i is exactly symmetric.
    s = np.sort(np.indices((k, k, k)).reshape(3, -1), axis=0)
    dense = dense[s[0], s[1], s[2]].reshape(k, k, k)
    dense.setflags(write=False)
    return dense


def tripling_dense(bands: int) -> np.ndarray:
    """Dense tripling tensor (for tests and small B).

    Computed exactly (to float64 rounding) by the quadrature of degree
    3(B-1); entries below ``TRIPLING_ZERO`` are set to 0. Cost O(N·k³) with
    N ≈ 4.5 B² nodes: fine for B ≤ 10.

    Returns
    -------
    (k, k, k) float64, read-only
    """
    return _tripling_dense_cached(check_bands(bands))


@functools.lru_cache(maxsize=8)
def tripling(bands: int) -> Tripling:
    """Sparse tripling coefficients for ``bands`` bands, cached per band count.

    For B = 5: 1,158 non-zero entries of 15,625.

    Returns
    -------
    Tripling
    """
    bands = check_bands(bands)
    dense = tripling_dense(bands)
    i, j, k = np.nonzero(dense)  # row-major: lexicographic (i, j, k)
    arrays = [a.astype(np.int32) for a in (i, j, k)] + [dense[i, j, k].astype(np.float64)]
    for a in arrays:
        a.setflags(write=False)
    return Tripling(bands, *arrays)


def tpfl_matrix(light: np.ndarray, bands: int | None = None) -> np.ndarray:
    """TPFL matrix ``M_jk = Σ_i C_ijk L_i`` (symmetric), once per light change.

    Parameters
    ----------
    light : (k,) or (k, C) array
        Light coefficients, k = B².
    bands : int, optional
        Checked against ``light`` when given.

    Returns
    -------
    (k, k) or (C, k, k) float64
        Then ``Lo = Tᵀ M ρ`` per fragment (per channel).
    """
    light = np.asarray(light, dtype=np.float64)
    b = bands_of(light.shape[0])
    if bands is not None and bands != b:
        raise ValueError(f"light has {light.shape[0]} coefficients, not {bands}² .")
    t = tripling(b)
    k = b * b
    flat = t.j.astype(np.int64) * k + t.k
    lc = light.reshape(k, -1)
    mats = np.stack([np.bincount(flat, weights=t.value * lc[t.i, c], minlength=k * k)
                     .reshape(k, k) for c in range(lc.shape[1])])
    return mats[0] if light.ndim == 1 else mats


def triple_product(L: np.ndarray, T: np.ndarray, rho: np.ndarray,
                   bands: int | None = None) -> np.ndarray:
    """Reference triple product ``Σ_ijk C_ijk L_i T_j ρ_k`` in float64.

    Parameters
    ----------
    L : (k,) or (k, C) array
        Light (shared by all points).
    T : (k,) or (N, k) array
        Transfer per point.
    rho : (k,) or (N, k) array
        Lobe per point.
    bands : int, optional
        Checked against the inputs when given.

    Returns
    -------
    scalar-shaped () / (N,) or (C,) / (N, C) float64
    """
    L = np.asarray(L, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    rho = np.asarray(rho, dtype=np.float64)
    b = bands_of(L.shape[0])
    if bands is not None and bands != b:
        raise ValueError(f"light has {L.shape[0]} coefficients, not {bands}².")
    if T.shape[-1] != b * b or rho.shape[-1] != b * b:
        raise ValueError("L, T and rho must have the same number of coefficients.")
    t = tripling(b)
    k = b * b
    lc = L.reshape(k, -1)
    T2 = np.atleast_2d(T)
    R2 = np.atleast_2d(rho)
    T2, R2 = np.broadcast_arrays(T2, R2)
    out = np.empty((T2.shape[0], lc.shape[1]))
    step = max(1, 2 ** 22 // max(t.nnz, 1))
    for s in range(0, T2.shape[0], step):
        pair = T2[s:s + step, t.j] * R2[s:s + step, t.k]  # (n, nnz)
        out[s:s + step] = pair @ (t.value[:, None] * lc[t.i])
    if L.ndim == 1:
        out = out[:, 0]
    if T.ndim == 1 and rho.ndim == 1:
        out = out[0]
    return out
