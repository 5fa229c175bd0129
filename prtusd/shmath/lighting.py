"""Light → SH: the one projection of the lights' radiance that bake, renderer and reference share.

Conventions
-----------
- The dome is anything with ``image`` ((H, W) or (H, W, C) linear latlong
  radiance, row 0 the top, or None for a constant dome), ``to_world``
  ((3, 3) light frame → world) and ``scale`` ((3,) RGB): a
  :class:`prtusd.usd.light.DomeLight`. This module reads those three
  attributes and imports nothing from :mod:`prtusd.usd`.
- The coefficients are world-space SH (:mod:`prtusd.shmath.sh`), (k, 3)
  RGB float64, from :func:`prtusd.shmath.latlong.project_latlong` (exact
  per-texel solid angles, texel-centre directions). A dome without an image
  is the constant radiance ``scale``: ``L_0 = √(4π)·scale``, every other
  coefficient 0.
- ``unit=True`` leaves the scale out: what the inter-reflection texture T1 is
  stored against (per unit light scale), and what the renderer multiplies by
  the current scale.
- A distant light (``kind == "distant"``: ``direction``, ``half_angle``,
  ``normalize``, ``scale``, :class:`prtusd.usd.lights.DistantLight`) is its
  disk projected exactly as a cap (:func:`prtusd.shmath.cap.distant_coefficients`):
  radiance ``scale`` (``normalize`` off) or ``scale/(π sin²α)`` (on), a
  delta light of illuminance ``scale`` for angle 0. ``window`` (a
  :func:`prtusd.shmath.zonal.window` kind, default ``"none"``) tapers the
  suns' caps only (a dome's image is projected as it is).
- A light set (anything with ``lights`` and ``scale``,
  :class:`prtusd.usd.lights.LightSet`) is the sum of its lights;
  ``unit=True`` divides by the set's ``scale`` (the one light's, else 1), so
  ``L = set.scale · unit`` always.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath import latlong
from prtusd.shmath.cap import distant_coefficients


def light_coefficients(dome, bands: int, *, unit: bool = False, window: str = "none") -> np.ndarray:
    """(k, 3) float64 world-space SH of the light's radiance (module docs).

    Parameters
    ----------
    dome : DomeLight, DistantLight or LightSet
        A dome's ``image``, ``to_world`` and ``scale`` are read; a sun's and a set's as the module says.
    bands : int
    unit : bool
        Leave the ``scale`` out (T1's unit light).
    window : str
        Window of the suns' caps (``"none"``, ``"hann"``, ``"lanczos"``).
    """
    if hasattr(dome, "lights"):
        if len(dome.lights) == 1:
            return light_coefficients(dome.lights[0], bands, unit=unit, window=window)
        return sum((light_coefficients(light, bands, window=window) for light in dome.lights),
                   np.zeros((bands * bands, 3)))     # the set's scale is 1: unit or not alike
    if getattr(dome, "kind", "dome") == "distant":
        scale = np.ones(3) if unit else np.broadcast_to(np.asarray(dome.scale, dtype=np.float64), (3,))
        normalized = bool(dome.normalize) or dome.half_angle == 0.0
        sh = distant_coefficients(dome.direction, dome.half_angle, bands, normalized=normalized,
                                  window_kind=window)
        return sh[:, None] * scale[None, :]
    scale = np.ones(3) if unit else np.broadcast_to(np.asarray(dome.scale, dtype=np.float64), (3,))
    k = bands * bands
    if dome.image is None:
        out = np.zeros((k, 3))
        out[0] = math.sqrt(4.0 * math.pi) * scale
        return out
    image = np.asarray(dome.image, dtype=np.float64)
    if image.ndim == 2:
        image = image[..., None]
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    coeffs = latlong.project_latlong(image[..., :3], np.asarray(dome.to_world, dtype=np.float64), bands)
    return coeffs * scale[None, :]
