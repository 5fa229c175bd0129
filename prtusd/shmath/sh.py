r"""Real spherical harmonics: the basis, its evaluation, quadrature and projection, rotation.

Everything else in prtusd (the bake, the renderer, the glossy triple product,
the reference) evaluates SH through this module, so its basis conventions
are the package's: indexing (:func:`index`, :func:`lm`, :func:`n_coeffs`,
:func:`bands_of`, :func:`expand_bands`), evaluation (:func:`eval_basis`,
:func:`eval_sh`), quadrature and projection (:func:`quadrature`,
:func:`project_function`) and rotation (:func:`rotation_matrix`; batches of
rotations in :mod:`prtusd.shmath.shrotation`). What is
built on the basis lives beside it: zonal lobes (the clamped cosine, the
glossy lobe, roughness → exponent, windows, rotating a lobe) in
:mod:`prtusd.shmath.zonal`, the latlong mapping and its projection in
:mod:`prtusd.shmath.latlong`, the tripling tensor, the triple product and
TPFL in :mod:`prtusd.shmath.triple`. Pure numpy plus the standard library.

Conventions
-----------
Basis
    Real, orthonormal on the unit sphere (:math:`\int y_i y_j\,d\omega =
    \delta_{ij}`). Index ``i = l(l+1) + m`` for ``l = 0 … B-1``,
    ``m = -l … l``; **bands** ``B`` means ``k = B²`` coefficients (the
    paper's "5 bands, 25 coefficients" is ``B = 5``).
Angles
    Polar axis world **+Z**: θ is measured from +Z, φ = atan2(y, x). The basis
    is evaluated from Cartesian unit vectors without trigonometry.
Sign (no Condon–Shortley phase)
    With :math:`K_{lm} = \sqrt{\tfrac{2l+1}{4\pi}\tfrac{(l-|m|)!}{(l+|m|)!}}`
    and :math:`P_l^m` the associated Legendre function *without* the
    :math:`(-1)^m` phase, :math:`P_l^m(z) = (1-z^2)^{m/2}\,d^m P_l/dz^m`,

    .. math::

        y_{lm} = \begin{cases}
        \sqrt2\,K_{lm}\,P_l^{m}(\cos\theta)\cos(m\varphi) & m > 0\\
        K_{l0}\,P_l(\cos\theta) & m = 0\\
        \sqrt2\,K_{l|m|}\,P_l^{|m|}(\cos\theta)\sin(|m|\varphi) & m < 0
        \end{cases}

    so that :math:`y_{1,-1} = c\,y`, :math:`y_{1,0} = c\,z`,
    :math:`y_{1,1} = c\,x` with :math:`c = \sqrt{3/(4\pi)}`. This is the usual
    graphics convention (Sloan 2008; google/spherical-harmonics).
Relation to scipy
    ``scipy.special.sph_harm_y(l, m, theta, phi)`` is the complex
    :math:`Y_l^m` *with* the Condon–Shortley phase. For ``m > 0``:

    .. math::

        y_{l,m} = (-1)^m\sqrt2\,\operatorname{Re} Y_l^{m},\qquad
        y_{l,-m} = (-1)^m\sqrt2\,\operatorname{Im} Y_l^{m},\qquad
        y_{l,0} = \operatorname{Re} Y_l^0 .

    ``sympy.physics.wigner.real_gaunt(l1, l2, l3, m1, m2, m3)`` equals our
    :math:`C_{ijk}` directly: its harmonics (from its unitary ``U``) are
    :math:`(-1)^\mu y_{l\mu}`, and every non-zero entry has an even
    :math:`m_1+m_2+m_3`. (sympy's ``Znm`` follows another sign pattern.)
Zonal rotation
    A function symmetric about unit direction ``d`` with zonal coefficients
    :math:`z_l` (its coefficients on :math:`y_{l0}` when ``d = +Z``) has
    :math:`f_{lm} = \sqrt{4\pi/(2l+1)}\,z_l\,y_{lm}(d)` (the addition
    theorem; :func:`prtusd.shmath.zonal.rotate_zonal`). The lobes themselves
    (the clamped cosine, the normalized cosⁿ glossy lobe without the cosine,
    UsdPreviewSurface ``roughness`` → n) are :mod:`prtusd.shmath.zonal`'s.
Rotation matrices
    ``D = rotation_matrix(R)`` maps the coefficients of ``f`` to those of
    ``f ∘ R⁻¹`` (``f`` rotated by ``R``): a lobe about ``d`` goes to a lobe
    about ``R d``.
Elsewhere
    The UsdLux latlong light-frame convention (image centre toward +Z,
    ``u = 0.25`` toward +X, top row toward +Y) is
    :mod:`prtusd.shmath.latlong`'s; the tripling tensor
    :math:`C_{ijk} = \int y_i y_j y_k\,d\omega` and its storage
    :mod:`prtusd.shmath.triple`'s.

Numerics
--------
The general evaluation uses the fully normalized associated-Legendre
recurrence (no factorials: each normalization is built by ratios) with
:math:`\sin^m\theta` folded into :math:`\cos/\sin(m\varphi)` so that
:math:`\operatorname{Re}/\operatorname{Im}(x + iy)^m` need no angles. It is
stable to well beyond 20 bands in float64. For ``bands ≤ FAST_BANDS`` a fast
path evaluates precomputed polynomials natively in the requested dtype; the
tests check that the two agree.

References
----------
- P.-P. Sloan, "Stupid Spherical Harmonics (SH) Tricks", GDC 2008.
- P.-P. Sloan, "Efficient Spherical Harmonic Evaluation", JCGT 2(2), 2013.
- P.-P. Sloan, "Deringing Spherical Harmonics", SIGGRAPH Asia 2017 (windows).
- S. A. Holmes, W. E. Featherstone, "A unified approach to the Clenshaw
  summation and the recursive computation of very high degree and order
  normalised associated Legendre functions", J. Geodesy 76, 2002.
- R. Ramamoorthi, P. Hanrahan, "An Efficient Representation for Irradiance
  Environment Maps", SIGGRAPH 2001 (clamped cosine).
- I. S. Gradshteyn, I. M. Ryzhik, *Table of Integrals*, 7.126.2
  (:math:`\int_0^1 x^\mu P_\nu(x)\,dx`).
- google/spherical-harmonics, ``sh/spherical_harmonics.h`` (conventions,
  fast path beside a slow reference).
- "Transfer Textures for Fast Precomputed Radiance Transfer", EG 2022 poster,
  and arXiv 2203.12399 (triple product, TPFL).
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction
from typing import Callable

import numpy as np

#: Largest band count served by the hard-coded polynomial fast path. Beyond
#: it the monomial coefficients of P_l^m grow and cancel; the recurrence is
#: used instead.
FAST_BANDS = 6

# Rows per chunk in the evaluation: a chunk's (k, rows) scratch stays in
# cache (25 × 8192 × 4 bytes = 800 KB for B = 5, float32).
_CHUNK = 8192

_INV_SQRT_4PI = 0.5 / math.sqrt(math.pi)


# --------------------------------------------------------------------------
# indexing


def index(l: int, m: int) -> int:
    """Flat coefficient index of ``(l, m)``: ``l(l+1) + m``."""
    if l < 0 or abs(m) > l:
        raise ValueError(f"SH index needs l >= 0 and |m| <= l, got l={l}, m={m}.")
    return l * (l + 1) + m


def lm(i: int) -> tuple[int, int]:
    """``(l, m)`` of flat index ``i`` (inverse of :func:`index`)."""
    if i < 0:
        raise ValueError(f"SH index must be >= 0, got {i}.")
    l = math.isqrt(i)
    return l, i - l * (l + 1)


def n_coeffs(bands: int) -> int:
    """Number of coefficients ``B²`` of ``bands`` bands."""
    return bands * bands


def bands_of(k: int) -> int:
    """Band count ``B`` of ``k = B²`` coefficients; ``ValueError`` otherwise."""
    b = math.isqrt(k)
    if b * b != k or k == 0:
        raise ValueError(f"{k} coefficients is not a square band count B².")
    return b


def expand_bands(per_band: np.ndarray) -> np.ndarray:
    """Repeat per-band values over each band's ``2l+1`` coefficients.

    Parameters
    ----------
    per_band : (..., B) array
        One value per band (zonal coefficients, window factors).

    Returns
    -------
    (..., B²) array
        ``out[..., index(l, m)] = per_band[..., l]``.
    """
    per_band = np.asarray(per_band)
    b = per_band.shape[-1]
    return np.repeat(per_band, 2 * np.arange(b) + 1, axis=-1)


def check_bands(bands: int) -> int:
    if int(bands) != bands or bands < 1:
        raise ValueError(f"bands must be a positive integer, got {bands!r}.")
    return int(bands)


# --------------------------------------------------------------------------
# basis evaluation


def _legendre_recurrence_coeffs(bands: int) -> dict[tuple[int, int], tuple[float, float]]:
    """``(a_lm, b_lm)`` of ``Q_l = a (z Q_{l-1} - b Q_{l-2})`` (Holmes–Featherstone)."""
    out = {}
    for m in range(bands):
        for l in range(m + 2, bands):
            a = math.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
            b = math.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
            out[l, m] = (a, b)
    return out


def _eval_general(xyz: np.ndarray, bands: int, out: np.ndarray) -> None:
    """Recurrence evaluation into ``out`` (k, n) float64 from ``xyz`` (3, n).

    ``Q_l^m`` below is the normalized ``P_l^m / sin^m θ`` (a polynomial in z),
    including √2 for m > 0; ``c``, ``s`` are Re/Im (x + iy)^m =
    sin^m θ cos/sin(mφ).
    """
    x, y, z = xyz
    ab = _legendre_recurrence_coeffs(bands)
    c = np.ones_like(x)
    s = np.zeros_like(x)
    qmm = _INV_SQRT_4PI  # Q_m^m is a constant: 1/√(4π) · Π √((2j+1)/(2j))
    for m in range(bands):
        if m > 0:
            c, s = x * c - y * s, x * s + y * c
            qmm *= math.sqrt((2.0 * m + 1.0) / (2.0 * m))
        scale = qmm * (math.sqrt(2.0) if m > 0 else 1.0)
        q2 = None
        q1 = np.full_like(x, scale)
        for l in range(m, bands):
            if l == m + 1:
                q2, q1 = q1, math.sqrt(2.0 * m + 3.0) * z * q1
            elif l >= m + 2:
                a, b = ab[l, m]
                q2, q1 = q1, a * (z * q1 - b * q2)
            base = l * (l + 1)
            if m == 0:
                out[base] = q1
            else:
                np.multiply(q1, c, out=out[base + m])
                np.multiply(q1, s, out=out[base - m])


@functools.lru_cache(maxsize=None)
def _fast_tables(bands: int) -> tuple[tuple[int, int, tuple[float, ...]], ...]:
    """Polynomial coefficients of the fast path, from exact rational arithmetic.

    For each ``(l, m ≥ 0)`` with ``l < bands``: ``N_lm · d^m P_l/dz^m`` as a
    polynomial in ``z²`` (times ``z`` when ``l - m`` is odd), coefficients
    lowest power first, the normalization ``N_lm`` (√2 K_lm for m > 0) folded in.
    """
    # Legendre polynomials by Bonnet's recurrence, exact.
    polys = [[Fraction(1)], [Fraction(0), Fraction(1)]]
    for n in range(1, bands):
        p = [Fraction(0)] * (n + 2)
        for i, a in enumerate(polys[n]):
            p[i + 1] += Fraction(2 * n + 1, n + 1) * a
        for i, a in enumerate(polys[n - 1]):
            p[i] -= Fraction(n, n + 1) * a
        polys.append(p)
    rows = []
    for l in range(bands):
        for m in range(l + 1):
            d = list(polys[l])
            for _ in range(m):
                d = [i * a for i, a in enumerate(d)][1:]
            ratio = Fraction(math.factorial(l - m), math.factorial(l + m))
            norm = math.sqrt((2 * l + 1) / (4 * math.pi) * float(ratio))
            if m > 0:
                norm *= math.sqrt(2.0)
            parity = (l - m) % 2
            coeffs = tuple(float(d[p]) * norm for p in range(parity, l - m + 1, 2))
            rows.append((l, m, coeffs))
    return tuple(rows)


def _eval_fast(xyz: np.ndarray, bands: int, out: np.ndarray) -> None:
    """Hard-coded polynomial evaluation into ``out`` (k, n), native dtype."""
    x, y, z = xyz
    z2 = z * z
    dt = out.dtype.type
    cs = [(None, None)]
    c, s = x, y
    for m in range(1, bands):
        if m > 1:
            c, s = x * c - y * s, x * s + y * c
        cs.append((c, s))
    tmp = np.empty_like(z)
    for l, m, coeffs in _fast_tables(bands):
        # Horner in z², then the parity factor z.
        if len(coeffs) == 1:
            tmp.fill(dt(coeffs[0]))
            if (l - m) % 2:
                np.multiply(tmp, z, out=tmp)
        else:
            np.multiply(z2, dt(coeffs[-1]), out=tmp)
            tmp += dt(coeffs[-2])
            for a in coeffs[-3::-1]:
                np.multiply(tmp, z2, out=tmp)
                tmp += dt(a)
            if (l - m) % 2:
                np.multiply(tmp, z, out=tmp)
        base = l * (l + 1)
        if m == 0:
            out[base] = tmp
        else:
            c, s = cs[m]
            np.multiply(tmp, c, out=out[base + m])
            np.multiply(tmp, s, out=out[base - m])


def eval_basis(dirs: np.ndarray, bands: int, dtype=np.float64, *,
               method: str = "auto", out: np.ndarray | None = None) -> np.ndarray:
    """Evaluate the real SH basis at unit directions.

    Parameters
    ----------
    dirs : (..., 3) array_like
        Unit vectors (not normalized here: the basis is evaluated as
        polynomials in x, y, z, so non-unit input gives wrong values, not an
        error). Exact at the poles and on the axes (no atan2/acos).
    bands : int
        Band count B (k = B² outputs).
    dtype : {np.float64, np.float32}
        Output dtype. The fast path (``bands <= FAST_BANDS``) computes in
        this dtype; the general recurrence computes in float64 and casts.
    method : {"auto", "fast", "general"}
        ``"auto"`` takes the fast path where it exists.
    out : (..., B²) ndarray, optional
        C-contiguous output buffer of ``dtype`` to fill.

    Returns
    -------
    (..., B²) ndarray of ``dtype``
        ``Y[..., index(l, m)] = y_lm(dirs)``.
    """
    bands = check_bands(bands)
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"eval_basis supports float32 and float64, got {dtype}.")
    if method not in ("auto", "fast", "general"):
        raise ValueError(f"unknown method {method!r}.")
    if method == "fast" and bands > FAST_BANDS:
        raise ValueError(f"the fast path covers bands <= {FAST_BANDS}, got {bands}.")
    use_fast = method == "fast" or (method == "auto" and bands <= FAST_BANDS)
    work_dtype = dtype if use_fast else np.dtype(np.float64)

    dirs = np.asarray(dirs)
    if dirs.shape[-1:] != (3,):
        raise ValueError(f"dirs must have shape (..., 3), got {dirs.shape}.")
    lead = dirs.shape[:-1]
    flat = dirs.reshape(-1, 3)
    n = flat.shape[0]
    k = bands * bands
    if out is None:
        out = np.empty(lead + (k,), dtype=dtype)
    elif out.shape != lead + (k,) or out.dtype != dtype or not out.flags.c_contiguous:
        raise ValueError("out must be a C-contiguous array of shape "
                         f"{lead + (k,)} and dtype {dtype}.")
    out_flat = out.reshape(n, k)
    scratch = np.empty((k, min(n, _CHUNK)), dtype=work_dtype)
    for s0 in range(0, n, _CHUNK):
        s1 = min(n, s0 + _CHUNK)
        xyz = np.ascontiguousarray(flat[s0:s1].T, dtype=work_dtype)
        buf = scratch[:, : s1 - s0]
        if use_fast:
            _eval_fast(xyz, bands, buf)
        else:
            _eval_general(xyz, bands, buf)
        out_flat[s0:s1] = buf.T
    return out


def eval_sh(coeffs: np.ndarray, dirs: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Evaluate an SH expansion at directions.

    Parameters
    ----------
    coeffs : (k,) or (k, C) array
        Coefficients, k = B².
    dirs : (N, 3) array
        Unit directions.

    Returns
    -------
    (N,) or (N, C) ndarray
        ``Σ_i coeffs[i] y_i(dirs)``.
    """
    coeffs = np.asarray(coeffs)
    bands = bands_of(coeffs.shape[0])
    return eval_basis(dirs, bands, dtype) @ coeffs.astype(dtype, copy=False)


# --------------------------------------------------------------------------
# quadrature and projection


@functools.lru_cache(maxsize=64)
def _quadrature_nodes(n_theta: int, n_phi: int) -> tuple[np.ndarray, np.ndarray]:
    zs, wz = np.polynomial.legendre.leggauss(n_theta)
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    r = np.sqrt(np.maximum(0.0, 1.0 - zs * zs))
    dirs = np.stack(np.broadcast_arrays(r[:, None] * np.cos(phi)[None, :],
                                        r[:, None] * np.sin(phi)[None, :],
                                        zs[:, None]), axis=-1).reshape(-1, 3)
    weights = np.repeat(wz * (2.0 * np.pi / n_phi), n_phi)
    dirs.setflags(write=False)
    weights.setflags(write=False)
    return dirs, weights


def quadrature(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Product quadrature on the sphere exact for polynomials of degree ≤ ``order``.

    Gauss–Legendre in z = cos θ with ``⌈(order+1)/2⌉`` nodes (exact to degree
    ``2⌈(order+1)/2⌉ - 1 ≥ order`` in z) times ``order + 1`` uniform φ
    samples (exact for trigonometric degree ≤ order). A polynomial of degree
    d in (x, y, z) has φ-frequencies ≤ d and its φ-average is a polynomial of
    degree ≤ d in z, so the product rule is exact. Weights sum to 4π.

    Parameters
    ----------
    order : int
        Polynomial degree to integrate exactly (≥ 0).

    Returns
    -------
    dirs : (N, 3) float64, read-only
        Unit nodes.
    weights : (N,) float64, read-only
        Solid-angle weights.
    """
    if order < 0:
        raise ValueError(f"quadrature order must be >= 0, got {order}.")
    n_theta = (order + 2) // 2
    return _quadrature_nodes(n_theta, order + 1)


def project_function(f: Callable[[np.ndarray], np.ndarray], bands: int,
                     n_theta: int | None = None) -> np.ndarray:
    """SH projection of a callable by Gauss–Legendre(cos θ) × uniform φ quadrature.

    With ``n_theta`` nodes in z and ``2·n_theta`` in φ the rule is exact for
    degree ``2·n_theta - 1``, so the projection is exact for ``f`` a
    polynomial (band-limited function) of degree ≤ ``2·n_theta - bands``.
    The default ``n_theta = 2·bands`` is exact for f of degree ≤ 3B; raise it
    for functions that are not band-limited.

    Parameters
    ----------
    f : callable
        ``f(dirs (N, 3)) -> (N,) or (N, C)``.
    bands : int
        Band count of the projection.
    n_theta : int, optional
        Gauss–Legendre nodes in z.

    Returns
    -------
    (B²,) or (B², C) float64
        ``∫ f y_i dω``.
    """
    bands = check_bands(bands)
    n_theta = 2 * bands if n_theta is None else int(n_theta)
    dirs, w = _quadrature_nodes(n_theta, 2 * n_theta)
    vals = np.asarray(f(dirs), dtype=np.float64)
    y = eval_basis(dirs, bands, np.float64)
    if vals.ndim == 1:
        return y.T @ (w * vals)
    return y.T @ (w[:, None] * vals)


# --------------------------------------------------------------------------
# rotation


def rotation_matrix(R: np.ndarray, bands: int) -> np.ndarray:
    r"""Block-diagonal SH rotation ``D`` with ``D @ coeffs(f) = coeffs(f ∘ R⁻¹)``.

    Each band is an invariant subspace, so
    :math:`D^{(l)}_{m'm} = \int y_{lm'}(\omega)\,y_{lm}(R^{T}\omega)\,d\omega`
    is computed exactly (to rounding) by the quadrature of degree 2(B-1);
    off-block entries are exactly zero. This replaces the Ivanic–Ruedenberg
    recurrence (J. Phys. Chem. 1996/1998), whose signs depend on the phase
    convention, with a convention-free construction; it also accepts
    improper orthogonal matrices (reflections). Cost O(N k²), N ≈ 2B².

    Parameters
    ----------
    R : (3, 3) array
        Orthogonal matrix.
    bands : int

    Returns
    -------
    (k, k) float64
        A lobe about ``d`` maps to the same lobe about ``R d``.
    """
    bands = check_bands(bands)
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9):
        raise ValueError("rotation_matrix needs an orthogonal (3, 3) matrix.")
    dirs, w = quadrature(2 * (bands - 1))
    y = eval_basis(dirs, bands, np.float64)
    y_rot = eval_basis(dirs @ R, bands, np.float64)  # row n: y(Rᵀ ω_n)
    d = (y * w[:, None]).T @ y_rot
    l_of = np.repeat(np.arange(bands), 2 * np.arange(bands) + 1)
    d[l_of[:, None] != l_of[None, :]] = 0.0
    return d
