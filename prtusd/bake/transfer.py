"""The T0 kernel: SH of visibility × cosine for a run of texels (the paper's Alg. 1, per texel).

Estimator (docs/conventions.md, "Transfer T0"): the unshadowed clamped
cosine is a control variate,

    T_i = c_i(n) − (π/N) Σ_s (1 − V(ω_s)) y_i(ω_s),   ω_s ~ cos θ / π,

where ``c_i(n)`` are the closed-form clamped-cosine coefficients rotated to
the texel's shading normal (:func:`prtusd.shmath.zonal.rotate_zonal`). It is
exact where nothing occludes, and only occluded rays need SH evaluation. A
texel whose rays are mostly occluded uses the plain estimator
``T_i = (π/N) Σ_s V(ω_s) y_i(ω_s)`` over its visible rays instead: both are
unbiased, they differ by the pattern's quadrature error of the unshadowed
cosine (independent of V), and SH evaluation never exceeds half the rays.

:func:`transfer_tile` traces a tile's rays (origins from
:meth:`prtusd.geometry.raytrace.Tracer.offset`) with fixed sampling, or
adaptively in rounds (:func:`first_round_samples`, :func:`round_key`) until
every coefficient's standard error is under the tolerance, and returns the
coefficients with each band's noise power and the rays traced;
:func:`split_tile` splits that array. Determinism: a texel's rays depend on
``(seed, prim key, texel index)`` alone
(:func:`prtusd.shmath.sampling.texel_directions`), never on the tile, the
threads, the shards or the workers.

Frame: with ``frame`` R (the prim's own frame, :func:`prtusd.usd.xform.prim_frame`)
the coefficients are those of the prim-frame function, ``T_i = ∫ V(ω) max(n·ω, 0)
y_i(Rᵀω) dω``: the directions are generated about the prim-frame normal ``Rᵀn``
(so a rigidly moved prim draws the very same prim-frame directions), traced as
``R d`` in world space and projected as drawn; the control variate is the
clamped cosine about ``Rᵀn``. R = I (or None) is the world-frame computation,
bit for bit.

Kernels: the per-ray work (directions in the texel's frame, origins, the
chosen rays' SH sums, the noise sums) runs on :mod:`prtusd.bake.kernels`
(numba, GIL-free, preallocated per-thread ray buffers, sums in sample order)
unless ``kernels="numpy"`` or ``PRTUSD_KERNELS=numpy`` selects the numpy
code kept here as the oracle. Everything above holds for both; they agree to
float32 rounding of the directions, not bit for bit (tests/test_kernels.py).

Back faces (:func:`two_sided`): a ``doubleSided`` *open* mesh (a card, a leaf:
some edge, its points welded by position, belongs to one triangle only) shows its
back, so its T0 tiles also integrate the back hemisphere (normal −n, origins
offset to the back, rays keyed by :func:`back_key`) into a second T0 of the same
UVs (:func:`transfer_tile_sides`). A closed mesh never shows a back face, so it
gets no second texture, ``doubleSided`` or not.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.bake import kernels as kernels_mod
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import sampling, sh
from prtusd.shmath.vec import unit
from prtusd.shmath.zonal import rotate_zonal

# ----------------------------------------------------------------- transfer

#: Mixed into a prim's ray key for its back-face T0 (decorrelates the two sides' rays).
BACK_KEY = 0x5BAC_F00D_2F1D_E5ED


def two_sided(mesh) -> bool:
    """Whether ``mesh`` gets a back-face T0: ``doubleSided`` and open (module docs)."""
    if not getattr(mesh, "double_sided", False) or not mesh.triangle_count:
        return False
    _, weld = np.unique(np.asarray(mesh.corner_points, np.float64), axis=0, return_inverse=True)
    tri = weld.reshape(-1)[np.asarray(mesh.triangles, np.int64)]
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 1).any())


def back_key(prim_key: int) -> int:
    """The ray key of a prim's back-face T0."""
    return (int(prim_key) ^ BACK_KEY) & 0xFFFF_FFFF_FFFF_FFFF


def transfer_tile_sides(tracer: Tracer, positions: np.ndarray, geo_normals: np.ndarray, normals: np.ndarray,
                        texels: np.ndarray, samples: int, bands: int, seed: int, prim_key: int,
                        zonal: np.ndarray, *, back: bool, **kw) -> np.ndarray:
    """:func:`transfer_tile`'s array, and with ``back`` the back side's beside it: (t, 2·(k + B + 1)).

    The back side is the same texels with both normals negated and :func:`back_key`.
    """
    front = transfer_tile(tracer, positions, geo_normals, normals, texels, samples, bands, seed, prim_key,
                          zonal, **kw)
    if not back:
        return front
    rear = transfer_tile(tracer, positions, -np.asarray(geo_normals), -np.asarray(normals), texels, samples,
                         bands, seed, back_key(prim_key), zonal, **kw)
    return np.concatenate([front, rear], axis=1)

#: π·|y_00|: how far a missed occluder of cos-weighted measure 1/n moves T_00, times n.
MISS_ERROR = float(np.sqrt(np.pi) / 2)


def first_round_samples(samples: int, tolerance: float) -> int:
    """Rays of adaptive sampling's first round: ``min(samples, max(16, ⌈MISS_ERROR/tolerance⌉))``.

    A texel whose first-round rays see no occluder has zero observed
    variance and stops, yet an occluder of cos-weighted measure under 1/n0
    can hide between n0 stratified rays, moving T_00 by up to
    ``MISS_ERROR/n0``: this n0 keeps that under the tolerance.
    """
    return int(min(samples, max(16, math.ceil(MISS_ERROR / tolerance))))


def transfer_tile(tracer: Tracer, positions: np.ndarray, geo_normals: np.ndarray, normals: np.ndarray,
                  texels: np.ndarray, samples: int, bands: int, seed: int, prim_key: int,
                  zonal: np.ndarray, *, tolerance: float | None = None,
                  min_samples: int | None = None, frame: np.ndarray | None = None,
                  epsilon: float | None = None, kernels: str | None = None) -> np.ndarray:
    r"""T0 for a run of texels, with its noise and ray count; fixed or adaptive sampling.

    Per texel the estimator (module docs) is the control variate
    ``T_i = c_i(n) − (π/N) Σ_s (1 − V_s) y_i(ω_s)`` or, where most of the
    first round's rays are occluded, the plain ``T_i = (π/N) Σ_s V_s y_i(ω_s)``.
    Both are ``a_i ± π·ḡ_i`` with ``g_s = y_i(ω_s)`` on the *chosen* rays
    (occluded ones for the control variate, visible ones for the plain
    estimator) and 0 elsewhere, so one pair of sums gives the estimate and
    its noise: the variance of the mean is

    .. math::

        \operatorname{Var}(\hat T_i) = \frac{\pi^2}{N}\,
        \frac{\sum_s g_s^2 - (\sum_s g_s)^2/N}{N - 1},

    the per-ray sample variance over N (i.i.d. rays; the rotated Hammersley
    sets are stratified, so this overestimates the true error: a
    conservative figure, about 12× the squared error of penumbra texels at
    64 rays; a half-occluded texel's T_00 has ``π·sqrt(1/(16π)/N)`` ≈ 0.028
    at N = 256, so tolerances under ≈ 0.03 send penumbras to the cap). Per band the squares need no sums: by the addition
    theorem ``Σ_m y_lm(ω)² = (2l+1)/(4π)``, so ``Σ_m Σ_s g_lm² = h·(2l+1)/(4π)``
    with h the texel's chosen rays; only the adaptive stopping rule, which
    needs each coefficient's variance, sums ``g²``. A texel whose chosen rays
    are none (nothing occludes a control-variate texel, nothing is visible
    to a plain one) has zero variance.

    Sampling
    --------
    ``tolerance`` None or 0 (fixed)
        Every texel traces exactly ``samples`` rays; on the numpy kernels the
        coefficients are bit-identical to the fixed-count implementation this
        replaced (the compiled ones agree to float32 rounding).
    ``tolerance > 0`` (adaptive, in rounds)
        Round 0 traces ``n0 = min_samples`` rays per texel (default
        :func:`first_round_samples`: ``min(samples, max(16, ⌈0.89/tolerance⌉))``,
        so that what round 0 can miss stays under the tolerance) and fixes each texel's
        estimator (the rule above, on round 0's rays). While a texel's
        largest standard error ``max_i sqrt(Var(T̂_i))`` is ≥ ``tolerance``
        and its count is under ``samples``, it gets round r + 1, which brings
        its cumulative count to ``min(n0·2^(r+1), samples)``. Each round is
        its own rotated Hammersley set keyed by :func:`round_key` (round 0
        uses ``prim_key`` itself, so round 0 alone is the fixed bake with
        ``n0`` samples); the rounds' Σg and Σg² add. A texel's result depends
        only on (seed, prim, texel index, its own convergence), never on the
        tile. Unoccluded control-variate texels and fully occluded plain ones
        have zero variance and stop after round 0. Zero *observed* variance is
        not zero error: an occluder (or gap) smaller than about one stratum
        (cos-weighted measure 1/n0) can be missed by all n0 rays, an error of
        up to about ``π·max|y_i|/n0`` (0.89/n0 on T_00); ``min_samples ≥
        0.89/tolerance`` bounds that by the tolerance.

    Parameters
    ----------
    positions : (t, 3) float64 world positions of the texels' surface points.
    geo_normals, normals : (t, 3) geometric and shading normals (unit).
    texels : (t,) int64 texel indices (row-major), the RNG counter.
    samples : int
        Rays per texel (fixed) or the cap (adaptive).
    zonal : (B,) clamped-cosine zonal coefficients.
    tolerance : float, optional
        Target standard error of every coefficient (adaptive when > 0).
    min_samples : int, optional
        Rays of round 0 (adaptive only), clipped to [1, samples].
    frame : (3, 3) array, optional
        The prim's own frame R (module docs); None: world.
    epsilon : float, optional
        The prim's ray offset (default the tracer's).
    kernels : {"numba", "numpy"}, optional
        The per-ray code (:func:`prtusd.bake.kernels.backend`; default ``$PRTUSD_KERNELS``, else
        numba): compiled batches, or the numpy oracle. Both give these results up to float32
        rounding of the directions (statistically equal, not bit for bit); each is deterministic.

    Returns
    -------
    (t, k + B + 1) float32, k = B²
        Columns ``[0:k]`` the SH coefficients of V·max(0, n·ω); ``[k:k+B]``
        per band l the noise power ``Σ_m Var(T̂_lm)``; ``k + B`` the rays
        traced. :func:`prtusd.bake.transfer.split_tile` splits it.
    """
    if tolerance is not None and not tolerance >= 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance!r}")
    if kernels_mod.backend(kernels) == "numba":
        return _compiled_tile(tracer, positions, geo_normals, normals, texels, samples, bands, seed, prim_key,
                              zonal, tolerance, min_samples, frame, epsilon)
    n = unit(np.asarray(normals, dtype=np.float64))
    frame = prim_rotation(frame)
    n_local = n if frame is None else n @ frame                  # Rᵀn per row
    coeffs = rotate_zonal(zonal, n_local)                        # control variate, exact
    origins = tracer.offset(positions, geo_normals, n, epsilon=epsilon)
    t, k = len(texels), bands * bands
    s1 = np.zeros((t, k))
    hits = np.zeros(t, dtype=np.int64)
    if not tolerance:
        dirs, occluded = _trace_round(tracer, origins, n_local, texels, samples, seed, prim_key, frame)
        # Mostly occluded texels use the plain estimator over their visible rays
        # instead: it needs SH values of the fewer rays (at most half of them).
        plain = occluded.sum(axis=1) > samples // 2
        coeffs[plain] = 0.0
        texel, g1, count, _ = _chosen_sums(dirs, np.where(plain[:, None], ~occluded, occluded), samples, bands)
        sums = g1 * (np.pi / samples)
        coeffs[texel] += np.where(plain[texel, None], sums, -sums)
        s1[texel], hits[texel] = g1, count
        rays = np.full(t, samples, dtype=np.int64)
    else:
        n0 = int(np.clip(first_round_samples(samples, tolerance) if min_samples is None else min_samples,
                         1, max(samples, 1)))
        s2 = np.zeros((t, k))
        rays = np.zeros(t, dtype=np.int64)
        plain = np.zeros(t, dtype=bool)
        active = np.arange(t)
        r = 0
        while active.size:
            total = min(n0 << r, samples)
            dirs, occluded = _trace_round(tracer, origins[active], n_local[active], texels[active],
                                          total - rays[active[0]], seed, round_key(prim_key, r), frame)
            if r == 0:
                plain = occluded.sum(axis=1) > n0 // 2
            texel, g1, count, g2 = _chosen_sums(dirs, np.where(plain[active, None], ~occluded, occluded),
                                                occluded.shape[1], bands, squares=True)
            row = active[texel]
            s1[row] += g1
            s2[row] += g2
            hits[row] += count
            rays[active] = total
            if total >= samples:
                break
            var = _mean_variance(s1[active], s2[active], rays[active])
            active = active[var.max(axis=1) >= tolerance * tolerance]
            r += 1
        coeffs[plain] = 0.0
        texel = np.flatnonzero(hits)
        sums = s1[texel] * (np.pi / rays[texel])[:, None]
        coeffs[texel] += np.where(plain[texel, None], sums, -sums)
    noise = _band_noise(s1, hits, rays, bands)
    return np.concatenate([coeffs, noise, rays[:, None]], axis=1).astype(np.float32)


#: Rays per traced batch of the compiled path: a tile's rays go in batches of whole texels of about
#: this many, so the buffers stay in cache between filling, tracing and summing.
BATCH_RAYS = 1 << 14


def _compiled_tile(tracer: Tracer, positions: np.ndarray, geo_normals: np.ndarray, normals: np.ndarray,
                   texels: np.ndarray, samples: int, bands: int, seed: int, prim_key: int, zonal: np.ndarray,
                   tolerance: float | None, min_samples: int | None, frame: np.ndarray | None,
                   epsilon: float | None) -> np.ndarray:
    """:func:`transfer_tile` on :mod:`prtusd.bake.kernels`: the same estimator, rounds and result."""
    t, k = len(texels), bands * bands
    frame = prim_rotation(frame)
    rotation = np.eye(3) if frame is None else frame
    tables = kernels_mod.cached_tables(bands)
    zonal = np.asarray(zonal, dtype=np.float64)
    factor = sh.expand_bands(zonal * np.sqrt(4.0 * np.pi / (2 * np.arange(bands) + 1)))
    origins, local, coeffs = np.empty((t, 3), np.float32), np.empty((t, 3)), np.empty((t, k))
    kernels_mod.prepare(_f64(positions), _f64(geo_normals), _f64(normals), rotation,
                        float(tracer.epsilon if epsilon is None else epsilon), factor, bands, *tables,
                        origins, local, coeffs)
    texels = np.ascontiguousarray(texels, dtype=np.int64)
    s1, s2 = np.zeros((t, k)), np.zeros((t, k))
    hits, rays = np.zeros(t, dtype=np.int64), np.zeros(t, dtype=np.int64)
    plain = np.zeros(t, dtype=bool)
    adaptive = bool(tolerance)
    n0 = samples if not adaptive else int(np.clip(
        first_round_samples(samples, tolerance) if min_samples is None else min_samples, 1, max(samples, 1)))
    active, r = np.arange(t, dtype=np.int64), 0
    while active.size:
        total = min(n0 << r, samples)
        count = total - int(rays[active[0]])
        base1, base2 = kernels_mod.stream_bases(seed, round_key(prim_key, r))
        u0, cphi, sphi = sampling.base_pattern(count)
        step = max(1, BATCH_RAYS // max(count, 1))
        for start in range(0, len(active), step):
            rows = active[start:start + step]
            org, dirs, world = kernels_mod.ray_buffers(len(rows) * count)
            kernels_mod.fill_rays(origins, local, texels, rows, base1, base2, u0, cphi, sphi,
                                  rotation, frame is not None, org, dirs, world)
            occluded = tracer.occluded(org, dirs if frame is None else world)
            kernels_mod.accumulate(occluded, dirs, count, rows, plain, r == 0, n0 // 2, bands, *tables,
                                   s1, s2 if adaptive else s1, adaptive, hits)
        rays[active] = total
        if total >= samples:
            break
        active = kernels_mod.unconverged(active, s1, s2, rays, float(tolerance) ** 2)
        r += 1
    out = np.empty((t, k + bands + 1), np.float32)
    kernels_mod.finish(coeffs, plain, s1, hits, rays, bands, out)
    return out


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def round_key(prim_key: int, r: int) -> int:
    """The sampling key of adaptive round ``r``: ``prim_key`` for round 0, else
    ``mix64(mix64(prim_key) ^ r)`` (:func:`prtusd.shmath.sampling.mix64`): a distinct
    Cranley–Patterson rotation per round, the same on every tile and worker."""
    if r == 0:
        return int(prim_key)
    return int(sampling.mix64(sampling.mix64(np.uint64(prim_key & 0xFFFFFFFFFFFFFFFF)) ^ np.uint64(r)))


def prim_rotation(frame: np.ndarray | None) -> np.ndarray | None:
    """``frame`` as float64 (3, 3), or None where it is absent or exactly the identity (the world path)."""
    if frame is None:
        return None
    frame = np.asarray(frame, dtype=np.float64)
    return None if np.array_equal(frame, np.eye(3)) else frame


def _trace_round(tracer: Tracer, origins: np.ndarray, normals: np.ndarray, texels: np.ndarray, count: int,
                 seed: int, key: int, frame: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``count`` rays per texel about the prim-frame ``normals``: prim-frame directions (t·count, 3)
    float32 and occlusion (t, count) bool of the world rays ``R d``."""
    dirs = sampling.texel_directions(count, seed, key, texels, normals).reshape(-1, 3)  # (t·N, 3)
    world = dirs if frame is None else (dirs.astype(np.float64) @ frame.T).astype(np.float32)
    occluded = tracer.occluded(np.repeat(origins, count, axis=0), world).reshape(len(texels), count)
    return dirs, occluded


def _chosen_sums(dirs: np.ndarray, chosen_mask: np.ndarray, count: int, bands: int, squares: bool = False):
    """Per texel with chosen rays: its row, Σ y_i, the number of chosen rays, Σ y_i² (``squares``, else None).

    float32 basis values (within 2e-6 of float64 at B = 5), float64 sums of them.
    """
    chosen = np.flatnonzero(chosen_mask)
    if not chosen.size:
        k = bands * bands
        return np.zeros(0, dtype=np.int64), np.zeros((0, k)), np.zeros(0, dtype=np.int64), np.zeros((0, k))
    y = sh.eval_basis(dirs[chosen], bands, dtype=np.float32)
    owner = chosen // count
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    g1 = np.add.reduceat(y, starts, axis=0, dtype=np.float64)
    g2 = None
    if squares:  # for the stopping rule only: float32 sums (1e-5 relative) at half the cost
        np.multiply(y, y, out=y)
        g2 = np.add.reduceat(y, starts, axis=0).astype(np.float64)
    return owner[starts], g1, np.diff(np.r_[starts, len(owner)]), g2


def _mean_variance(s1: np.ndarray, s2: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Var(T̂_i) = π²/N · (Σg² − (Σg)²/N)/(N − 1), (t, k) float64 (0 where N ≤ 1)."""
    n = rays.astype(np.float64)[:, None]
    spread = np.maximum(s2 - s1 * s1 / np.maximum(n, 1.0), 0.0)
    return np.where(n > 1, (np.pi ** 2) * spread / (np.maximum(n - 1.0, 1.0) * n), 0.0)


def _band_noise(s1: np.ndarray, hits: np.ndarray, rays: np.ndarray, bands: int) -> np.ndarray:
    """(t, B) ν_l = Σ_m Var(T̂_lm), with Σ_m Σ_s g_lm² = hits·(2l+1)/(4π) (addition theorem)."""
    n = rays.astype(np.float64)[:, None]
    l = np.arange(bands)
    squares = hits.astype(np.float64)[:, None] * ((2 * l + 1) / (4.0 * np.pi))
    spread = np.maximum(squares - np.add.reduceat(s1 * s1, l ** 2, axis=1) / np.maximum(n, 1.0), 0.0)
    return np.where(n > 1, (np.pi ** 2) * spread / (np.maximum(n - 1.0, 1.0) * n), 0.0)


# --------------------------------------------------------------------------
# transfer tiles


def split_tile(arr: np.ndarray, bands: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split :func:`prtusd.bake.transfer.transfer_tile`'s array into its three parts.

    Parameters
    ----------
    arr : (t, k + B + 1) array
    bands : int
        B, with k = B².

    Returns
    -------
    coeffs : (t, k) float32 views
    noise : (t, B) per-band noise power Σ_m Var(T̂_lm)
    rays : (t,) int64 rays traced per texel
    """
    k = bands * bands
    arr = np.asarray(arr)
    if arr.ndim != 2 or arr.shape[1] != k + bands + 1:
        raise ValueError(f"a {bands}-band tile has {k + bands + 1} columns, got shape {arr.shape}")
    return arr[:, :k], arr[:, k:k + bands], np.rint(arr[:, k + bands]).astype(np.int64)
