r"""UsdPreviewSurface as prtusd shades it: Fresnel, the glossy lobe, the BRDF.

The one place the material model lives. The renderer's GLSL (TP/TPFL), the
inter-reflection bake and ``prtusd reference`` all follow these functions, so
the difference between a PRT frame and the reference is PRT's own error (SH
band limit, transfer noise, texture resolution), never a material mismatch.

Model (docs/conventions.md, "shading")
---------------------------
At a surface point with unit shading normal ``n``, unit direction toward the
viewer ``v`` and incident direction ``ω``

.. math::

    L_o = \int L(\omega)\,V(\omega)\,f(\omega)\,\max(0, n\cdot\omega)\,d\omega,
    \qquad
    f(\omega) = \underbrace{(1-m)(1-F)\,\frac{a}{\pi}}_{k_d/\pi}
    + F\,\frac{e+2}{2\pi}\max(0, r\cdot\omega)^{e}

with albedo ``a`` (``diffuseColor``), ``m`` the effective metallic,
``F = Schlick(F0, n·v)``, ``r = 2(n·v)n − v`` the reflection of the view
vector (GLSL ``reflect(-v, n)``) and ``e`` the lobe exponent. ``f`` holds
**no cosine**: the cosine ``max(0, n·ω)`` is the transfer's (T carries it),
so the glossy lobe ρ is the BRDF slice alone, normalized as a BRDF,
:math:`\int \rho\,(r\cdot\omega)\,d\omega = 1` over the lobe's hemisphere.
Projected on SH this is the shading of docs/conventions.md,

.. math::

    L_o = (1-m)(1-F)\frac{a}{\pi}\sum_i L_i T_i
    + F \sum_{ijk} C_{ijk} L_i T_j \rho_k,
    \qquad \rho_{lm} = \sqrt{4\pi/(2l+1)}\,z_l\,y_{lm}(r),

:func:`shade_reference`. The lobe is not clipped to the normal's hemisphere
(ρ is a function of ``r`` alone); the integrand's ``max(0, n·ω)`` clips it,
in PRT through T and in the reference pointwise: the two agree.

Parameters, in order of use
---------------------------
Effective metallic
    ``metallic`` clipped to [0, 1]; **0 in the specular workflow**, where
    UsdPreviewSurface ignores ``metallic`` (its specification:
    "useSpecularWorkflow … metallic is ignored").
F0
    Dielectric ``((ior − 1)/(ior + 1))²`` (ior 1.5 → 0.04) in the metallic
    workflow, ``specularColor`` (clipped to [0, 1]) in the specular
    workflow; then mixed toward the albedo by the effective metallic,
    ``F0 = lerp(F0_dielectric, albedo, m)`` (so metallic 1 gives F0 = albedo).
Fresnel
    Schlick 1994, ``F = F0 + (1 − F0)(1 − c)^5`` with ``c = clip(n·v, 0, 1)``
    (a normal facing away from the viewer gives c = 0, F = 1), per point.
Diffuse weight
    ``(1 − m)(1 − F)`` per channel (:func:`diffuse_weight`).
Lobe exponent
    :func:`prtusd.shmath.zonal.roughness_to_exponent`: ``α = roughness²``,
    ``e = 2/α² − 2`` (Walter et al. 2007's Phong–Beckmann match), clipped to
    [0, 1e6]. Roughness 1 gives e = 0 (ρ = 1/π over r's hemisphere);
    roughness below ≈ 0.0376 gives e = :data:`prtusd.shmath.zonal.EXPONENT_MAX` = 1e6,
    the **mirror limit**: its SH coefficients equal a delta's to 2e-4 at
    ≤ 20 bands, and the reference samples it exactly (:func:`prtusd.shmath.brdf_sampling.sample_lobe`
    draws ``cos θ = u^{1/(e+1)}`` in log space, finite for any e), so a
    mirror needs no special case anywhere.
Zonal coefficients
    :func:`prtusd.shmath.zonal.cosine_power_zonal`, the exact closed form of
    :math:`\int_0^1 x^e P_l(x)\,dx` (Gradshteyn–Ryzhik 7.126.2), optionally
    multiplied by a window σ_l (:func:`prtusd.shmath.zonal.window`: Hann or Lanczos)
    to tame ringing; σ_0 = 1 keeps the lobe's mean.

diffuseColor textures
---------------------
The albedo where ``diffuseColor`` is textured is :mod:`prtusd.usd.material`'s
(:func:`prtusd.usd.material.load_albedo_texture`,
:func:`prtusd.usd.material.sample_albedo`: scale, bias, sRGB decoding,
wrapping, bilinear at ``st`` as the renderer samples it). The renderer
mipmaps; the reference supersamples the pixel instead.

Pointwise evaluation for Monte Carlo
------------------------------------
:mod:`prtusd.shmath.brdf_sampling` (:class:`prtusd.shmath.brdf_sampling.PointBRDF`)
evaluates and samples this BRDF at shading points for the reference and
its MIS, with these same parameters.

References
----------
- C. Schlick, "An Inexpensive BRDF Model for Physically-based Rendering",
  Computer Graphics Forum 13(3), 1994.
- B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet Models for
  Refraction through Rough Surfaces", EGSR 2007 (eq. 30, Phong ↔ Beckmann).
- B. Burley, "Physically-Based Shading at Disney", SIGGRAPH 2012 course
  (α = roughness²).
- E. Lafortune, Y. Willems, "Using the Modified Phong Reflectance Model for
  Physically Based Rendering", KU Leuven CW 197, 1994 (cosⁿ lobe sampling).
- Pixar, "UsdPreviewSurface Specification" (inputs, specular workflow).
- E. Veach, *Robust Monte Carlo Methods for Light Transport Simulation*,
  PhD thesis, Stanford 1997 (multiple importance sampling).
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath import sh, triple, zonal
from prtusd.shmath.vec import unit

# --------------------------------------------------------------------------
# material parameters


def effective_metallic(material) -> float:
    """``metallic`` clipped to [0, 1]; 0 in the specular workflow (the spec ignores it there)."""
    if material.use_specular_workflow:
        return 0.0
    return float(np.clip(material.metallic, 0.0, 1.0))


def fresnel_f0_dielectric(material) -> np.ndarray:
    """(3,) float64 F0 before the metallic mix: from ``ior`` or ``specularColor``."""
    if material.use_specular_workflow:
        return np.clip(np.broadcast_to(np.asarray(material.specular_color, np.float64), (3,)), 0.0, 1.0)
    ior = float(material.ior)
    denom = ior + 1.0
    f0 = ((ior - 1.0) / denom) ** 2 if denom != 0.0 else 1.0
    return np.full(3, min(max(f0, 0.0), 1.0))


def fresnel_f0(material, albedo: np.ndarray | None = None) -> np.ndarray:
    """F0 = lerp(F0_dielectric, albedo, metallic).

    Parameters
    ----------
    material : prtusd.usd.material.Material
    albedo : (3,) or (N, 3) array, optional
        The albedo at the shading points (a textured diffuseColor); default
        the material's constant ``diffuse_color``.

    Returns
    -------
    (3,) or (N, 3) float64
    """
    a = np.asarray(material.diffuse_color if albedo is None else albedo, dtype=np.float64)
    m = effective_metallic(material)
    return (1.0 - m) * fresnel_f0_dielectric(material) + m * a


def clearcoat(material) -> tuple[float, float, float]:
    """The clearcoat lobe ``(weight, roughness, F0)``: UsdPreviewSurface's second, white GGX lobe.

    As Storm's ``previewSurface.glslfx`` evaluates it: ``weight·f_s`` with
    f_s the GGX specular of ``clearcoatRoughness`` and Schlick's F0 =
    ((1 − ior)/(1 + ior))² (0.04 at the default ior 1.5; the spec: ior is
    "including the clearcoat"), F90 = 1, added to the base lobes (the base is
    not dimmed). The weight is ``clearcoat`` clipped to [0, 1].
    """
    ior = float(material.ior)
    f0 = ((ior - 1.0) / (ior + 1.0)) ** 2 if ior + 1.0 != 0.0 else 1.0
    return (float(np.clip(getattr(material, "clearcoat", 0.0), 0.0, 1.0)),
            float(np.clip(getattr(material, "clearcoat_roughness", 0.01), 0.0, 1.0)), min(max(f0, 0.0), 1.0))


def schlick(f0: np.ndarray, cos_nv) -> np.ndarray:
    """Schlick's Fresnel ``F0 + (1 − F0)(1 − c)^5``, ``c = clip(cos_nv, 0, 1)``.

    Parameters
    ----------
    f0 : (3,) or (N, 3) array
    cos_nv : float or (N,) array
        ``n·v``.

    Returns
    -------
    (3,) or (N, 3) float64 (broadcast of the two)
    """
    c = np.clip(np.asarray(cos_nv, dtype=np.float64), 0.0, 1.0)[..., None]
    f0 = np.asarray(f0, dtype=np.float64)
    return f0 + (1.0 - f0) * (1.0 - c) ** 5


def reflect(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Reflection of the view vector about the normal, ``r = 2(n·v)n − v`` (GLSL ``reflect(-v, n)``).

    v, n : (..., 3) unit vectors (v toward the viewer). Returns (..., 3) unit.
    """
    v = np.asarray(v, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    return 2.0 * np.sum(n * v, axis=-1, keepdims=True) * n - v


def diffuse_weight(material, F: np.ndarray) -> np.ndarray:
    """``(1 − m)(1 − F)``, the weight of ``albedo/π`` (m the effective metallic).

    F : (3,) or (N, 3) array. Returns the same shape, float64.
    """
    return (1.0 - effective_metallic(material)) * (1.0 - np.asarray(F, dtype=np.float64))


def lobe_exponent(material) -> float:
    """cosⁿ exponent of the glossy lobe from ``roughness`` (:func:`prtusd.shmath.zonal.roughness_to_exponent`)."""
    return float(zonal.roughness_to_exponent(material.roughness))


def _window_factors(window, bands: int) -> np.ndarray:
    if window is None:
        return np.ones(bands)
    if isinstance(window, str):
        return zonal.window(bands, window)
    w = np.asarray(window, dtype=np.float64)
    if w.shape != (bands,):
        raise ValueError(f"window factors must have shape ({bands},), got {w.shape}.")
    return w


def lobe_zonal(material, bands: int, window=None) -> np.ndarray:
    """Zonal coefficients of the material's glossy lobe ``(e+2)/(2π)·max(0, cos θ)^e``.

    Parameters
    ----------
    material : prtusd.usd.material.Material
    bands : int
    window : None, str or (B,) array
        None (no window), a :func:`prtusd.shmath.zonal.window` kind (``"hann"``,
        ``"lanczos"``, ``"none"``) or the σ_l factors themselves.

    Returns
    -------
    (B,) float64
    """
    return zonal.cosine_power_zonal(lobe_exponent(material), bands) * _window_factors(window, bands)


def lobe_sh(material, r_dirs: np.ndarray, bands: int, window=None) -> np.ndarray:
    """SH of the glossy lobe about each reflection direction.

    ``ρ_lm = √(4π/(2l+1))·z_l·y_lm(r)``.

    Parameters
    ----------
    material : prtusd.usd.material.Material
    r_dirs : (N, 3) array
        Unit reflection directions (:func:`reflect`).
    bands : int
    window : see :func:`lobe_zonal`

    Returns
    -------
    (N, B²) float64
    """
    r = np.atleast_2d(np.asarray(r_dirs, dtype=np.float64))
    return zonal.rotate_zonal(lobe_zonal(material, bands, window), r, np.float64)




def shade_reference(L: np.ndarray, T: np.ndarray, n: np.ndarray, v: np.ndarray, material, *,
                    albedo: np.ndarray | None = None, window=None) -> np.ndarray:
    """The shading expression (docs/conventions.md) in float64: the ground truth for the GLSL.

    ``Lo = (1−m)(1−F)·albedo/π·Σ_i L_i T_i + F·Σ_ijk C_ijk L_i T_j ρ_k``,
    ``F = Schlick(F0, n·v)``, ρ the lobe about ``reflect(v, n)``.

    Parameters
    ----------
    L : (k, 3) array
        Light SH (RGB, world space, scale applied).
    T : (k,) or (N, k) array
        Transfer at the points.
    n : (3,) or (N, 3) array
        Shading normals (normalized here).
    v : (3,) or (N, 3) array
        Directions toward the viewer (normalized here).
    material : prtusd.usd.material.Material
    albedo : (3,) or (N, 3) array, optional
        Albedo at the points (default the material's ``diffuse_color``).
    window : see :func:`lobe_zonal`

    Returns
    -------
    (N, 3) float64
    """
    L = np.asarray(L, dtype=np.float64)
    T2 = np.atleast_2d(np.asarray(T, dtype=np.float64))
    n2 = unit(np.atleast_2d(np.asarray(n, dtype=np.float64)))
    v2 = unit(np.atleast_2d(np.asarray(v, dtype=np.float64)))
    count = max(T2.shape[0], n2.shape[0], v2.shape[0])
    T2 = np.broadcast_to(T2, (count, T2.shape[1]))
    n2 = np.broadcast_to(n2, (count, 3))
    v2 = np.broadcast_to(v2, (count, 3))
    bands = sh.bands_of(L.shape[0])
    a = np.broadcast_to(np.asarray(material.diffuse_color if albedo is None else albedo, np.float64),
                        (count, 3))
    F = schlick(fresnel_f0(material, a), np.sum(n2 * v2, axis=1))
    diffuse = diffuse_weight(material, F) * a / math.pi * (T2 @ L)
    rho = lobe_sh(material, reflect(v2, n2), bands, window)
    glossy = F * triple.triple_product(L, T2, rho)
    return diffuse + glossy


# ----------------------------------------------------------------- run time

def shade_indirect(t1: np.ndarray, n: np.ndarray, v: np.ndarray, material, *, scale=1.0,
                   albedo: np.ndarray | None = None, model: str = "full", window=None) -> np.ndarray:
    r"""The indirect radiance a renderer adds from T1, in float64 (the ground truth for the GLSL).

    docs/conventions.md, "inter-reflection T1", with ``s`` the dome's current
    ``intensity·2^exposure·color`` (T1 is stored per unit scale):

    - ``model="full"`` (TP/TPFL):
      ``s·[(1−m)(1−F)·albedo/π·√(4π)·T1_00 + F·Σ_i T1_i ρ_i]``, F and ρ as
      :func:`prtusd.shmath.brdf.shade_reference` (Schlick at n·v, the lobe about
      ``reflect(v, n)``);
    - ``model="diffuse"`` (``--method diffuse``): ``s·albedo/π·√(4π)·T1_00``.

    Parameters
    ----------
    t1 : (k, 3) or (N, k, 3) array
        T1 at the points, per unit light scale.
    n, v : (3,) or (N, 3) array
        Shading normals and directions toward the viewer (normalized here).
    material : prtusd.usd.material.Material
    scale : float or (3,) array
    albedo : (3,) or (N, 3) array, optional
        Default the material's ``diffuse_color``.
    model : {"full", "diffuse"}
    window : see :func:`prtusd.shmath.brdf.lobe_zonal`

    Returns
    -------
    (N, 3) float64
    """
    t1 = np.asarray(t1, dtype=np.float64)
    t1 = t1[None] if t1.ndim == 2 else t1
    n2 = np.atleast_2d(np.asarray(n, dtype=np.float64))
    v2 = np.atleast_2d(np.asarray(v, dtype=np.float64))
    n2, v2 = unit(n2), unit(v2)
    count = max(t1.shape[0], n2.shape[0], v2.shape[0])
    t1 = np.broadcast_to(t1, (count,) + t1.shape[1:])
    n2, v2 = np.broadcast_to(n2, (count, 3)), np.broadcast_to(v2, (count, 3))
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    a = np.broadcast_to(np.asarray(material.diffuse_color if albedo is None else albedo, np.float64), (count, 3))
    irradiance = math.sqrt(4.0 * math.pi) * t1[:, 0, :]                # T1 holds the cosine already
    if model == "diffuse":
        return s * a / math.pi * irradiance
    if model != "full":
        raise ValueError(f"model must be 'full' or 'diffuse', got {model!r}")
    F = schlick(fresnel_f0(material, a), np.sum(n2 * v2, axis=1))
    rho = lobe_sh(material, reflect(v2, n2), sh.bands_of(t1.shape[1]), window)   # (N, k)
    glossy = np.einsum("nk,nkc->nc", rho, t1)
    return s * (diffuse_weight(material, F) * a / math.pi * irradiance + F * glossy)
