"""The BRDF of :mod:`prtusd.shmath.brdf` pointwise, for Monte Carlo: evaluation, pdf and sampling.

:class:`PointBRDF` is the BRDF at N shading points,
``f(ω) = kd/π + ks·(e+2)/(2π)·max(0, r·ω)^e`` with **no cosine** (the
integrand's ``max(0, n·ω)`` is applied by the caller, as T carries it in
PRT), ``kd = (1−m)(1−F)·albedo``, ``ks = F = Schlick(F0, n·v)`` and ``r``
the reflected view direction (:meth:`PointBRDF.at` assembles it from a
material's parameters). :mod:`prtusd.reference.integrator` shades with it.

Sampling is a one-sample mixture: the glossy lobe with probability
``P_s = lum(ks)/(lum(ks) + lum(kd))`` (Rec. 709 luminance, ½ where both
vanish), else the cosine about ``n``; the pdf is the mixture's,
``(1 − P_s)·max(0, n·ω)/π + P_s·(e+1)/(2π)·max(0, r·ω)^e``, so MIS against
environment sampling sees one BRDF strategy (Veach 1997, ch. 9; pbrt-v4
§13.4). The building blocks: :func:`lobe_value`, :func:`lobe_pdf` and
:func:`sample_lobe` (Lafortune–Willems cosⁿ sampling in log space, so the
mirror limit e = 1e6 stays accurate) and :func:`sample_cosine` (Malley's
method), in the frames of :func:`prtusd.shmath.sampling.orthonormal_frames`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prtusd.shmath.brdf import reflect, schlick
from prtusd.shmath.color import LUMINANCE
from prtusd.shmath.sampling import orthonormal_frames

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
            :func:`prtusd.shmath.brdf.fresnel_f0_dielectric` of each point's material.
        metallic : (N,)
            :func:`prtusd.shmath.brdf.effective_metallic` of each point's material.
        exponent : (N,)
            :func:`prtusd.shmath.brdf.lobe_exponent` of each point's material.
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
