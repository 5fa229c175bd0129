"""The glossy lobe's share of the bake's band weights: ``max ‖(Lρ)_l‖`` over normals and views.

What :func:`prtusd.bake.choices.band_weights` weighs a material's glossy
term with (its module docs hold the bound): ρ the renderer's GGX lobe
(:func:`prtusd.shmath.ggx_table.lobe_sh_axes`, Fresnel inside, plus the
clearcoat's lobe) at every :data:`LOBE_DIRECTIONS` Fibonacci normal and
:data:`LOBE_VIEW_COSINES` view angle (:func:`ggx_glossy_norms`), or the
cosⁿ lobe about each Fibonacci reflection direction (:func:`phong_norms`).
``(Lρ) = ρ M`` with ``M = triple.tpfl_matrix(L)`` of the luminance light.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath import brdf, color, ggx_table, sampling, zonal
from prtusd.shmath.vec import unit

#: Normals (and, for the cosⁿ lobe, reflection directions) the glossy band weights take their max over.
LOBE_DIRECTIONS = 50
#: View angles n·v the GGX band weights take their max over, per normal.
LOBE_VIEW_COSINES = (0.1, 0.4, 0.7, 1.0)


def fibonacci_directions(count: int) -> np.ndarray:
    """(count, 3) float64 unit directions spread evenly over the sphere (Fibonacci lattice).

    ``z_i = 1 − (2i + 1)/count``, azimuth ``i·π(3 − √5)``: each point stands
    for an equal area 4π/count.
    """
    i = np.arange(count, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / count
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def glossy_norms(lrho: np.ndarray, bands: int) -> np.ndarray:
    """(B,) per band, the largest norm over the rows of ``lrho`` (N, B²)."""
    return np.sqrt(np.add.reduceat(lrho * lrho, np.arange(bands) ** 2, axis=1)).max(axis=0)


def phong_norms(material, m: np.ndarray, bands: int) -> np.ndarray:
    """``max_r ‖(Lρ_r)_l‖``, ρ_r the cosⁿ lobe about each Fibonacci r (M symmetric: (Mρ)ᵀ = ρᵀM)."""
    rho = zonal.rotate_zonal(brdf.lobe_zonal(material, bands), fibonacci_directions(LOBE_DIRECTIONS))
    return glossy_norms(rho @ m, bands)


def ggx_views(count: int = LOBE_DIRECTIONS, cosines=LOBE_VIEW_COSINES) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) normals and (N, 3) views: every Fibonacci normal with a view at each n·v of ``cosines``.

    The view's tangent part is each normal's first frame tangent
    (:func:`prtusd.shmath.sampling.orthonormal_frames`): the lobe's band
    norms do not change under rotation about n, so any tangent serves.
    """
    n = fibonacci_directions(count)
    t, _ = sampling.orthonormal_frames(n)
    mu = np.asarray(cosines, np.float64)
    nn, tt = (np.repeat(x, mu.size, axis=0) for x in (n, t))
    c = np.tile(mu, n.shape[0])[:, None]
    return nn, unit(c * nn + np.sqrt(np.maximum(0.0, 1.0 - c * c)) * tt)


def ggx_glossy_norms(material, m: np.ndarray, bands: int, f0: np.ndarray) -> np.ndarray:
    r"""``max_(n,v) ‖(Lρ)_l‖`` with ρ the renderer's m-complete GGX lobe (Fresnel inside, so no ``w_s``).

    ρ = :func:`prtusd.shmath.ggx_table.lobe_sh_axes` at the material's
    roughness and the luminance of F0 (ρ is linear in F0 and the Rec. 709
    weights sum to 1, so that is the luminance of the RGB lobe), over
    :func:`ggx_views`, plus the clearcoat's lobe where there is one
    (:func:`prtusd.shmath.brdf.clearcoat`). ``m``: ``tpfl_matrix`` of the luminance light. Bands
    beyond the table (l ≥ :data:`prtusd.shmath.ggx_table.TABLE_BANDS`, which
    the GGX renderer cannot shade) take the Phong lobe's weights, ``lum(F̄)·max_r ‖(Lρ_r)_l‖``.
    """
    nb = min(bands, ggx_table.TABLE_BANDS)
    n, v = ggx_views()
    f0_lum = float(np.asarray(f0, np.float64) @ color.LUMINANCE)
    rho = ggx_table.lobe_sh_axes(n, v, float(material.roughness), np.full(3, f0_lum), nb)[:, :, 0]
    coat, coat_roughness, coat_f0 = brdf.clearcoat(material)
    if coat > 0.0:                                  # the clearcoat's white lobe adds to ρ (docs/conventions.md)
        rho = rho + coat * ggx_table.lobe_sh_axes(n, v, coat_roughness, np.full(3, coat_f0), nb)[:, :, 0]
    out = np.zeros(bands)
    out[:nb] = glossy_norms(rho @ m[:nb * nb, :nb * nb], nb)
    if bands > nb:
        out[nb:] = (f0_lum + (1.0 - f0_lum) / 21.0) * phong_norms(material, m, bands)[nb:]
    return out
