r"""The scene's light set: every visible DomeLight, DistantLight and area light, read through one path.

:func:`read_lights` turns the light prims :func:`prtusd.usd.stage.read_scene`
found into a :class:`LightSet` (domes by :func:`prtusd.usd.light.read_dome`,
suns by :func:`read_distant`, Sphere/Disk/Rect/CylinderLights and mesh
lights by :mod:`prtusd.usd.arealights`; the inputs every light has by
:mod:`prtusd.usd.luxinputs`). Several lights add up (in SH:
:func:`prtusd.shmath.lighting.light_coefficients`; in the reference: each
light is sampled and the estimates summed).

DistantLight (UsdLux)
---------------------
- Light travels along −Z of the light's transform, so the source lies toward
  its +Z: ``direction = rotation_part(M)·(0, 0, 1)`` in world space (as domes,
  :func:`prtusd.usd.xform.rotation_part`).
- ``inputs:angle`` is the disk's angular **diameter** in degrees; its
  half-angle is ``α = angle/2``. Angles above 180° are clamped to 180° with a
  warning; negative angles are an error.
- ``normalize`` off: ``intensity`` (times exposure, colour, …: ``scale``) is
  the disk's radiance L, and the illuminance at normal incidence is
  ``L·π·sin²α``. ``normalize`` on: ``scale`` is that illuminance and
  ``L = scale / (π sin²α)``. ``angle = 0`` is a delta light of illuminance
  ``scale`` (``intensity·2^exposure…``) with ``normalize`` on or off.

The light set
-------------
``LightSet.lights`` holds the domes, the suns, then the area lights, each in
stage order. ``LightSet.centre`` is the scene's bounding-box centre: where a
projection of the whole set (the bake's T1) sees the area lights from (the
renderer sees them from each prim's centre instead: docs/lights.md).
``LightSet.scale`` is what T1 is stored per unit of and what the renderer
multiplies it by: the one light's ``scale`` when the set has exactly one
light (so its intensity, exposure and colour change no bake), else
``(1, 1, 1)`` (the set's SH is then the sum with every scale applied).
``LightSet.dome`` is the first dome (what the background shows), a black
constant dome when the set has only suns. A stage with no light at all
gets the default environment (``is_default``): a constant white dome of
radiance 1, and a warning says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pxr import UsdLux

from prtusd.core.errors import PrtError
from prtusd.usd.arealights import AreaLight, close_prims, is_mesh_light, read_area, read_mesh_light
from prtusd.usd.light import DomeLight, read_dome
from prtusd.usd.luxinputs import LightInputs, light_input_warnings, read_light_inputs
from prtusd.usd.xform import rotation_part, to_matrix

#: Largest DistantLight ``angle`` (degrees): a disk is at most a hemisphere.
MAX_ANGLE_DEG = 180.0


@dataclass
class DistantLight:
    """A ``UsdLux.DistantLight`` (module docs).

    ``direction`` (3,) unit world vector toward the source; ``angle_deg`` the
    disk's angular diameter (clamped to [0, 180]); ``scale`` (3,)
    ``intensity · 2^exposure · color · blackbody · diffuse``; ``normalize``
    as authored.
    """

    path: str
    direction: np.ndarray
    angle_deg: float
    scale: np.ndarray
    normalize: bool = False
    inputs: LightInputs | None = field(default=None, repr=False)
    kind = "distant"

    @property
    def half_angle(self) -> float:
        """α = angle/2, radians."""
        return math.radians(0.5 * self.angle_deg)

    @property
    def is_delta(self) -> bool:
        return self.angle_deg == 0.0

    @property
    def solid_angle(self) -> float:
        """Ω = 2π(1 − cos α) of the disk (0 for a delta light)."""
        return 4.0 * math.pi * math.sin(0.5 * self.half_angle) ** 2

    def radiance(self) -> np.ndarray | None:
        """(3,) the disk's radiance; None for a delta light."""
        if self.is_delta:
            return None
        return self.scale / (math.pi * math.sin(self.half_angle) ** 2) if self.normalize else self.scale.copy()

    def illuminance(self) -> np.ndarray:
        """(3,) illuminance at normal incidence, ``L·π·sin²α`` (``scale`` when normalized or a delta)."""
        if self.is_delta or self.normalize:
            return self.scale.copy()
        return self.scale * math.pi * math.sin(self.half_angle) ** 2


def read_distant(prim, tc, xcache, warn) -> DistantLight:
    """A visible DistantLight at ``tc``; ``warn`` receives what prtusd does differently (module docs)."""
    inputs = read_light_inputs(prim, tc)
    for message in light_input_warnings(inputs):
        warn(message)
    angle = float(UsdLux.DistantLight(prim).GetAngleAttr().Get(tc))
    if not math.isfinite(angle) or angle < 0.0:
        raise PrtError(f"DistantLight {inputs.path}: inputs:angle {angle:g} must be a finite angle >= 0 degrees.")
    if angle > MAX_ANGLE_DEG:
        warn(f"DistantLight {inputs.path}: inputs:angle {angle:g} is above {MAX_ANGLE_DEG:g} degrees (a disk "
             f"is at most a hemisphere); clamped to {MAX_ANGLE_DEG:g}.")
        angle = MAX_ANGLE_DEG
    R = rotation_part(to_matrix(xcache.GetLocalToWorldTransform(prim))[:3, :3])
    direction = R @ np.array([0.0, 0.0, 1.0])
    return DistantLight(path=inputs.path, direction=direction / np.linalg.norm(direction), angle_deg=angle,
                        scale=inputs.scale, normalize=inputs.normalize, inputs=inputs)


def _black_dome() -> DomeLight:
    return DomeLight(path=None, image=None, scale=np.zeros(3))


def default_dome() -> DomeLight:
    """The default environment: a constant white dome of radiance 1."""
    return DomeLight(path=None, image=None, scale=np.ones(3), is_default=True)


@dataclass
class LightSet:
    """The scene's lights (module docs): domes then suns; sums in SH."""

    lights: list = field(default_factory=list)
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))   # where the set's SH sees area lights

    @classmethod
    def of(cls, dome: DomeLight | None) -> LightSet:
        """A set of one dome (the default environment when None)."""
        return cls([default_dome() if dome is None else dome])

    @property
    def domes(self) -> list[DomeLight]:
        return [light for light in self.lights if light.kind == "dome"]

    @property
    def distant(self) -> list[DistantLight]:
        return [light for light in self.lights if light.kind == "distant"]

    @property
    def area(self) -> list[AreaLight]:
        """The area lights (Sphere, Disk, Rect, Cylinder, mesh): seen per prim by the renderer."""
        return [light for light in self.lights if light.kind == "area"]

    @property
    def is_default(self) -> bool:
        return len(self.lights) == 1 and bool(getattr(self.lights[0], "is_default", False))

    @property
    def dome(self) -> DomeLight:
        """The first dome (the background), a black constant dome when there is none."""
        domes = self.domes
        return domes[0] if domes else _black_dome()

    @property
    def scale(self) -> np.ndarray:
        """(3,) what T1 is stored per unit of: the one light's scale, else ones (module docs)."""
        if len(self.lights) == 1:
            return np.broadcast_to(np.asarray(self.lights[0].scale, dtype=np.float64), (3,)).copy()
        return np.ones(3)


def read_lights(dome_prims, distant_prims, tc, xcache, up_axis: str, warn, area_prims=(), mesh_lights=(),
                meshes=()) -> LightSet:
    """The :class:`LightSet` of the visible light prims (the default environment when there is none).

    ``area_prims``: Sphere/Disk/Rect/CylinderLight prims; ``mesh_lights``:
    ``(prim, Mesh)`` pairs; ``meshes``: the scene's meshes (their box is
    ``centre``; an area light close to one is warned about and keeps the list
    in ``close_prims``).
    """
    lights: list = []
    for prim in dome_prims:
        dome = read_dome(prim, tc, xcache, up_axis)
        for message in light_input_warnings(dome.inputs):
            warn(message)
        lights.append(dome)
    lights += [read_distant(prim, tc, xcache, warn) for prim in distant_prims]
    area = [read_area(prim, tc, xcache, warn) for prim in area_prims]
    area += [read_mesh_light(prim, mesh, tc, warn) for prim, mesh in mesh_lights]
    for light in area:
        light.close_prims = close_prims(light, meshes)
        if light.close_prims:
            names = ", ".join(f"{p} ({r:.2g})" for p, r in light.close_prims[:3])
            more = f" and {len(light.close_prims) - 3} more" if len(light.close_prims) > 3 else ""
            warn(f"{light.inputs.kind} {light.path} is close to {names}{more} relative to their size (half-"
                 "diagonal over the gap to the light); prtusd lights each prim with the light as seen from its "
                 "bounding-box centre, which is only approximate there.")
    lights += area
    out = LightSet(lights) if lights else LightSet.of(None)
    if meshes:
        pts = np.concatenate([np.asarray(m.points, np.float64) for m in meshes])
        out.centre = 0.5 * (pts.min(0) + pts.max(0))
    return out


__all__ = ["AreaLight", "DistantLight", "LightSet", "default_dome", "is_mesh_light", "read_distant",
           "read_lights"]
