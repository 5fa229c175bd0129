"""Compiled per-ray work of the T0 bake: ray batches in, SH sums out (numba, no build step).

:func:`prtusd.bake.transfer.transfer_tile` spends per ray what numpy would
spend on temporaries (frames, repeated origins, masks, SH values of the
chosen rays); these kernels do it in one pass each, without temporaries and
without the GIL, so the tile threads of :class:`prtusd.bake.executor.LocalExecutor`
keep Embree busy (one thread fills or sums while another is inside embreex's
``run``, which releases the GIL too):

- :func:`prepare` — per texel of a tile: the unit shading normal in the
  prim's frame ``Rᵀn``, the ray origin (:meth:`prtusd.geometry.raytrace.Tracer.offset`'s
  ``p + ε·n_g``) and the control variate (the clamped cosine about ``Rᵀn``);
- :func:`fill_rays` — per texel the Cranley–Patterson shift and azimuth
  rotation from its hashes (:func:`stream_bases`) and Duff's frame, then per
  ray the rotated Hammersley direction in float32
  (:func:`prtusd.shmath.sampling.texel_directions`' arithmetic), the world
  direction ``R d`` (float64 product, as the numpy path) and the origin, into
  preallocated buffers (:func:`ray_buffers`, one set per thread); embreex's
  ``run`` traces them;
- :func:`accumulate` — per texel, in ray order: the estimator choice (control
  variate or plain, on round 0's occlusion), ``Σ y_i`` (and ``Σ y_i²`` for
  the adaptive stopping rule) over the chosen rays in float64 from the
  float32 directions, and the chosen-ray count. The basis: for B ≤ 5 the
  polynomials of :mod:`prtusd.shmath.sh`'s fast path, straight-line
  (:func:`_sum5`, :func:`_basis5`), beyond it that module's fully normalized
  recurrence (:func:`_add_basis`);
- :func:`unconverged` (adaptive rounds) and :func:`finish` — the stopping
  rule and the tile's result array (estimates, per-band noise, rays).

Numerics: ``fastmath`` off, sums in a fixed order (the rays of a texel in
sample order), so results depend on the texel alone, not on the batch, the
tile or the thread. Against the numpy path they agree to float32 rounding of
the directions (libm and SIMD ``sqrt``/matmul round differently by an ulp),
so a grazing ray can flip and move a coefficient by ``π/N·y``: the two agree
statistically, not bit for bit (``tests/test_kernels.py``).

Backend: :func:`backend` picks ``"numba"`` (the default) or ``"numpy"`` (the
oracle): an explicit argument, else ``PRTUSD_KERNELS``, else numba where it
imports (a ``--no-deps`` install without it bakes on numpy).

Compilation is cached (``cache=True``): in ``NUMBA_CACHE_DIR`` when it is set,
else next to this module's source when that ``__pycache__`` is writable, else
in numba's user-wide cache folder (``~/.cache/numba``), so a read-only
site-packages compiles once per user.
The first call of a fresh install compiles for a few seconds
(``benchmarks/bake.py`` prints it); :func:`warm_up` forces it. numba freezes
module-level constants into the compiled code (the basis polynomials, the
frame branch tolerance): a change to them elsewhere needs a touch of this file.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

from prtusd.shmath import sampling, sh

try:
    import numba
except ImportError:  # pragma: no cover - a --no-deps install without numba bakes on numpy
    numba = None

#: Environment variable choosing the T0 kernels: ``numba`` (default) or ``numpy``.
KERNELS_ENV = "PRTUSD_KERNELS"
BACKENDS = ("numba", "numpy")


def backend(name: str | None = None) -> str:
    """The kernels a bake uses: ``name``, else ``$PRTUSD_KERNELS``, else ``"numba"`` (``"numpy"`` without numba)."""
    name = name or os.environ.get(KERNELS_ENV) or ("numba" if numba is not None else "numpy")
    if name not in BACKENDS:
        raise ValueError(f"kernels must be one of {', '.join(BACKENDS)}, got {name!r}")
    if name == "numba" and numba is None:
        raise ValueError("kernels 'numba' need the numba package (pip install numba)")
    return name


def _jit(fn):
    if numba is None:  # pragma: no cover
        return fn
    return numba.njit(nogil=True, cache=True, fastmath=False, error_model="numpy")(fn)


# ----------------------------------------------------------------- SH recurrence tables

def sh_tables(bands: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Recurrence constants of :func:`prtusd.shmath.sh._eval_general`'s basis for ``bands``:
    per m the scale of ``Q_m^m`` (√2 folded in for m > 0) and ``√(2m + 3)``, per (l, m)
    the Holmes–Featherstone ``a_lm``, ``b_lm``; all float64."""
    scale, first = np.zeros(bands), np.zeros(bands)
    a, b = np.zeros((bands, bands)), np.zeros((bands, bands))
    qmm = 0.5 / math.sqrt(math.pi)
    for m in range(bands):
        if m > 0:
            qmm *= math.sqrt((2.0 * m + 1.0) / (2.0 * m))
        scale[m] = qmm * (math.sqrt(2.0) if m > 0 else 1.0)
        first[m] = math.sqrt(2.0 * m + 3.0)
        for l in range(m + 2, bands):
            a[l, m] = math.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
            b[l, m] = math.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
    return scale, first, a, b


_TABLES: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def cached_tables(bands: int):
    """:func:`sh_tables`, computed once per band count."""
    if bands not in _TABLES:
        _TABLES[bands] = sh_tables(bands)
    return _TABLES[bands]


# ----------------------------------------------------------------- kernels

@_jit
def _add_basis(x, y, z, bands, scale, first, ta, tb, out, row, squares, out2):
    """``out[row] += y_i(x, y, z)`` for every coefficient (and ``out2[row] += y_i²`` with ``squares``)."""
    c = 1.0
    s = 0.0
    for m in range(bands):
        if m > 0:
            c, s = x * c - y * s, x * s + y * c
        q2 = 0.0
        q1 = scale[m]
        for l in range(m, bands):
            if l == m + 1:
                q2, q1 = q1, first[m] * z * q1
            elif l >= m + 2:
                q2, q1 = q1, ta[l, m] * (z * q1 - tb[l, m] * q2)
            base = l * (l + 1)
            if m == 0:
                out[row, base] += q1
                if squares:
                    out2[row, base] += q1 * q1
            else:
                vc = q1 * c
                vs = q1 * s
                out[row, base + m] += vc
                out[row, base - m] += vs
                if squares:
                    out2[row, base + m] += vc * vc
                    out2[row, base - m] += vs * vs


#: Bands of the straight-line basis :func:`_basis5` (more bands take the recurrence :func:`_add_basis`).
FAST_BANDS = 5


def poly_table() -> np.ndarray:
    """(15, 3) float64 polynomial coefficients of y_lm, m ≥ 0, l < 5, row ``l(l+1)/2 + m``: the fast-path
    tables of :mod:`prtusd.shmath.sh` (lowest power of z² first; times z where l − m is odd)."""
    table = np.zeros((15, 3))
    for row, (_, _, coeffs) in enumerate(sh._fast_tables(FAST_BANDS)):
        table[row, :len(coeffs)] = coeffs
    return table


_POLY = poly_table()


def _inline(fn):
    if numba is None:  # pragma: no cover
        return fn
    return numba.njit(nogil=True, cache=True, fastmath=False, error_model="numpy", inline="always")(fn)


@_inline
def _basis5(x, y, z, p, out):
    """out[0:25] = y_i(x, y, z) for B = 5, straight-line (``p`` = :func:`poly_table`)."""
    z2 = z * z
    c1, s1 = x, y
    c2, s2 = x * c1 - y * s1, x * s1 + y * c1
    c3, s3 = x * c2 - y * s2, x * s2 + y * c2
    c4, s4 = x * c3 - y * s3, x * s3 + y * c3
    out[0] = p[0, 0]
    out[2] = p[1, 0] * z
    q = p[2, 0]
    out[3], out[1] = q * c1, q * s1
    out[6] = p[3, 1] * z2 + p[3, 0]
    q = p[4, 0] * z
    out[7], out[5] = q * c1, q * s1
    q = p[5, 0]
    out[8], out[4] = q * c2, q * s2
    out[12] = (p[6, 1] * z2 + p[6, 0]) * z
    q = p[7, 1] * z2 + p[7, 0]
    out[13], out[11] = q * c1, q * s1
    q = p[8, 0] * z
    out[14], out[10] = q * c2, q * s2
    q = p[9, 0]
    out[15], out[9] = q * c3, q * s3
    out[20] = (p[10, 2] * z2 + p[10, 1]) * z2 + p[10, 0]
    q = (p[11, 1] * z2 + p[11, 0]) * z
    out[21], out[19] = q * c1, q * s1
    q = p[12, 1] * z2 + p[12, 0]
    out[22], out[18] = q * c2, q * s2
    q = p[13, 0] * z
    out[23], out[17] = q * c3, q * s3
    q = p[14, 0]
    out[24], out[16] = q * c4, q * s4


@_inline
def _sum5(dirs, index, chosen, p, g):
    """``g[0:25] = Σ_q y_i(dirs[index[q]])`` for B = 5, in sample order, with 25 scalar accumulators
    (:func:`_basis5`'s polynomials; no stores inside the loop)."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = a10 = a11 = a12 = 0.0
    a13 = a14 = a15 = a16 = a17 = a18 = a19 = a20 = a21 = a22 = a23 = a24 = 0.0
    for q in range(chosen):
        d = index[q]
        x, y, z = np.float64(dirs[d, 0]), np.float64(dirs[d, 1]), np.float64(dirs[d, 2])
        z2 = z * z
        c2, s2 = x * x - y * y, x * y + y * x
        c3, s3 = x * c2 - y * s2, x * s2 + y * c2
        c4, s4 = x * c3 - y * s3, x * s3 + y * c3
        a0 += p[0, 0]
        a2 += p[1, 0] * z
        a3 += p[2, 0] * x
        a1 += p[2, 0] * y
        a6 += p[3, 1] * z2 + p[3, 0]
        v = p[4, 0] * z
        a7 += v * x
        a5 += v * y
        a8 += p[5, 0] * c2
        a4 += p[5, 0] * s2
        a12 += (p[6, 1] * z2 + p[6, 0]) * z
        v = p[7, 1] * z2 + p[7, 0]
        a13 += v * x
        a11 += v * y
        v = p[8, 0] * z
        a14 += v * c2
        a10 += v * s2
        a15 += p[9, 0] * c3
        a9 += p[9, 0] * s3
        a20 += (p[10, 2] * z2 + p[10, 1]) * z2 + p[10, 0]
        v = (p[11, 1] * z2 + p[11, 0]) * z
        a21 += v * x
        a19 += v * y
        v = p[12, 1] * z2 + p[12, 0]
        a22 += v * c2
        a18 += v * s2
        v = p[13, 0] * z
        a23 += v * c3
        a17 += v * s3
        a24 += p[14, 0] * c4
        a16 += p[14, 0] * s4
    g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8] = a0, a1, a2, a3, a4, a5, a6, a7, a8
    g[9], g[10], g[11], g[12], g[13], g[14], g[15], g[16] = a9, a10, a11, a12, a13, a14, a15, a16
    g[17], g[18], g[19], g[20], g[21], g[22], g[23], g[24] = a17, a18, a19, a20, a21, a22, a23, a24


@_jit
def basis(dirs, bands, scale, first, ta, tb):
    """(n, B²) float64 basis values at (n, 3) directions (the recurrence :func:`accumulate` sums)."""
    n = dirs.shape[0]
    k = bands * bands
    out = np.zeros((n, k))
    row = np.empty(25)
    for i in range(n):
        x, y, z = np.float64(dirs[i, 0]), np.float64(dirs[i, 1]), np.float64(dirs[i, 2])
        if bands <= FAST_BANDS:
            _basis5(x, y, z, _POLY, row)
            for j in range(k):
                out[i, j] = row[j]
        else:
            _add_basis(x, y, z, bands, scale, first, ta, tb, out, i, False, out)
    return out


_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / (1 << 53)
_BRANCH = sampling.FRAME_BRANCH_TOLERANCE


@_jit
def _mix64(x):
    """:func:`prtusd.shmath.sampling.mix64` on one uint64."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


_MASK = 0xFFFFFFFFFFFFFFFF


def mix64_int(x: int) -> int:
    """:func:`prtusd.shmath.sampling.mix64` on a Python int (no numpy scalars: this runs per tile)."""
    z = (x + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def stream_bases(seed: int, key: int) -> tuple[np.uint64, np.uint64]:
    """The hash bases of streams 1 and 2 of :func:`prtusd.shmath.sampling.hash_key` for ``(seed, key)``:
    a texel's hash is ``mix64(base ^ texel)``."""
    base = mix64_int((seed & _MASK) ^ mix64_int(key & _MASK))
    return np.uint64(mix64_int(base ^ 1)), np.uint64(mix64_int(base ^ 2))


@_jit
def prepare(positions, geo_normals, normals, rotation, epsilon, factor, bands, scale, first, ta, tb,
            out_origins, out_local, out_coeffs):
    """Per texel: the unit shading normal n, its prim-frame ``Rᵀn`` (out_local, float64), the ray
    origin ``p + ε·n_g`` with n_g on n's side (out_origins, float32, as
    :meth:`prtusd.geometry.raytrace.Tracer.offset`) and the control variate, the clamped cosine
    about ``Rᵀn`` (out_coeffs = factor · y(Rᵀn), :func:`prtusd.shmath.zonal.rotate_zonal`)."""
    t = positions.shape[0]
    k = bands * bands
    for i in range(t):
        nx, ny, nz = np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2])
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length > 0.0:
            nx, ny, nz = nx / length, ny / length, nz / length
        else:
            nx, ny, nz = 0.0, 0.0, 0.0
        lx = nx * rotation[0, 0] + ny * rotation[1, 0] + nz * rotation[2, 0]
        ly = nx * rotation[0, 1] + ny * rotation[1, 1] + nz * rotation[2, 1]
        lz = nx * rotation[0, 2] + ny * rotation[1, 2] + nz * rotation[2, 2]
        out_local[i, 0], out_local[i, 1], out_local[i, 2] = lx, ly, lz
        gx, gy, gz = np.float64(geo_normals[i, 0]), np.float64(geo_normals[i, 1]), np.float64(geo_normals[i, 2])
        side = epsilon if gx * nx + gy * ny + gz * nz >= 0.0 else -epsilon
        out_origins[i, 0] = np.float32(np.float64(positions[i, 0]) + side * gx)
        out_origins[i, 1] = np.float32(np.float64(positions[i, 1]) + side * gy)
        out_origins[i, 2] = np.float32(np.float64(positions[i, 2]) + side * gz)
        for j in range(k):
            out_coeffs[i, j] = 0.0
        _add_basis(lx, ly, lz, bands, scale, first, ta, tb, out_coeffs, i, False, out_coeffs)
        for j in range(k):
            out_coeffs[i, j] *= factor[j]


@_jit
def fill_rays(origins, local, texels, rows, base1, base2, u0, cphi, sphi, rotation, rotate,
              out_origins, out_dirs, out_world):
    """Fill a batch of ``len(rows)·n`` rays, texel-major (module docs).

    For each texel row: the Cranley–Patterson shift and azimuth rotation from
    its hashes (``mix64(base ^ texel)``, streams 1 and 2), Duff's frame about its
    prim-frame normal ``local[row]``, then per sample the rotated Hammersley point
    ``u0, cphi, sphi`` (n,) float32 lifted to the hemisphere in float32
    (:func:`prtusd.shmath.sampling.texel_directions`' arithmetic). Writes
    out_origins (``origins[row]``), out_dirs (prim-frame directions) and, with
    ``rotate``, out_world = R d (float64 product, rounded); each (≥ t·n, 3) float32.
    """
    t = rows.shape[0]
    n = u0.shape[0]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    two_pi = 2.0 * np.pi
    radius, height = np.empty(n, np.float32), np.empty(n, np.float32)
    for i in range(t):
        row = rows[i]
        tex = np.uint64(texels[row])
        shift = np.float32(np.float64(_mix64(np.uint64(base1) ^ tex) >> _S11) * _INV53)
        alpha = two_pi * (np.float64(_mix64(np.uint64(base2) ^ tex) >> _S11) * _INV53)
        ca, sa = np.cos(alpha), np.sin(alpha)
        nx, ny, nz = local[row, 0], local[row, 1], local[row, 2]
        sign = 1.0 if nz >= -_BRANCH else -1.0
        a = -1.0 / (sign + nz)
        b = nx * ny * a
        tx, ty, tz = 1.0 + sign * nx * nx * a, sign * b, -sign * nx
        bx, by, bz = b, sign + ny * ny * a, -ny
        f00, f01, f02 = np.float32(ca * tx + sa * bx), np.float32(ca * ty + sa * by), np.float32(ca * tz + sa * bz)
        f10, f11, f12 = np.float32(ca * bx - sa * tx), np.float32(ca * by - sa * ty), np.float32(ca * bz - sa * tz)
        f20, f21, f22 = np.float32(nx), np.float32(ny), np.float32(nz)
        ox, oy, oz = origins[row, 0], origins[row, 1], origins[row, 2]
        for j in range(n):                  # the square roots first: this loop vectorizes
            u = u0[j] + shift
            u = u - one if u >= one else u
            radius[j] = np.sqrt(u)
            w = one - u
            height[j] = np.sqrt(w if w > zero else zero)
        for j in range(n):
            k = i * n + j
            lx = radius[j] * cphi[j]
            ly = radius[j] * sphi[j]
            lz = height[j]
            dx = lx * f00 + ly * f10 + lz * f20
            dy = lx * f01 + ly * f11 + lz * f21
            dz = lx * f02 + ly * f12 + lz * f22
            out_dirs[k, 0] = dx
            out_dirs[k, 1] = dy
            out_dirs[k, 2] = dz
            out_origins[k, 0] = ox
            out_origins[k, 1] = oy
            out_origins[k, 2] = oz
            if rotate:
                ex, ey, ez = np.float64(dx), np.float64(dy), np.float64(dz)
                out_world[k, 0] = np.float32(rotation[0, 0] * ex + rotation[0, 1] * ey + rotation[0, 2] * ez)
                out_world[k, 1] = np.float32(rotation[1, 0] * ex + rotation[1, 1] * ey + rotation[1, 2] * ez)
                out_world[k, 2] = np.float32(rotation[2, 0] * ex + rotation[2, 1] * ey + rotation[2, 2] * ez)


@_jit
def accumulate(occluded, dirs, n, rows, plain, decide, threshold, bands, scale, first, ta, tb,
               s1, s2, squares, hits):
    """Sum the chosen rays of a batch of ``len(rows)`` texels × ``n`` rays (module docs).

    occluded (≥ t·n,) bool and dirs (≥ t·n, 3) float32, texel-major; rows (t,) the
    texels' rows in plain (T,) bool, s1, s2 (T, B²) float64 and hits (T,) int64,
    which are added to. With ``decide`` a texel's estimator is set first:
    plain where more than ``threshold`` of its rays are occluded. Chosen rays:
    the occluded ones of a control-variate texel, the visible ones of a plain one.
    """
    t = rows.shape[0]
    k = bands * bands
    index = np.empty(n, np.int64)
    y = np.empty(25)
    g1, g2 = np.zeros(25), np.zeros(25)
    for i in range(t):
        row = rows[i]
        start = i * n
        if decide:
            count = 0
            for j in range(n):
                count += occluded[start + j]
            plain[row] = count > threshold
        want = not plain[row]
        chosen = 0
        for j in range(n):                  # the chosen rays' indices, in sample order, without branches
            index[chosen] = start + j
            chosen += occluded[start + j] == want
        if bands > FAST_BANDS:
            for q in range(chosen):
                d = index[q]
                _add_basis(np.float64(dirs[d, 0]), np.float64(dirs[d, 1]), np.float64(dirs[d, 2]), bands,
                           scale, first, ta, tb, s1, row, squares, s2)
        elif chosen and not squares:
            _sum5(dirs, index, chosen, _POLY, g1)
            for j in range(k):
                s1[row, j] += g1[j]
        elif chosen:
            g1[:] = 0.0
            g2[:] = 0.0
            for q in range(chosen):
                d = index[q]
                _basis5(np.float64(dirs[d, 0]), np.float64(dirs[d, 1]), np.float64(dirs[d, 2]), _POLY, y)
                for j in range(k):
                    g1[j] += y[j]
                if squares:
                    for j in range(k):
                        g2[j] += y[j] * y[j]
            for j in range(k):
                s1[row, j] += g1[j]
                if squares:
                    s2[row, j] += g2[j]
        hits[row] += chosen


@_jit
def finish(coeffs, plain, s1, hits, rays, bands, out):
    """The tile's (t, k + B + 1) float32 result (:func:`prtusd.bake.transfer.transfer_tile`):
    ``c − π/N·Σg`` (control variate) or ``π/N·Σg`` (plain), per band the noise power
    ``Σ_m Var(T̂_lm)`` with ``Σ_m Σ_s g_lm² = hits·(2l+1)/(4π)``, the rays traced."""
    t = coeffs.shape[0]
    k = bands * bands
    for i in range(t):
        n = np.float64(rays[i])
        f = np.pi / n if rays[i] > 0 else 0.0
        for j in range(k):
            v = s1[i, j] * f
            out[i, j] = np.float32(v if plain[i] else coeffs[i, j] - v)
        for l in range(bands):
            ss = 0.0
            for j in range(l * l, (l + 1) * (l + 1)):
                ss += s1[i, j] * s1[i, j]
            squares = np.float64(hits[i]) * ((2 * l + 1) / (4.0 * np.pi))
            spread = max(squares - ss / max(n, 1.0), 0.0)
            out[i, k + l] = np.float32(np.pi ** 2 * spread / (max(n - 1.0, 1.0) * n) if n > 1 else 0.0)
        out[i, k + bands] = np.float32(n)


@_jit
def unconverged(active, s1, s2, rays, tolerance2):
    """The texels of ``active`` whose largest ``Var(T̂_i) = π²/N·(Σg² − (Σg)²/N)/(N − 1)`` is ≥ ``tolerance2``."""
    keep = np.zeros(active.shape[0], np.bool_)
    k = s1.shape[1]
    for a in range(active.shape[0]):
        i = active[a]
        n = np.float64(rays[i])
        if n <= 1:
            continue
        for j in range(k):
            spread = max(s2[i, j] - s1[i, j] * s1[i, j] / n, 0.0)
            if np.pi ** 2 * spread / ((n - 1.0) * n) >= tolerance2:
                keep[a] = True
                break
    return active[keep]


# ----------------------------------------------------------------- buffers

_LOCAL = threading.local()


def ray_buffers(count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """This thread's (count, 3) float32 origin, direction and world-direction buffers (grown, never shrunk)."""
    have = getattr(_LOCAL, "buffers", None)
    if have is None or len(have[0]) < count:
        size = max(count, 1)
        have = _LOCAL.buffers = tuple(np.empty((size, 3), np.float32) for _ in range(3))
    return have[0][:count], have[1][:count], have[2][:count]


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on a tiny batch, for timing the first call apart."""
    if numba is None:  # pragma: no cover
        return
    tables = cached_tables(2)
    t, k = 1, 4
    org, local, coeffs = np.zeros((t, 3), np.float32), np.zeros((t, 3)), np.zeros((t, k))
    prepare(np.zeros((t, 3)), np.ones((t, 3)), np.ones((t, 3)), np.eye(3), 1e-5,
            np.ones(k), 2, *tables, org, local, coeffs)
    rows, texels = np.zeros(t, np.int64), np.zeros(t, np.int64)
    r_org, r_dirs, r_world = ray_buffers(2)
    u = np.zeros(2, np.float32)
    fill_rays(org, local, texels, rows, np.uint64(1), np.uint64(2), u, u, u, np.eye(3), True, r_org, r_dirs, r_world)
    plain, hits, s1 = np.zeros(t, np.bool_), np.zeros(t, np.int64), np.zeros((t, k))
    accumulate(np.ones(2, np.bool_), r_dirs, 2, rows, plain, True, 1, 2, *tables, s1, s1.copy(), True, hits)
    accumulate(np.ones(2, np.bool_), r_dirs, 2, rows, plain, False, 1, 2, *tables, s1, s1, False, hits)
    unconverged(rows, s1, s1, hits, 1.0)
    finish(coeffs, plain, s1, hits, hits, 2, np.zeros((t, k + 3), np.float32))
