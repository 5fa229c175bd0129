r"""A spherical cap (a DistantLight's disk) in SH: exact zonal coefficients, rotated to the source.

A disk of uniform radiance 1 and angular *radius* (half-angle) α about +Z
is the indicator of the cap :math:`\cos\theta \ge t`, :math:`t = \cos α`.
Its zonal coefficients (SH of :mod:`prtusd.shmath.sh`) are exact:

.. math::

    z_l = 2\pi\sqrt{\tfrac{2l+1}{4\pi}}\int_t^1 P_l(x)\,dx,\qquad
    \int_t^1 P_0 = 1 - t = 2\sin^2\tfrac{α}{2},\qquad
    \int_t^1 P_l = \frac{\sin^2α\,P_l'(t)}{l(l+1)}\ (l \ge 1),

the last from :math:`\tfrac{d}{dx}[(1-x^2)P_l'] = -l(l+1)P_l`. The
derivatives come from :math:`P_{l+1}' = P_{l-1}' + (2l+1)P_l`, a sum of
positive terms near t = 1, so nothing cancels for a 0.5° sun (the textbook
:math:`(P_{l-1}-P_{l+1})/(2l+1)` loses ~4 digits there). A delta light of
illuminance 1 (α → 0 with radiance ``1/(π sin²α)``) has
:math:`z_l = \sqrt{(2l+1)/(4π)}`: :func:`cap_zonal` with ``normalized=True``
tends to it.

:func:`distant_coefficients` rotates the lobe to the source direction
(:func:`prtusd.shmath.zonal.rotate_zonal`) and optionally windows it
(:func:`prtusd.shmath.zonal.window`: fewer ripples, a softer, slightly
weaker sun).
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath.sh import check_bands
from prtusd.shmath.zonal import rotate_zonal, window


def legendre_and_derivative(t: float, bands: int) -> tuple[np.ndarray, np.ndarray]:
    """(B,) :math:`P_l(t)` and (B,) :math:`P_l'(t)`, l = 0 … B-1, by the stable recurrences."""
    bands = check_bands(bands)
    p = np.zeros(bands + 1)
    dp = np.zeros(bands + 1)
    p[0] = 1.0
    p[1] = t
    dp[1] = 1.0
    for l in range(1, bands):
        p[l + 1] = ((2 * l + 1) * t * p[l] - l * p[l - 1]) / (l + 1)
        dp[l + 1] = dp[l - 1] + (2 * l + 1) * p[l]
    return p[:bands], dp[:bands]


def cap_integrals(half_angle: float, bands: int) -> np.ndarray:
    r"""(B,) exact :math:`\int_{\cos α}^1 P_l(x)\,dx` (module docs)."""
    a = float(half_angle)
    _, dp = legendre_and_derivative(math.cos(a), bands)
    l = np.arange(bands)
    out = np.empty(bands)
    out[0] = 2.0 * math.sin(0.5 * a) ** 2
    out[1:] = math.sin(a) ** 2 * dp[1:] / (l[1:] * (l[1:] + 1.0))
    return out


def cap_zonal(half_angle: float, bands: int, *, normalized: bool = False) -> np.ndarray:
    r"""(B,) zonal coefficients of a cap of half-angle ``half_angle`` (radians) about +Z.

    Radiance 1 inside the cap; with ``normalized`` the radiance is
    :math:`1/(\pi\sin^2α)`, i.e. illuminance 1 at normal incidence, and
    ``half_angle = 0`` is the delta light :math:`\sqrt{(2l+1)/(4\pi)}`.
    ``half_angle`` is clamped to [0, π].
    """
    bands = check_bands(bands)
    a = min(max(float(half_angle), 0.0), math.pi)
    l = np.arange(bands)
    norm = 2.0 * math.pi * np.sqrt((2 * l + 1) / (4.0 * math.pi))
    if not normalized:
        return norm * cap_integrals(a, bands)
    if a == 0.0:
        return np.sqrt((2 * l + 1) / (4.0 * math.pi))
    if a > 0.5 * math.pi:
        raise ValueError("a normalized cap needs a half-angle of at most 90 degrees.")
    s2 = math.sin(a) ** 2
    _, dp = legendre_and_derivative(math.cos(a), bands)
    per = np.empty(bands)            # ∫ P_l / (π sin²α), without the sin² that cancels
    per[0] = 2.0 * math.sin(0.5 * a) ** 2 / s2
    per[1:] = dp[1:] / (l[1:] * (l[1:] + 1.0))
    return norm * per / math.pi


def distant_coefficients(direction, half_angle: float, bands: int, *, normalized: bool = False,
                         window_kind: str = "none") -> np.ndarray:
    """(k,) world SH of a cap about the unit ``direction`` (toward the source), optionally windowed."""
    z = cap_zonal(half_angle, bands, normalized=normalized) * window(bands, window_kind)
    d = np.asarray(direction, dtype=np.float64).reshape(1, 3)
    return rotate_zonal(z, d / np.linalg.norm(d))[0]
