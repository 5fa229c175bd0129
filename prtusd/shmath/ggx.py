r"""UsdPreviewSurface's specular lobe as GGX microfacets: evaluation, VNDF sampling, pdf, quadrature.

The model (docs/conventions.md, "material model"), every choice named. At a
point with unit normal ``n``, direction toward the viewer ``v``, incident
direction ``l``, half vector ``h = (v + l)/|v + l|``, ``μ_o = n·v``,
``μ_i = n·l``:

.. math::

    f_s(l) = \frac{F(h\cdot v)\,D(n\cdot h)\,G_1(\mu_o)\,G_1(\mu_i)}{4\,\mu_o\,\mu_i},
    \qquad \mu_o, \mu_i > 0 \text{ (else 0)}

- **D**: GGX / Trowbridge–Reitz, ``α = roughness²`` (Storm's
  ``NormalDistribution``), ``D = α²/(π((n·h)²(α²−1)+1)²)``. ``α`` is kept
  ≥ :data:`ALPHA_MIN` (roughness < 0.032 is that near-mirror lobe). Storm
  adds 0.001 to α² in D's numerator (so a roughness-0 surface keeps a faint
  flat lobe under point lights); this model does not.
- **G**: Smith, **separable** ``G = G₁(μ_o)·G₁(μ_i)`` (Storm's choice: the
  product of two ``G₁``), with the exact GGX
  ``G₁(μ) = 2μ/(μ + √(α² + (1−α²)μ²))``. Storm approximates each ``G₁``
  by Schlick's ``μ/(μ(1−k)+k)``, ``k = α/2``; the exact ``G₁`` is the one
  visible-normal sampling and the weak furnace test are exact for.
- **F**: Schlick at ``h·v`` (Storm's ``SchlickFresnel(EdotH)``):
  ``F = F0 + (F90 − F0)(1 − h·v)⁵`` with **F90 = 1** and F0 of
  :func:`prtusd.shmath.brdf.fresnel_f0` (``((ior−1)/(ior+1))²`` or
  ``specularColor``, then ``lerp(F0, albedo, metallic)``), the
  UsdPreviewSurface specification's reading. Storm's metallic workflow
  differs: ``F0 = R²·lerp(1, albedo, m)``, ``F90 = lerp(1, albedo, m)``
  (a metal's F0 is 0.04·albedo there); this model follows the specification.
  Schlick is linear in F0: ``F = F0·(1 − w) + w``, ``w = (1 − h·v)⁵``
  (:func:`schlick_weight`), what the split SH tables use
  (:mod:`prtusd.shmath.ggx_table`).
- **Grazing view**: ``μ_o`` below :data:`COS_VIEW_MIN` is raised to it by
  turning ``v`` toward ``n`` in its own azimuth (:func:`clamp_view`; a
  shading normal facing away from the viewer at a silhouette), so the lobe
  is defined at every point, in the reference and the tables alike.

Sampling: the distribution of visible normals (Heitz 2018), ``h`` drawn with
pdf ``D_v(h) = G₁(μ_o)·max(0, v·h)·D(h)/μ_o`` and ``l = reflect(−v, h)``,
so ``pdf(l) = G₁(μ_o)·D(h)/(4μ_o)`` (:func:`vndf_pdf`) and the estimator
weight ``f_s·μ_i/pdf = F·G₁(μ_i)`` (reflections below the horizon weigh 0).

Quadrature: :func:`h_quadrature` maps Gauss–Legendre × midpoint nodes
through GGX's own CDF (``ξ = tan²θ_h/(α² + tan²θ_h)``, ``ξ = 1 − s²``), so
``Σ w·g(h) = ∫ g(h)·D(h)·(n·h) dω_h`` stays accurate for α down to
:data:`ALPHA_MIN`; the directional albedo (:func:`directional_albedo`) and
the SH tables integrate with it, independent of the sampler.

References
----------
- B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet Models for
  Refraction through Rough Surfaces", EGSR 2007 (GGX D, Smith G₁).
- E. Heitz, "Understanding the Masking-Shadowing Function in
  Microfacet-Based BRDFs", JCGT 3(2), 2014 (weak furnace test,
  separable vs height-correlated Smith).
- E. Heitz, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4),
  2018.
- Pixar, "UsdPreviewSurface Specification"; OpenUSD ``hdSt``
  ``previewSurface.glslfx`` (Storm's implementation).
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath.sampling import orthonormal_frames
from prtusd.shmath.vec import unit

#: Smallest α = roughness² (a near mirror: the lobe is ~2α wide).
ALPHA_MIN = 1.0e-3
#: Smallest n·v the lobe is evaluated at (:func:`clamp_view`).
COS_VIEW_MIN = 1.0e-2


def alpha_of(roughness) -> np.ndarray:
    """α = clip(roughness, 0, 1)², at least :data:`ALPHA_MIN`. float64, shape of the input."""
    r = np.clip(np.asarray(roughness, dtype=np.float64), 0.0, 1.0)
    return np.maximum(r * r, ALPHA_MIN)


def ndf(cos_h, alpha) -> np.ndarray:
    """GGX ``D(h) = α²/(π((n·h)²(α²−1)+1)²)``, 0 where n·h ≤ 0."""
    c = np.asarray(cos_h, dtype=np.float64)
    a2 = np.asarray(alpha, dtype=np.float64) ** 2
    c2 = np.clip(c, 0.0, 1.0) ** 2
    d = (1.0 - c2) + c2 * a2                      # = c²(α²−1) + 1 without cancellation
    return np.where(c > 0.0, a2 / (math.pi * d * d), 0.0)


def g1_over_cos(cos, alpha) -> np.ndarray:
    """``G₁(μ)/μ = 2/(μ + √(α² + (1−α²)μ²))`` for μ = clip(cos, 0, 1): finite (2/α) at μ = 0."""
    c = np.clip(np.asarray(cos, dtype=np.float64), 0.0, 1.0)
    a2 = np.asarray(alpha, dtype=np.float64) ** 2
    return 2.0 / (c + np.sqrt(a2 + (1.0 - a2) * c * c))


def g1(cos, alpha) -> np.ndarray:
    """Exact Smith GGX masking ``G₁(μ) = 2μ/(μ + √(α² + (1−α²)μ²))``, 0 for μ ≤ 0."""
    c = np.clip(np.asarray(cos, dtype=np.float64), 0.0, 1.0)
    return c * g1_over_cos(c, alpha)


def schlick_weight(cos_hv) -> np.ndarray:
    """``w = (1 − clip(h·v, 0, 1))⁵``: Schlick's F = F0·(1 − w) + w (F90 = 1)."""
    return (1.0 - np.clip(np.asarray(cos_hv, dtype=np.float64), 0.0, 1.0)) ** 5


def clamp_view(n: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` with n·v raised to at least :data:`COS_VIEW_MIN` in its own azimuth about ``n``.

    n, v : (N, 3) unit. Returns (N, 3) unit; unchanged where n·v ≥ the minimum.
    """
    n = np.asarray(n, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    mu = np.sum(n * v, axis=1)
    low = mu < COS_VIEW_MIN
    if not low.any():
        return v
    out = v.copy()
    t_fallback, _ = orthonormal_frames(n[low])
    tang = unit(v[low] - mu[low, None] * n[low], t_fallback)
    out[low] = COS_VIEW_MIN * n[low] + math.sqrt(1.0 - COS_VIEW_MIN ** 2) * tang
    return out


def specular_parts(n: np.ndarray, v: np.ndarray, l: np.ndarray, alpha) -> tuple[np.ndarray, np.ndarray]:
    """The specular lobe without Fresnel and Schlick's weight, at (N, 3) unit n, v, l.

    Returns
    -------
    base : (N,) float64
        ``D·G₁(μ_o)·G₁(μ_i)/(4μ_oμ_i)`` (0 where μ_o ≤ 0 or μ_i ≤ 0), so the
        BRDF is ``base·(F0·(1 − w) + w)``.
    w : (N,) float64
        :func:`schlick_weight` of h·v.
    """
    n = np.asarray(n, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    l = np.asarray(l, dtype=np.float64)
    mo = np.sum(n * v, axis=-1)
    mi = np.sum(n * l, axis=-1)
    h = unit(v + l)
    base = ndf(np.sum(n * h, axis=-1), alpha) * g1_over_cos(mo, alpha) * g1_over_cos(mi, alpha) / 4.0
    base = np.where((mo > 0.0) & (mi > 0.0), base, 0.0)
    return base, schlick_weight(np.sum(h * v, axis=-1))


def specular(n: np.ndarray, v: np.ndarray, l: np.ndarray, alpha, f0) -> np.ndarray:
    """The specular BRDF ``F·D·G/(4μ_oμ_i)`` (no cosine). f0 : (3,) or (N, 3). Returns (N, 3)."""
    base, w = specular_parts(n, v, l, alpha)
    f0 = np.asarray(f0, dtype=np.float64)
    return base[:, None] * (f0 * (1.0 - w[:, None]) + w[:, None])


# ------------------------------------------------------------------ sampling


def sample_vndf_local(v_local: np.ndarray, alpha, u: np.ndarray) -> np.ndarray:
    """Visible normals (Heitz 2018, isotropic α) in the frame where n = +Z.

    v_local : (N, 3) unit with z > 0; alpha : float or (N,); u : (N, 2) in [0, 1).
    Returns (N, 3) unit half vectors with pdf ``G₁(v_z)·max(0, v·h)·D(h)/v_z``.
    """
    v = np.asarray(v_local, dtype=np.float64)
    a = np.broadcast_to(np.asarray(alpha, dtype=np.float64), (v.shape[0],))
    u = np.asarray(u, dtype=np.float64)
    vh = unit(np.stack([a * v[:, 0], a * v[:, 1], v[:, 2]], axis=1))
    lensq = vh[:, 0] ** 2 + vh[:, 1] ** 2
    inv = 1.0 / np.sqrt(np.where(lensq > 0.0, lensq, 1.0))
    t1 = np.where((lensq > 0.0)[:, None], np.stack([-vh[:, 1] * inv, vh[:, 0] * inv, np.zeros_like(inv)], 1),
                  np.array([1.0, 0.0, 0.0]))
    t2 = np.cross(vh, t1)
    r = np.sqrt(u[:, 0])
    phi = 2.0 * math.pi * u[:, 1]
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vh[:, 2])
    p2 = (1.0 - s) * np.sqrt(np.maximum(0.0, 1.0 - p1 * p1)) + s * p2
    p3 = np.sqrt(np.maximum(0.0, 1.0 - p1 * p1 - p2 * p2))
    nh = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    return unit(np.stack([a * nh[:, 0], a * nh[:, 1], np.maximum(nh[:, 2], 0.0)], axis=1))


def sample_vndf(n: np.ndarray, v: np.ndarray, alpha, u: np.ndarray) -> np.ndarray:
    """Reflected directions ``l = 2(v·h)h − v`` for visible normals h about (N, 3) unit ``n``.

    ``v`` must have n·v > 0 (:func:`clamp_view`). Returns (N, 3) unit; some
    lie below the horizon (their BRDF is 0).
    """
    n = np.asarray(n, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    t, b = orthonormal_frames(n)
    vl = np.stack([np.sum(v * t, 1), np.sum(v * b, 1), np.sum(v * n, 1)], axis=1)
    hl = sample_vndf_local(vl, alpha, u)
    h = hl[:, :1] * t + hl[:, 1:2] * b + hl[:, 2:] * n
    return 2.0 * np.sum(v * h, axis=1, keepdims=True) * h - v


def vndf_pdf(n: np.ndarray, v: np.ndarray, l: np.ndarray, alpha) -> np.ndarray:
    """Solid-angle pdf of :func:`sample_vndf`: ``G₁(μ_o)·D(n·h)/(4μ_o)`` (0 where μ_o ≤ 0). (N,)."""
    n = np.asarray(n, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    mo = np.sum(n * v, axis=-1)
    h = unit(v + np.asarray(l, dtype=np.float64))
    pdf = g1_over_cos(mo, alpha) * ndf(np.sum(n * h, axis=-1), alpha) / 4.0
    return np.where(mo > 0.0, pdf, 0.0)


# ---------------------------------------------------------------- quadrature


def h_quadrature(alpha: float, n_s: int = 128, n_phi: int = 256,
                 cos_o: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Half vectors h (n = +Z) and weights with ``Σ w·g(h) ≈ ∫ g(h)·D(h)·h_z dω_h``.

    ``D·h_z dω_h = dξ dφ/(2π)`` with ``tan²θ_h = α²ξ/(1−ξ)``; ``ξ = 1 − s²``
    with Gauss–Legendre in s (this removes the 1/√(1−ξ) growth of
    ``1/h_z``) and the midpoint rule in φ. With ``cos_o`` (v =
    :func:`view_local`'s) only the h whose reflection ``l = 2(v·h)h − v``
    lies above the horizon: per φ, ``l_z = A·cos(2θ_h − δ)`` with
    ``tan δ = sinθ_v cos φ/μ_o``, so ``θ_h < δ/2 + π/4`` (where also
    v·h > 0), and the Gauss nodes cover exactly that interval: the
    integrand has no cut inside it.

    Returns
    -------
    h : (n_s·n_phi, 3) float64 unit; w : (n_s·n_phi,) float64 (summing to 1 unclipped).
    """
    a = float(alpha)
    x, wx = np.polynomial.legendre.leggauss(int(n_s))
    phi = 2.0 * math.pi * (np.arange(int(n_phi)) + 0.5) / int(n_phi)
    if cos_o is None:
        s_min = np.zeros(phi.size)
    else:
        mu = max(float(cos_o), 1e-12)
        delta = np.arctan(math.sqrt(max(0.0, 1.0 - mu * mu)) * np.cos(phi) / mu)     # μ > 0: in (−π/2, π/2)
        theta_max = delta / 2.0 + math.pi / 4.0
        s_min = a * np.cos(theta_max) / np.sqrt(a * a * np.cos(theta_max) ** 2 + np.sin(theta_max) ** 2)
    half = (1.0 - s_min)[:, None] / 2.0                       # (P, 1)
    s = s_min[:, None] + half * (x[None, :] + 1.0)            # (P, S)
    xi = 1.0 - s * s
    den = np.sqrt(s * s + a * a * xi)                         # cos²θ = s²/(s² + α²ξ)
    cos_t, sin_t = s / den, a * np.sqrt(xi) / den
    P = np.broadcast_to(phi[:, None], s.shape)
    h = np.stack([sin_t * np.cos(P), sin_t * np.sin(P), cos_t], axis=-1).reshape(-1, 3)
    # ∫ g dξ = ∫ 2s·g ds; ds = half·dx; dφ/2π = 1/n_phi
    w = (2.0 * s * half * wx[None, :] / int(n_phi)).reshape(-1)
    return h, w


def view_local(cos_o: float) -> np.ndarray:
    """(3,) unit view direction at n·v = ``cos_o`` in the local frame (n = +Z, v in the x–z plane)."""
    c = float(np.clip(cos_o, 0.0, 1.0))
    return np.array([math.sqrt(max(0.0, 1.0 - c * c)), 0.0, c])


def reflected_quadrature(cos_o: float, alpha: float, n_s: int = 128, n_phi: int = 256):
    """Reflected directions and weights for ∫ g(l)·f_s(l)·μ_i dω_l with F = 1 (n = +Z).

    ``Σ weight·g(l) ≈ ∫ g(l)·D·G/(4μ_oμ_i)·μ_i dω_l`` over the upper
    hemisphere (dω_l = 4(v·h)dω_h); multiply g by the Schlick factor for F.

    Returns
    -------
    l : (M, 3) unit; weight : (M,) (0 below the horizon); w_schlick : (M,)
    :func:`schlick_weight` of h·v at each node.
    """
    h, w = h_quadrature(alpha, n_s, n_phi, cos_o)
    v = view_local(cos_o)
    vh = h @ v
    l = 2.0 * vh[:, None] * h - v
    mi = l[:, 2]
    # f·μ_i·4(v·h) / (D·h_z) = G₁(μ_o)G₁(μ_i)(v·h)/(μ_o h_z)
    weight = w * g1(cos_o, alpha) * g1(mi, alpha) * vh / (float(cos_o) * h[:, 2])
    keep = (vh > 0.0) & (mi > 0.0)
    return l, np.where(keep, weight, 0.0), schlick_weight(vh)


def directional_albedo(cos_o: float, alpha: float, f0=1.0, n_s: int = 128, n_phi: int = 256) -> float:
    """``E(μ_o) = ∫ f_s·μ_i dω_l`` (scalar F0) by :func:`reflected_quadrature`."""
    _, weight, ws = reflected_quadrature(cos_o, alpha, n_s, n_phi)
    return float(np.sum(weight * (f0 * (1.0 - ws) + ws)))
