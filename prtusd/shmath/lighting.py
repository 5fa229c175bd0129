"""Light → SH: the one projection of a dome's radiance that bake, renderer and reference share.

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
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath import latlong


def light_coefficients(dome, bands: int, *, unit: bool = False) -> np.ndarray:
    """(k, 3) float64 world-space SH of the dome's radiance (module docs).

    Parameters
    ----------
    dome : DomeLight
        ``image``, ``to_world`` and ``scale`` are read.
    bands : int
    unit : bool
        Leave the dome's ``scale`` out (T1's unit light).
    """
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
