r"""Area lights for the reference: next-event estimation on the emitting surface.

:class:`Emitter` wraps a :class:`prtusd.usd.arealights.AreaLight`. One
sample per path: a point ``q`` on the surface, uniform in the shape's local
parameters (:func:`prtusd.shmath.arealight.emitter_points`, the same surface
the SH projection integrates; its weight ``w`` carries the area), so with
``ω = (q − p)/|q − p|`` the estimate of the light's direct term is

.. math::  f(ω)\,\max(0, n_p·ω)\,L\,w\,\max(0, −n_q·ω)/|q − p|^2\,V(p, q)

(``|n_q·ω|`` for a two-sided mesh light), ``V`` a shadow ray that stops
short of ``q``. No MIS: the lights are not in the traced scene (a mesh
light's mesh is, but a BRDF sample hitting it adds no emission), so BRDF
samples never count them and the sum is unbiased.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath.arealight import emitter_points
from prtusd.shmath.vec import unit

#: A shadow ray stops this fraction short of the light's surface (so a mesh light does not shadow itself).
SHADOW_SHORTEN = 1e-4


class Emitter:
    """An area light as the reference samples it (module docs)."""

    def __init__(self, light) -> None:
        self.light = light
        self.radiance = np.asarray(light.radiance(), dtype=np.float64)
        self.two_sided = bool(getattr(light, "two_sided", False))

    def sample(self, u: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) unit directions from ``points`` toward the sampled surface points, (N,) their distances
        and (N, 3) weights ``L·w·max(0, −n_q·ω)/d²`` (the BRDF and ``n_p·ω`` left to the caller)."""
        q, nq, w = emitter_points(self.light, np.asarray(u, dtype=np.float64)[:, :2])
        v = q - np.asarray(points, dtype=np.float64)
        d2 = np.einsum("ij,ij->i", v, v)
        d = np.sqrt(np.maximum(d2, 1e-300))
        omega = unit(v)
        cos_l = -np.einsum("ij,ij->i", nq, omega)
        if self.two_sided:
            cos_l = np.abs(cos_l)
        g = w * np.maximum(cos_l, 0.0) / np.maximum(d2, 1e-300)
        return omega, d, g[:, None] * self.radiance[None, :]
