r"""A DistantLight for the reference: next-event estimation by uniform cone sampling of its disk.

:class:`Sun` wraps a :class:`prtusd.usd.lights.DistantLight`. The disk of
half-angle α about ``direction`` has solid angle :math:`Ω = 2π(1-\cos α) =
4π\sin^2(α/2)` (computed so, no cancellation at 0.5°). A sample is uniform in
solid angle inside the cone (:math:`\cos θ = 1 - u_1(1-\cos α)`,
:math:`φ = 2πu_2`), pdf :math:`1/Ω`, so its weight ``L·Ω`` times the BRDF,
the cosine and the visibility is the estimate of the disk's direct light.
A delta light (angle 0) is its direction with weight ``E`` (the illuminance
at normal incidence). No MIS: BRDF-sampled rays never count the sun (the
dome's estimator does not see it), so the estimate is unbiased; the cone is
~2e-4 sr at 1°, where BRDF sampling would almost never hit it.
"""

from __future__ import annotations

import math

import numpy as np


def _frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``d`` to an orthonormal basis."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t = np.cross(d, a)
    t /= np.linalg.norm(t)
    return t, np.cross(d, t)


class Sun:
    """A DistantLight's disk as the reference samples it (module docs)."""

    def __init__(self, light) -> None:
        self.light = light
        self.direction = np.asarray(light.direction, dtype=np.float64)
        self.direction = self.direction / np.linalg.norm(self.direction)
        self.half_angle = float(light.half_angle)
        self.delta = bool(light.is_delta)
        self.one_minus_cos = 2.0 * math.sin(0.5 * self.half_angle) ** 2
        self.solid_angle = 2.0 * math.pi * self.one_minus_cos
        # The weight of one sample: L·Ω for a disk, the illuminance E for a delta light.
        self.weight = np.asarray(light.illuminance() if self.delta else light.radiance() * self.solid_angle,
                                 dtype=np.float64)
        self._t, self._b = _frame(self.direction)

    def sample(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) unit world directions toward the disk and (N, 3) weights (``L·Ω`` or ``E``)."""
        u = np.asarray(u, dtype=np.float64)
        n = u.shape[0]
        if self.delta:
            return np.broadcast_to(self.direction, (n, 3)).copy(), np.broadcast_to(self.weight, (n, 3)).copy()
        one_minus = u[:, 0] * self.one_minus_cos
        cos_t = 1.0 - one_minus
        sin_t = np.sqrt(np.maximum(0.0, one_minus * (2.0 - one_minus)))
        phi = 2.0 * math.pi * u[:, 1]
        d = (cos_t[:, None] * self.direction + (sin_t * np.cos(phi))[:, None] * self._t
             + (sin_t * np.sin(phi))[:, None] * self._b)
        return d, np.broadcast_to(self.weight, (n, 3)).copy()
