"""What T1 reads of the lights: the hashes of the bake-time light set (one T1 for the whole set).

T1 is stored per unit of the set's ``scale`` (:class:`prtusd.usd.lights.LightSet`:
the one light's scale, else 1). So:

- **One light** (the usual dome, or one sun): the hashes cover its
  *distribution* only, not its scale, as before: a dome's image and
  ``to_world``; a sun's angle, ``normalize`` and direction. Intensity,
  exposure and colour change nothing; the renderer multiplies T1 by the new
  scale. A single dome hashes exactly as it always has (old bakes stay fresh).
- **Several lights**: the hashes cover every light, scale included (the
  sum's shape depends on the ratios), in path order. Any change to any light
  (added, removed, turned, brighter) makes T1 stale; a render then reports it
  stale and still multiplies T1 by the set's scale, 1.

Three hashes, as :mod:`prtusd.store.provenance` has always used them:
:func:`light_distribution_hash` (world frame: shape and orientation),
:func:`light_image_hash` (shape only) with :func:`light_frame_hash` (each
light's orientation relative to the prim: an object-frame T1 holds the light
in the prim's frame, so a rigid motion of prim and lights together keeps it).
An area light (Sphere/Disk/Rect/Cylinder/mesh) hashes its shape, sizes,
``normalize`` and its whole transform (position included: its T1 light is
the light seen from the scene's centre, so moving it changes T1); a set with
area lights adds that centre (``LightSet.centre``: a far mesh that moves it
changes what T1 is baked against).
Each function takes a DomeLight, a DistantLight, an AreaLight or a LightSet (duck-typed).
"""

from __future__ import annotations

import numpy as np

from prtusd.store.digests import digest
from prtusd.store.framereach import NORMAL_QUANTUM, mesh_frame, quantized
from prtusd.usd.mesh import Mesh


def _kind(light) -> str:
    return getattr(light, "kind", "dome")


def _ordered(lights) -> list:
    return sorted(lights.lights, key=lambda light: (_kind(light), light.path or ""))


def _image(light):
    return "constant" if light.image is None else np.asarray(light.image, dtype=np.float32)


def _shape(light) -> tuple:
    """What a light's radiance looks like in its own frame, without scale."""
    if _kind(light) == "distant":
        return ("distant", float(light.angle_deg), bool(light.normalize))
    if _kind(light) == "area":
        tri = None if light.triangles is None else np.asarray(light.triangles, np.float64)
        return ("area", light.shape, float(light.radius), float(light.width), float(light.height),
                float(light.length), bool(light.two_sided), bool(light.normalize), tri)
    return ("dome-image", _image(light))


def _scale(light) -> np.ndarray:
    return np.broadcast_to(np.asarray(light.scale, dtype=np.float64), (3,)).copy()


def _orientation(light) -> np.ndarray:
    return np.asarray(light.direction if _kind(light) == "distant" else light.to_world, np.float64)


def _seen_from(lights):
    """Where a set's area lights are seen from (``LightSet.centre``) when it has any, else None."""
    has_area = any(_kind(one) == "area" for one in getattr(lights, "lights", ()))
    return np.asarray(lights.centre, np.float64) if has_area and getattr(lights, "centre", None) is not None \
        else None


def light_distribution_hash(light, centre=None) -> str:
    """The light's (or the set's) radiance distribution in world space; a set of several adds scales. A set
    with area lights adds its ``centre``, where T1 sees them from (``centre``: a single area light's)."""
    if hasattr(light, "lights"):
        seen = _seen_from(light)
        if len(light.lights) == 1:
            return light_distribution_hash(light.lights[0], seen)
        parts = [p for one in _ordered(light) for p in (*_shape(one), _orientation(one), _scale(one))]
        return digest("lights", len(light.lights), *parts, *(() if seen is None else ("seen from", seen)))
    if _kind(light) == "distant":
        return digest("distant", float(light.angle_deg), bool(light.normalize), _orientation(light))
    if _kind(light) == "area":
        return digest(*_shape(light), _orientation(light), *(() if centre is None else ("seen from", centre)))
    return digest("dome", _image(light), np.asarray(light.to_world, dtype=np.float64))


def light_image_hash(light) -> str:
    """The light's (or set's) shape without orientation or scale (a set of several: with scales)."""
    if hasattr(light, "lights"):
        if len(light.lights) == 1:
            return light_image_hash(light.lights[0])
        parts = [p for one in _ordered(light) for p in (*_shape(one), _scale(one))]
        return digest("lights-image", len(light.lights), *parts)
    if _kind(light) in ("distant", "area"):
        return digest(*_shape(light))
    return digest("dome-image", _image(light))


def _relative(light, mesh: Mesh, seen=None) -> np.ndarray:
    R = mesh_frame(mesh)[0]
    if _kind(light) == "area":
        # Where the light is relative to the prim's frame and centre (any move of the light or the prim turns
        # it stale), and to ``seen``, the scene's centre the T1 light is seen from (it moves with the scene)
        m = np.asarray(light.to_world, np.float64)
        pts = np.asarray(mesh.points, np.float64)
        centre = 0.5 * (pts.min(0) + pts.max(0))
        parts = [quantized(R.T @ m[:3, :3], NORMAL_QUANTUM).ravel(),
                 quantized(R.T @ (m[:3, 3] - centre), NORMAL_QUANTUM).ravel()]
        if seen is not None:
            parts.append(quantized(R.T @ (m[:3, 3] - seen), NORMAL_QUANTUM).ravel())
        return np.concatenate(parts)
    return quantized(R.T @ _orientation(light)[:3] if _kind(light) == "distant"
                     else R.T @ _orientation(light)[:3, :3], NORMAL_QUANTUM)


def light_frame_hash(light, mesh: Mesh) -> str:
    """Each light's orientation relative to the prim, ``Rᵀ·to_world`` (a sun: ``Rᵀ·direction``)."""
    if hasattr(light, "lights"):
        seen = _seen_from(light)
        if len(light.lights) == 1:
            return digest("light-frame", _relative(light.lights[0], mesh, seen))
        return digest("lights-frame", *[_relative(one, mesh, seen) for one in _ordered(light)])
    return digest("light-frame", _relative(light, mesh))
