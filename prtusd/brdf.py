r"""UsdPreviewSurface as prtusd shades it: Fresnel, the glossy lobe, the BRDF.

The one place the material model lives. The renderer's GLSL (TP/TPFL), the
inter-reflection bake and ``prtusd reference`` all follow these functions, so
the difference between a PRT frame and the reference is PRT's own error (SH
band limit, transfer noise, texture resolution), never a material mismatch.

Model (DESIGN.md "shading")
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
Projected on SH this is DESIGN.md's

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
    :func:`prtusd.sh.roughness_to_exponent`: ``α = roughness²``,
    ``e = 2/α² − 2`` (Walter et al. 2007's Phong–Beckmann match), clipped to
    [0, 1e6]. Roughness 1 gives e = 0 (ρ = 1/π over r's hemisphere);
    roughness below ≈ 0.0376 gives e = :data:`prtusd.sh.EXPONENT_MAX` = 1e6,
    the **mirror limit**: its SH coefficients equal a delta's to 2e-4 at
    ≤ 20 bands, and the reference samples it exactly (:func:`sample_lobe`
    draws ``cos θ = u^{1/(e+1)}`` in log space, finite for any e), so a
    mirror needs no special case anywhere.
Zonal coefficients
    :func:`prtusd.sh.cosine_power_zonal`, the exact closed form of
    :math:`\int_0^1 x^e P_l(x)\,dx` (Gradshteyn–Ryzhik 7.126.2), optionally
    multiplied by a window σ_l (:func:`prtusd.sh.window`: Hann or Lanczos)
    to tame ringing; σ_0 = 1 keeps the lobe's mean.

diffuseColor textures (what the renderer does; prtusd/render/delegate.py)
------------------------------------------------------------------------
``albedo = texel · scale + bias`` (rgb, or one of r, g, b, a broadcast)
with the texel linear: decoded from sRGB when ``sourceColorSpace`` is
``sRGB``, or ``auto`` and the file is 8-bit; one channel is grey, two are
grey + alpha. Sampled bilinearly at ``st`` ((0, 0) the image's lower-left,
texel centres at (i + ½)/W) with ``repeat`` wrapping unless
``wrapS``/``wrapT`` is ``clamp`` or ``black`` (both clamp to the edge, as the
renderer does). The renderer mipmaps; the reference supersamples the
pixel instead (:func:`load_albedo_texture`, :func:`sample_albedo`).

Pointwise evaluation for Monte Carlo (:class:`PointBRDF`)
---------------------------------------------------------
Sampling is a one-sample mixture: the glossy lobe with probability
``P_s = lum(F)/(lum(F) + lum(k_d))`` (Rec. 709 luminance), else the cosine
about ``n``; the pdf is the mixture's, ``(1 − P_s)·max(0, n·ω)/π +
P_s·(e+1)/(2π)·max(0, r·ω)^e``, so MIS against environment sampling sees
one BRDF strategy (Veach 1997, ch. 9; pbrt-v4 §13.4).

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
import os
from dataclasses import dataclass

import numpy as np

from . import sh, texsample
from .sampling import orthonormal_frames

__all__ = [
    "LUMINANCE",
    "effective_metallic",
    "fresnel_f0",
    "fresnel_f0_dielectric",
    "schlick",
    "reflect",
    "diffuse_weight",
    "lobe_exponent",
    "lobe_zonal",
    "lobe_sh",
    "shade_reference",
    "lobe_pdf",
    "sample_lobe",
    "sample_cosine",
    "PointBRDF",
    "load_albedo_texture",
    "sample_albedo",
]

#: Rec. 709 / sRGB luminance weights (linear RGB).
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])

#: ``sourceColorSpace`` values and ``output`` names a diffuseColor texture may have.
_CHANNELS = {"rgb": None, "r": 0, "g": 1, "b": 2, "a": 3}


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
    material : prtusd.scene.Material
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
    """cosⁿ exponent of the glossy lobe from ``roughness`` (:func:`prtusd.sh.roughness_to_exponent`)."""
    return float(sh.roughness_to_exponent(material.roughness))


def _window_factors(window, bands: int) -> np.ndarray:
    if window is None:
        return np.ones(bands)
    if isinstance(window, str):
        return sh.window(bands, window)
    w = np.asarray(window, dtype=np.float64)
    if w.shape != (bands,):
        raise ValueError(f"window factors must have shape ({bands},), got {w.shape}.")
    return w


def lobe_zonal(material, bands: int, window=None) -> np.ndarray:
    """Zonal coefficients of the material's glossy lobe ``(e+2)/(2π)·max(0, cos θ)^e``.

    Parameters
    ----------
    material : prtusd.scene.Material
    bands : int
    window : None, str or (B,) array
        None (no window), a :func:`prtusd.sh.window` kind (``"hann"``,
        ``"lanczos"``, ``"none"``) or the σ_l factors themselves.

    Returns
    -------
    (B,) float64
    """
    return sh.cosine_power_zonal(lobe_exponent(material), bands) * _window_factors(window, bands)


def lobe_sh(material, r_dirs: np.ndarray, bands: int, window=None) -> np.ndarray:
    """SH of the glossy lobe about each reflection direction.

    ``ρ_lm = √(4π/(2l+1))·z_l·y_lm(r)``.

    Parameters
    ----------
    material : prtusd.scene.Material
    r_dirs : (N, 3) array
        Unit reflection directions (:func:`reflect`).
    bands : int
    window : see :func:`lobe_zonal`

    Returns
    -------
    (N, B²) float64
    """
    r = np.atleast_2d(np.asarray(r_dirs, dtype=np.float64))
    return sh.rotate_zonal(lobe_zonal(material, bands, window), r, np.float64)


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300)


def shade_reference(L: np.ndarray, T: np.ndarray, n: np.ndarray, v: np.ndarray, material, *,
                    albedo: np.ndarray | None = None, window=None) -> np.ndarray:
    """DESIGN.md's shading expression in float64: the ground truth for the GLSL.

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
    material : prtusd.scene.Material
    albedo : (3,) or (N, 3) array, optional
        Albedo at the points (default the material's ``diffuse_color``).
    window : see :func:`lobe_zonal`

    Returns
    -------
    (N, 3) float64
    """
    L = np.asarray(L, dtype=np.float64)
    T2 = np.atleast_2d(np.asarray(T, dtype=np.float64))
    n2 = _unit(np.atleast_2d(n))
    v2 = _unit(np.atleast_2d(v))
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
    glossy = F * sh.triple_product(L, T2, rho)
    return diffuse + glossy


# --------------------------------------------------------------------------
# pointwise lobe: evaluation and sampling


def _frame_dirs(axis: np.ndarray, cos_t: np.ndarray, sin_t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    t, s = orthonormal_frames(axis)
    return ((sin_t * np.cos(phi))[:, None] * t + (sin_t * np.sin(phi))[:, None] * s
            + cos_t[:, None] * axis)


def lobe_value(axis: np.ndarray, exponent, dirs: np.ndarray) -> np.ndarray:
    """``max(0, axis·ω)^e`` (0 where axis·ω ≤ 0; e = 0 gives the hemisphere's 1).

    axis, dirs : (N, 3) unit; exponent : float or (N,). Returns (N,) float64.
    """
    c = np.sum(np.asarray(axis, np.float64) * np.asarray(dirs, np.float64), axis=-1)
    e = np.broadcast_to(np.asarray(exponent, dtype=np.float64), c.shape)
    pos = c > 0.0
    out = np.zeros_like(c)
    # exp(e·log c): finite for e = 1e6 and any c in (0, 1].
    out[pos] = np.exp(e[pos] * np.log(np.minimum(c[pos], 1.0)))
    return out


def lobe_pdf(axis: np.ndarray, exponent, dirs: np.ndarray) -> np.ndarray:
    """Solid-angle pdf ``(e+1)/(2π)·max(0, axis·ω)^e`` of :func:`sample_lobe`. (N,) float64."""
    e = np.asarray(exponent, dtype=np.float64)
    return (e + 1.0) / (2.0 * math.pi) * lobe_value(axis, e, dirs)


def sample_lobe(axis: np.ndarray, exponent, u: np.ndarray) -> np.ndarray:
    """Directions with pdf ``(e+1)/(2π)·cos^e`` about ``axis`` (Lafortune–Willems 1994).

    ``cos θ = ξ^{1/(e+1)}`` computed as ``exp(log ξ/(e+1))`` with
    ``1 − cos θ = −expm1(·)``, so e = 1e6 (the mirror limit) keeps sin θ
    accurate; ξ = 1 − u₀ ∈ (0, 1].

    Parameters
    ----------
    axis : (N, 3) unit
    exponent : float or (N,)
    u : (N, 2) uniforms in [0, 1)

    Returns
    -------
    (N, 3) float64 unit directions
    """
    axis = np.asarray(axis, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    e = np.broadcast_to(np.asarray(exponent, dtype=np.float64), (axis.shape[0],))
    log_c = np.log1p(-u[:, 0]) / (e + 1.0)
    one_minus = -np.expm1(log_c)
    cos_t = np.exp(log_c)
    sin_t = np.sqrt(np.maximum(one_minus * (1.0 + cos_t), 0.0))
    return _frame_dirs(axis, cos_t, sin_t, 2.0 * math.pi * u[:, 1])


def sample_cosine(normal: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Cosine-weighted directions about ``normal`` (pdf ``max(0, n·ω)/π``; Malley's method).

    normal : (N, 3) unit; u : (N, 2) uniforms. Returns (N, 3) float64 unit.
    """
    u = np.asarray(u, dtype=np.float64)
    sin_t = np.sqrt(u[:, 0])
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - u[:, 0]))
    return _frame_dirs(np.asarray(normal, np.float64), cos_t, sin_t, 2.0 * math.pi * u[:, 1])


@dataclass
class PointBRDF:
    """The BRDF at N shading points (see the module docs), for Monte Carlo.

    ``f(ω) = kd/π + ks·(e+2)/(2π)·max(0, r·ω)^e`` with no cosine.

    Attributes
    ----------
    normal : (N, 3) float64
        Unit shading normals (the cosine's and the cosine sampler's axis).
    reflected : (N, 3) float64
        Unit lobe axes ``r = reflect(v, n)``.
    kd : (N, 3) float64
        Diffuse reflectance ``(1−m)(1−F)·albedo``.
    ks : (N, 3) float64
        Glossy weight ``F``.
    exponent : (N,) float64
        Lobe exponents.
    glossy_probability : (N,) float64
        P_s = lum(ks)/(lum(ks)+lum(kd)) (½ where both vanish); computed
        when not given.
    """

    normal: np.ndarray
    reflected: np.ndarray
    kd: np.ndarray
    ks: np.ndarray
    exponent: np.ndarray
    glossy_probability: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.glossy_probability is None:
            ls = np.abs(self.ks) @ LUMINANCE
            ld = np.abs(self.kd) @ LUMINANCE
            tot = ls + ld
            self.glossy_probability = np.where(tot > 0.0, ls / np.where(tot > 0.0, tot, 1.0), 0.5)

    @classmethod
    def at(cls, normal: np.ndarray, view: np.ndarray, albedo: np.ndarray, f0_dielectric: np.ndarray,
           metallic: np.ndarray, exponent: np.ndarray) -> "PointBRDF":
        """Assemble the BRDF from per-point material parameters.

        Parameters
        ----------
        normal, view : (N, 3) unit
            Shading normal; direction toward the viewer.
        albedo : (N, 3)
        f0_dielectric : (N, 3)
            :func:`fresnel_f0_dielectric` of each point's material.
        metallic : (N,)
            :func:`effective_metallic` of each point's material.
        exponent : (N,)
            :func:`lobe_exponent` of each point's material.
        """
        n = np.asarray(normal, np.float64)
        v = np.asarray(view, np.float64)
        m = np.asarray(metallic, np.float64)[:, None]
        a = np.asarray(albedo, np.float64)
        f0 = (1.0 - m) * np.asarray(f0_dielectric, np.float64) + m * a
        F = schlick(f0, np.sum(n * v, axis=1))
        return cls(normal=n, reflected=reflect(v, n), kd=(1.0 - m) * (1.0 - F) * a, ks=F,
                   exponent=np.asarray(exponent, np.float64))

    def __len__(self) -> int:
        return int(self.normal.shape[0])

    def subset(self, index) -> "PointBRDF":
        """The points selected by ``index`` (a boolean mask or indices)."""
        return PointBRDF(self.normal[index], self.reflected[index], self.kd[index], self.ks[index],
                         self.exponent[index], self.glossy_probability[index])

    def eval(self, dirs: np.ndarray) -> np.ndarray:
        """(N, 3) ``f(ω)`` (no cosine) at (N, 3) unit directions."""
        e = self.exponent
        lobe = (e + 2.0) / (2.0 * math.pi) * lobe_value(self.reflected, e, dirs)
        return self.kd / math.pi + self.ks * lobe[:, None]

    def pdf(self, dirs: np.ndarray) -> np.ndarray:
        """(N,) solid-angle pdf of :meth:`sample` at (N, 3) unit directions."""
        ps = self.glossy_probability
        cos = np.maximum(np.sum(self.normal * np.asarray(dirs, np.float64), axis=1), 0.0)
        return (1.0 - ps) * cos / math.pi + ps * lobe_pdf(self.reflected, self.exponent, dirs)

    def sample(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Draw one direction per point from the mixture.

        Parameters
        ----------
        u : (N, 3) uniforms in [0, 1)
            ``u[:, 0]`` chooses the lobe, ``u[:, 1:]`` the direction.

        Returns
        -------
        dirs : (N, 3) float64 unit
        pdf : (N,) float64
            The mixture pdf :meth:`pdf` at ``dirs``.
        """
        u = np.asarray(u, dtype=np.float64)
        glossy = u[:, 0] < self.glossy_probability
        dirs = np.empty((len(self), 3))
        if glossy.any():
            dirs[glossy] = sample_lobe(self.reflected[glossy], self.exponent[glossy], u[glossy, 1:])
        diffuse = ~glossy
        if diffuse.any():
            dirs[diffuse] = sample_cosine(self.normal[diffuse], u[diffuse, 1:])
        return dirs, self.pdf(dirs)


# --------------------------------------------------------------------------
# diffuseColor textures


def load_albedo_texture(tex) -> np.ndarray | None:
    """The linear RGBA texels of a ``UsdUVTexture`` on diffuseColor (module docs).

    Parameters
    ----------
    tex : prtusd.scene.UVTexture

    Returns
    -------
    (H, W, 4) float32 or None
        Row 0 is the image's top row; None when the file cannot be read.
    """
    import OpenImageIO as oiio

    if not tex.file or not os.path.isfile(tex.file):
        return None
    buf = oiio.ImageBuf(tex.file)
    pixels = buf.get_pixels(oiio.FLOAT) if not buf.has_error else None
    if pixels is None:
        return None
    spec = buf.spec()
    img = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    rgba = np.zeros((spec.height, spec.width, 4), dtype=np.float32)
    c = spec.nchannels
    if c == 1:
        rgba[..., :3] = img[..., :1]
        rgba[..., 3] = 1.0
    elif c == 2:
        rgba[..., :3] = img[..., :1]
        rgba[..., 3] = img[..., 1]
    else:
        rgba[..., :3] = img[..., :3]
        rgba[..., 3] = img[..., 3] if c > 3 else 1.0
    decode = tex.source_color_space == "sRGB" or (
        tex.source_color_space == "auto" and spec.format == oiio.TypeDesc(oiio.UINT8))
    if decode:
        x = rgba[..., :3].astype(np.float64)
        rgba[..., :3] = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    return rgba


def sample_albedo(texels: np.ndarray, tex, st: np.ndarray) -> np.ndarray:
    """Bilinear albedo at ``st`` with the texture's wrap, scale, bias and output.

    Parameters
    ----------
    texels : (H, W, 4) array
        :func:`load_albedo_texture` (row 0 = top).
    tex : prtusd.scene.UVTexture
    st : (N, 2) array
        USD texture coordinates, (0, 0) the lower-left of the image.

    Returns
    -------
    (N, 3) float64
    """
    h, w = texels.shape[:2]
    x, y = texsample.st_to_texel(st, h, w)
    sampled = texsample.bilinear(texels, x, y, wrap_x=tex.wrap_s not in ("clamp", "black"),
                                 wrap_y=tex.wrap_t not in ("clamp", "black"))
    rgba = sampled * np.asarray(tex.scale, np.float64) + np.asarray(tex.bias, np.float64)
    channel = _CHANNELS.get(tex.output)
    if channel is None:
        return rgba[:, :3]
    return np.repeat(rgba[:, channel:channel + 1], 3, axis=1)


@dataclass
class MaterialTable:
    """Per-material arrays for vectorized shading (index = ``Scene.materials`` index).

    ``albedo`` (m, 3) constant diffuseColor, ``f0`` (m, 3) dielectric F0,
    ``metallic`` (m,) effective metallic, ``textures`` {index: (UVTexture,
    (H, W, 4) texels)} for readable diffuseColor textures. An empty material
    list gives one 0.18-grey dielectric entry.
    """

    albedo: np.ndarray
    f0: np.ndarray
    metallic: np.ndarray
    textures: dict


def material_table(materials, report=None, *, fallback: str = "using its constant diffuseColor") -> MaterialTable:
    """The :class:`MaterialTable` of ``materials``; unreadable textures are warned about."""
    from .progress import ensure

    report = ensure(report)
    materials = list(materials or [])
    m = max(len(materials), 1)
    table = MaterialTable(np.full((m, 3), 0.18), np.full((m, 3), 0.04), np.zeros(m), {})
    for i, mat in enumerate(materials):
        table.albedo[i] = np.broadcast_to(np.asarray(mat.diffuse_color, np.float64), (3,))
        table.f0[i] = fresnel_f0_dielectric(mat)
        table.metallic[i] = effective_metallic(mat)
        tex = mat.diffuse_texture
        if tex is not None:
            texels = load_albedo_texture(tex)
            if texels is None:
                report.warn(f"material {mat.path}: cannot read diffuseColor texture {tex.file}; {fallback}.")
            else:
                table.textures[i] = (tex, texels)
    return table
