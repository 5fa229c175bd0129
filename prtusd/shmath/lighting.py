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
- An area light (``kind == "area"``, :class:`prtusd.usd.arealights.AreaLight`)
  is its radiance as seen from the point ``at``
  (:func:`prtusd.shmath.arealight.area_coefficients`): a set's ``centre``
  unless given. ``area=False`` leaves area lights out (the renderer adds
  them per prim, :func:`area_light_coefficients`, at each prim's centre).
- ``term="specular"`` gives the glossy term's light: each light's
  ``inputs.specular_scale`` (``intensity·2^exposure·color·…·specular``) in
  place of ``scale`` (which carries ``diffuse``); ``unit`` ignores it.
- A light set (anything with ``lights`` and ``scale``,
  :class:`prtusd.usd.lights.LightSet`) is the sum of its lights;
  ``unit=True`` divides by the set's ``scale`` (the one light's, else 1), so
  ``L = set.scale · unit`` always.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath import latlong
from prtusd.shmath.arealight import area_coefficients, area_coefficients_at
from prtusd.shmath.cap import distant_coefficients


def _scale(light, unit: bool, term: str) -> np.ndarray:
    if unit:
        return np.ones(3)
    inputs = getattr(light, "inputs", None)
    value = inputs.specular_scale if term == "specular" and inputs is not None else light.scale
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (3,))


def light_coefficients(dome, bands: int, *, unit: bool = False, window: str = "none", term: str = "diffuse",
                       at=None, area: bool = True) -> np.ndarray:
    """(k, 3) float64 world-space SH of the light's radiance (module docs).

    Parameters
    ----------
    dome : DomeLight, DistantLight, AreaLight or LightSet
        A dome's ``image``, ``to_world`` and ``scale`` are read; a sun's and a set's as the module says.
    bands : int
    unit : bool
        Leave the ``scale`` out (T1's unit light).
    window : str
        Window of the suns' caps (``"none"``, ``"hann"``, ``"lanczos"``).
    term : {"diffuse", "specular"}
        Whose multiplier the lights carry (module docs).
    at : (3,) array_like, optional
        Where area lights are seen from (default: the set's ``centre``).
    area : bool
        Include the area lights.
    """
    if hasattr(dome, "lights"):
        if at is None:
            at = getattr(dome, "centre", np.zeros(3))
        chosen = [light for light in dome.lights if area or getattr(light, "kind", "dome") != "area"]
        if len(dome.lights) == 1:
            if not chosen:
                return np.zeros((bands * bands, 3))
            return light_coefficients(dome.lights[0], bands, unit=unit, window=window, term=term, at=at)
        return sum((light_coefficients(light, bands, window=window, term=term, at=at) for light in chosen),
                   np.zeros((bands * bands, 3)))     # the set's scale is 1: unit or not alike
    scale = _scale(dome, unit, term)
    if getattr(dome, "kind", "dome") == "area":
        radiance = scale / max(dome.area, 1e-300) if dome.normalize else scale
        point = np.zeros(3) if at is None else np.asarray(at, dtype=np.float64)
        return area_coefficients(dome, point, bands)[:, None] * radiance[None, :]
    if getattr(dome, "kind", "dome") == "distant":
        normalized = bool(dome.normalize) or dome.half_angle == 0.0
        sh = distant_coefficients(dome.direction, dome.half_angle, bands, normalized=normalized,
                                  window_kind=window)
        return sh[:, None] * scale[None, :]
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


def area_light_coefficients(lights, points, bands: int, *, term: str = "diffuse") -> np.ndarray:
    """(N, k, 3) world SH of the set's area lights as seen from each of ``points`` (N, 3) (module docs)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(points), bands * bands, 3))
    for light in getattr(lights, "area", []):
        scale = _scale(light, False, term)
        radiance = scale / max(light.area, 1e-300) if light.normalize else scale
        out += area_coefficients_at(light, points, bands)[:, :, None] * radiance[None, None, :]
    return out


def has_specular_split(lights) -> bool:
    """Does any light of the set give its glossy term another multiplier than its diffuse one?"""
    members = lights.lights if hasattr(lights, "lights") else [lights]
    return any(getattr(one, "inputs", None) is not None and one.inputs.specular != one.inputs.diffuse
               for one in members)
