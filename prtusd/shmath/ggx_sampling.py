r"""The GGX material of :mod:`prtusd.shmath.ggx` pointwise, for Monte Carlo: evaluation, pdf and sampling.

:class:`PointGGX` is the BRDF at N shading points, with **no cosine** (the
caller applies ``max(0, n·ω)``, as T carries it in PRT):

.. math::

    f(\omega) = \frac{k_d}{\pi} + \frac{F(h\cdot v)\,D\,G_1(\mu_o)G_1(\mu_i)}{4\mu_o\mu_i},
    \qquad k_d = (1-m)(1-F_{nv})\,a,\quad F_{nv} = \mathrm{Schlick}(F_0, n\cdot v)

the diffuse weight the renderer and :mod:`prtusd.shmath.brdf` use (Schlick at
n·v), the specular term :func:`prtusd.shmath.ggx.specular` (Schlick at h·v,
F90 = 1). ``v`` is :func:`prtusd.shmath.ggx.clamp_view`'s (n·v ≥ 0.01).

Sampling is the one-sample mixture of :class:`prtusd.shmath.brdf_sampling.PointBRDF`
with visible-normal sampling (:func:`prtusd.shmath.ggx.sample_vndf`) in place
of the cosⁿ lobe: the specular strategy with probability
``P_s = lum(F_nv)/(lum(F_nv) + lum(k_d))``, else the cosine about ``n``;
the pdf is the mixture's, what MIS against the environment sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prtusd.shmath import ggx
from prtusd.shmath.brdf import schlick
from prtusd.shmath.brdf_sampling import sample_cosine
from prtusd.shmath.color import LUMINANCE


@dataclass
class PointGGX:
    """The GGX BRDF at N shading points (see the module docs), for Monte Carlo.

    Attributes
    ----------
    normal : (N, 3) float64
        Unit shading normals.
    view : (N, 3) float64
        Unit directions toward the viewer, n·v ≥ :data:`prtusd.shmath.ggx.COS_VIEW_MIN`.
    kd : (N, 3) float64
        Diffuse reflectance ``(1−m)(1−F_nv)·albedo``.
    f0 : (N, 3) float64
        Schlick's F0 (after the metallic mix).
    alpha : (N,) float64
        GGX α = roughness² (:func:`prtusd.shmath.ggx.alpha_of`).
    glossy_probability : (N,) float64
        P_s; computed when not given.
    """

    normal: np.ndarray
    view: np.ndarray
    kd: np.ndarray
    f0: np.ndarray
    alpha: np.ndarray
    glossy_probability: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.glossy_probability is None:
            ls = np.abs(schlick(self.f0, np.sum(self.normal * self.view, axis=1))) @ LUMINANCE
            ld = np.abs(self.kd) @ LUMINANCE
            tot = ls + ld
            self.glossy_probability = np.where(tot > 0.0, ls / np.where(tot > 0.0, tot, 1.0), 0.5)

    @classmethod
    def at(cls, normal: np.ndarray, view: np.ndarray, albedo: np.ndarray, f0_dielectric: np.ndarray,
           metallic: np.ndarray, alpha: np.ndarray) -> "PointGGX":
        """Assemble the BRDF from per-point material parameters.

        Parameters
        ----------
        normal, view : (N, 3) unit
            Shading normal; direction toward the viewer (clamped here).
        albedo : (N, 3)
        f0_dielectric : (N, 3)
            :func:`prtusd.shmath.brdf.fresnel_f0_dielectric` of each point's material.
        metallic : (N,)
            :func:`prtusd.shmath.brdf.effective_metallic` of each point's material.
        alpha : (N,)
            :func:`prtusd.shmath.ggx.alpha_of` of each point's roughness.
        """
        n = np.asarray(normal, np.float64)
        v = ggx.clamp_view(n, np.asarray(view, np.float64))
        m = np.asarray(metallic, np.float64)[:, None]
        a = np.asarray(albedo, np.float64)
        f0 = (1.0 - m) * np.asarray(f0_dielectric, np.float64) + m * a
        F = schlick(f0, np.sum(n * v, axis=1))
        return cls(normal=n, view=v, kd=(1.0 - m) * (1.0 - F) * a, f0=f0,
                   alpha=np.asarray(alpha, np.float64))

    def __len__(self) -> int:
        return int(self.normal.shape[0])

    def subset(self, index) -> "PointGGX":
        """The points selected by ``index`` (a boolean mask or indices)."""
        return PointGGX(self.normal[index], self.view[index], self.kd[index], self.f0[index],
                        self.alpha[index], self.glossy_probability[index])

    def eval(self, dirs: np.ndarray) -> np.ndarray:
        """(N, 3) ``f(ω)`` (no cosine) at (N, 3) unit directions."""
        return self.kd / math.pi + ggx.specular(self.normal, self.view, dirs, self.alpha, self.f0)

    def pdf(self, dirs: np.ndarray) -> np.ndarray:
        """(N,) solid-angle pdf of :meth:`sample` at (N, 3) unit directions."""
        ps = self.glossy_probability
        cos = np.maximum(np.sum(self.normal * np.asarray(dirs, np.float64), axis=1), 0.0)
        return (1.0 - ps) * cos / math.pi + ps * ggx.vndf_pdf(self.normal, self.view, dirs, self.alpha)

    def sample(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Draw one direction per point from the mixture.

        u : (N, 3) uniforms in [0, 1): ``u[:, 0]`` picks the strategy, ``u[:, 1:]`` the direction.
        Returns (N, 3) unit directions and their (N,) mixture pdf :meth:`pdf`.
        """
        u = np.asarray(u, dtype=np.float64)
        glossy = u[:, 0] < self.glossy_probability
        dirs = np.empty((len(self), 3))
        if glossy.any():
            dirs[glossy] = ggx.sample_vndf(self.normal[glossy], self.view[glossy], self.alpha[glossy],
                                           u[glossy, 1:])
        diffuse = ~glossy
        if diffuse.any():
            dirs[diffuse] = sample_cosine(self.normal[diffuse], u[diffuse, 1:])
        return dirs, self.pdf(dirs)
