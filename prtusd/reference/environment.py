r"""The DomeLight as a function of world direction, and importance sampling of it.

:class:`Environment` wraps a :class:`prtusd.usd.light.DomeLight` for Monte Carlo:
radiance lookups, a pdf and a sampler. PRT and the reference must see the
same environment, so the lookup is the discretization
:func:`prtusd.shmath.latlong.project_latlong` integrates.

Conventions
-----------
Frames
    World direction ``d`` → light frame ``dᵀ·to_world`` (= ``to_worldᵀ d``;
    ``to_world`` is orthogonal, a reflection allowed). Light-frame latlong
    as :func:`prtusd.shmath.latlong.latlong_directions`: texel (row r, column c) spans
    θ_y ∈ [πr/H, π(r+1)/H] from +Y (row 0 = top) and u ∈ [c/W, (c+1)/W]
    with direction ``(sin θ_y sin 2πu, cos θ_y, −sin θ_y cos 2πu)``: the
    image centre looks toward +Z, u = ¼ toward +X.
Radiance (:meth:`Environment.radiance`)
    **Piecewise constant per texel** (nearest texel, no filtering) times the
    light's ``scale``: exactly the function whose SH ``project_latlong``
    computes with the texels' exact solid angles (up to its midpoint rule
    for ``y_i`` inside a texel), so the reference lights with the
    environment PRT projects. ``image=None`` is the constant ``scale``.
Background (:meth:`Environment.background`)
    What ``glsl/dome.frag`` draws behind geometry: the latlong fetched
    **bilinearly** (GL ``LINEAR``, repeat in u, clamp to edge in θ:
    :func:`prtusd.shmath.latlong.latlong_bilinear`) in the given direction,
    times ``scale``.
Sampling (:meth:`Environment.sample`)
    A piecewise-constant distribution over texels with probability
    ∝ luminance(|scaled radiance|) × solid angle (one cumulative table over
    all H·W texels, searched by bisection: the marginal/conditional pair in
    one step), then a point uniform in solid angle inside the texel (u
    uniform, cos θ_y uniform). The solid-angle pdf is therefore
    ``lum_t / Σ_t lum_t Ω_t`` on texel t, zero on black texels. All
    tables are float64: a 10⁶ dynamic range (a one-texel sun) changes
    nothing but the probabilities. A constant dome, or an image with no
    light at all, is sampled uniformly over the sphere (pdf 1/(4π)).

References
----------
- M. Pharr, W. Jakob, G. Humphreys, *Physically Based Rendering*, 4th ed.,
  §A.5 and §12.5 (piecewise-constant 2-D distributions, image infinite
  lights).
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath.color import LUMINANCE
from prtusd.shmath.latlong import latlong_bilinear, latlong_solid_angles, latlong_texel
from prtusd.shmath.sampling import uniform_sphere
from prtusd.shmath.vec import unit
from prtusd.usd.light import DomeLight

_INV_4PI = 1.0 / (4.0 * math.pi)


class Environment:
    """A DomeLight for lookups and importance sampling (see the module docs).

    Parameters
    ----------
    dome : prtusd.usd.light.DomeLight
    """

    def __init__(self, dome: DomeLight) -> None:
        self.dome = dome
        self.scale = np.broadcast_to(np.asarray(dome.scale, dtype=np.float64), (3,)).copy()
        self.to_world = np.asarray(dome.to_world, dtype=np.float64)
        self.image = None
        self.uniform = True
        if dome.image is not None:
            img = np.asarray(dome.image, dtype=np.float64)
            if img.ndim == 2:
                img = img[..., None]
            if img.shape[2] < 3:
                img = np.repeat(img[..., :1], 3, axis=2)
            if not np.all(np.isfinite(img)):
                raise ValueError("the dome's latlong image has NaN or infinite texels.")
            self.image = np.ascontiguousarray(img[..., :3] * self.scale)  # scaled radiance
            h, w = self.image.shape[:2]
            self.height, self.width = h, w
            self.row_omega = latlong_solid_angles(h, w)                   # (H,)
            lum = np.abs(self.image) @ LUMINANCE                          # (H, W)
            weights = (lum * self.row_omega[:, None]).ravel()
            total = float(weights.sum())
            if total > 0.0 and np.isfinite(total):
                self.uniform = False
                self._lum_over_total = (lum / total).ravel()              # pdf per texel
                cdf = np.cumsum(weights)
                self._cdf = cdf / cdf[-1]
                self._cos_edges = np.cos(math.pi * np.arange(h + 1) / h)

    # ---------------------------------------------------------------- lookups

    def to_light(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) world directions → light frame."""
        return np.asarray(dirs_world, dtype=np.float64) @ self.to_world

    def radiance(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) scaled radiance, piecewise constant per texel, at unit world directions."""
        dirs_world = np.asarray(dirs_world, dtype=np.float64)
        if self.image is None:
            return np.broadcast_to(self.scale, dirs_world.shape).copy()
        row, col = latlong_texel(self.to_light(dirs_world), self.height, self.width)
        return self.image[row, col]

    def background(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) scaled radiance fetched bilinearly, as the rasterizer's background."""
        dirs_world = np.asarray(dirs_world, dtype=np.float64)
        if self.image is None:
            return np.broadcast_to(self.scale, dirs_world.shape).copy()
        return latlong_bilinear(self.image, unit(self.to_light(dirs_world)))

    def integral(self) -> np.ndarray:
        """(3,) ``∫ L dω`` of :meth:`radiance` (exact for the piecewise-constant map)."""
        if self.image is None:
            return 4.0 * math.pi * self.scale
        return np.einsum("hwc,h->c", self.image, self.row_omega)

    # --------------------------------------------------------------- sampling

    def pdf(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N,) solid-angle pdf of :meth:`sample` at unit world directions."""
        dirs_world = np.asarray(dirs_world, dtype=np.float64)
        if self.uniform:
            return np.full(dirs_world.shape[0], _INV_4PI)
        row, col = latlong_texel(self.to_light(dirs_world), self.height, self.width)
        return self._lum_over_total[row * self.width + col]

    def sample(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Importance-sample directions.

        Parameters
        ----------
        u : (N, 3) uniforms in [0, 1)
            ``u[:, 0]`` picks the texel, ``u[:, 1:]`` the point inside it.

        Returns
        -------
        dirs : (N, 3) float64
            Unit world directions.
        pdf : (N,) float64
            Solid-angle pdf (:meth:`pdf`), > 0.
        radiance : (N, 3) float64
            :meth:`radiance` at ``dirs``.
        """
        u = np.asarray(u, dtype=np.float64)
        n = u.shape[0]
        if self.uniform:
            d = uniform_sphere(u[:, 1:]) @ self.to_world.T
            return d, np.full(n, _INV_4PI), self.radiance(d)
        texel = np.minimum(np.searchsorted(self._cdf, u[:, 0], side="right"), self._cdf.size - 1)
        row, col = np.divmod(texel, self.width)
        uu = (col + u[:, 1]) / self.width
        c0, c1 = self._cos_edges[row], self._cos_edges[row + 1]
        cos_t = c0 + (c1 - c0) * u[:, 2]
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
        phi = 2.0 * math.pi * uu
        d_light = np.stack([sin_t * np.sin(phi), cos_t, -sin_t * np.cos(phi)], axis=1)
        d = d_light @ self.to_world.T
        return d, self._lum_over_total[texel], self.image[row, col]
