r"""The GGX material of :mod:`prtusd.shmath.ggx` pointwise, for Monte Carlo: evaluation, pdf and sampling.

:class:`PointGGX` is the BRDF at N shading points, with **no cosine** (the
caller applies ``max(0, n·ω)``, as T carries it in PRT):

.. math::

    f(\omega) = \frac{k_d}{\pi} + \frac{F(h\cdot v)\,D\,G_1(\mu_o)G_1(\mu_i)}{4\mu_o\mu_i},
    \qquad k_d = (1-m)(1-F_{nv})\,a,\quad F_{nv} = \mathrm{Schlick}(F_0, n\cdot v)

the diffuse weight the renderer and :mod:`prtusd.shmath.brdf` use (Schlick at
n·v), the specular term :func:`prtusd.shmath.ggx.specular` (Schlick at h·v,
F90 = 1). ``v`` is :func:`prtusd.shmath.ggx.clamp_view`'s (n·v ≥ 0.01). A
clearcoat (:func:`prtusd.shmath.brdf.clearcoat`, weight c > 0) adds
``c·f_s(α_c, F0_c)``, the same specular at its own α and scalar F0 (white).

Sampling is the one-sample mixture of :class:`prtusd.shmath.brdf_sampling.PointBRDF`
with visible-normal sampling (:func:`prtusd.shmath.ggx.sample_vndf`) in place
of the cosⁿ lobe: the specular strategy with probability
``P_s = lum(F_nv)/(lum(F_nv) + c·F_c,nv + lum(k_d))``, the clearcoat's (VNDF at
α_c) with ``P_c = c·F_c,nv/(…)`` (``F_c,nv = Schlick(F0_c, n·v)``), else the
cosine about ``n``; the pdf is the mixture's, what MIS against the environment sees.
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
    coat : (N,) float64 or None
        The clearcoat's weight c (None: no clearcoat anywhere).
    coat_alpha, coat_f0 : (N,) float64 or None
        Its GGX α and scalar F0.
    coat_probability : (N,) float64 or None
        P_c; computed when not given (with ``glossy_probability``).
    """

    normal: np.ndarray
    view: np.ndarray
    kd: np.ndarray
    f0: np.ndarray
    alpha: np.ndarray
    glossy_probability: np.ndarray | None = None
    coat: np.ndarray | None = None
    coat_alpha: np.ndarray | None = None
    coat_f0: np.ndarray | None = None
    coat_probability: np.ndarray | None = None
    glossy_scale: np.ndarray | None = None   # (N,) factor on the specular lobes in eval (None: 1)

    def __post_init__(self) -> None:
        if self.glossy_probability is None:
            mu = np.sum(self.normal * self.view, axis=1)
            ls = np.abs(schlick(self.f0, mu)) @ LUMINANCE
            ld = np.abs(self.kd) @ LUMINANCE
            lc = 0.0 if self.coat is None else self.coat * schlick(self.coat_f0[:, None], mu)[:, 0]
            tot = ls + ld + lc
            safe = np.where(tot > 0.0, tot, 1.0)
            self.glossy_probability = np.where(tot > 0.0, ls / safe, 0.5)
            if self.coat is not None:
                self.coat_probability = np.where(tot > 0.0, lc / safe, 0.0)

    @classmethod
    def at(cls, normal: np.ndarray, view: np.ndarray, albedo: np.ndarray, f0_dielectric: np.ndarray,
           metallic: np.ndarray, alpha: np.ndarray, coat=None) -> "PointGGX":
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
        coat : None or (weight, roughness, F0), each (N,)
            Each point's :func:`prtusd.shmath.brdf.clearcoat`; None, or weights all 0: none.
        """
        n = np.asarray(normal, np.float64)
        v = ggx.clamp_view(n, np.asarray(view, np.float64))
        m = np.asarray(metallic, np.float64)[:, None]
        a = np.asarray(albedo, np.float64)
        f0 = (1.0 - m) * np.asarray(f0_dielectric, np.float64) + m * a
        F = schlick(f0, np.sum(n * v, axis=1))
        extra = {}
        if coat is not None and np.any(np.asarray(coat[0]) > 0.0):
            extra = {"coat": np.asarray(coat[0], np.float64), "coat_alpha": ggx.alpha_of(np.asarray(coat[1])),
                     "coat_f0": np.asarray(coat[2], np.float64)}
        return cls(normal=n, view=v, kd=(1.0 - m) * (1.0 - F) * a, f0=f0,
                   alpha=np.asarray(alpha, np.float64), **extra)

    def __len__(self) -> int:
        return int(self.normal.shape[0])

    def subset(self, index) -> "PointGGX":
        """The points selected by ``index`` (a boolean mask or indices)."""
        coat = {} if self.coat is None else {
            "coat": self.coat[index], "coat_alpha": self.coat_alpha[index], "coat_f0": self.coat_f0[index],
            "coat_probability": self.coat_probability[index]}
        if self.glossy_scale is not None:
            coat["glossy_scale"] = self.glossy_scale[index]
        return PointGGX(self.normal[index], self.view[index], self.kd[index], self.f0[index],
                        self.alpha[index], self.glossy_probability[index], **coat)

    def eval(self, dirs: np.ndarray) -> np.ndarray:
        """(N, 3) ``f(ω)`` (no cosine) at (N, 3) unit directions."""
        f = ggx.specular(self.normal, self.view, dirs, self.alpha, self.f0)
        if self.coat is not None:
            f = f + self.coat[:, None] * ggx.specular(self.normal, self.view, dirs, self.coat_alpha,
                                                      self.coat_f0[:, None])
        if self.glossy_scale is not None:
            f = f * self.glossy_scale[:, None]
        return self.kd / math.pi + f

    def pdf(self, dirs: np.ndarray) -> np.ndarray:
        """(N,) solid-angle pdf of :meth:`sample` at (N, 3) unit directions."""
        ps = self.glossy_probability
        pc = 0.0 if self.coat is None else self.coat_probability
        cos = np.maximum(np.sum(self.normal * np.asarray(dirs, np.float64), axis=1), 0.0)
        p = (1.0 - ps - pc) * cos / math.pi + ps * ggx.vndf_pdf(self.normal, self.view, dirs, self.alpha)
        if self.coat is not None:
            p = p + pc * ggx.vndf_pdf(self.normal, self.view, dirs, self.coat_alpha)
        return p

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
        if self.coat is not None:
            coat = diffuse & (u[:, 0] < self.glossy_probability + self.coat_probability)
            if coat.any():
                dirs[coat] = ggx.sample_vndf(self.normal[coat], self.view[coat], self.coat_alpha[coat],
                                             u[coat, 1:])
            diffuse &= ~coat
        if diffuse.any():
            dirs[diffuse] = sample_cosine(self.normal[diffuse], u[diffuse, 1:])
        return dirs, self.pdf(dirs)
