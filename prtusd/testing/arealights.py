"""Area-light test stages: a UsdLux Sphere/Disk/Rect/CylinderLight on a :class:`StageBuilder`, and the
dome + sun + rect-light stage of docs/lights.md (each light alone against ``prtusd reference``)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from pxr import Gf, Sdf, UsdGeom, UsdLux

from prtusd.testing import meshes
from prtusd.testing.stages import StageBuilder

ALBEDO = 0.8
SCHEMAS = {"SphereLight": UsdLux.SphereLight, "DiskLight": UsdLux.DiskLight, "RectLight": UsdLux.RectLight,
           "CylinderLight": UsdLux.CylinderLight}


def area_light(b: StageBuilder, kind: str, name: str, *, translate: Sequence[float] = (0.0, 0.0, 0.0),
               facing: Sequence[float] = (0.0, 0.0, -1.0), intensity: float = 1.0, normalize: bool = False,
               scale: Sequence[float] | None = None, **inputs) -> str:
    """A ``kind`` light at ``translate`` whose −Z (a Rect's and Disk's emitting side) points along ``facing``.

    ``inputs`` are ``inputs:`` floats/bools by name (``radius``, ``width``, ``specular``, …).
    """
    path = f"{b.root}/{name}"
    light = SCHEMAS[kind].Define(b.stage, path)
    light.CreateIntensityAttr(float(intensity))
    if normalize:
        light.CreateNormalizeAttr(True)
    for key, value in inputs.items():
        vt = Sdf.ValueTypeNames.Bool if isinstance(value, bool) else Sdf.ValueTypeNames.Float
        light.GetPrim().CreateAttribute(f"inputs:{key}", vt).Set(value)
    x = UsdGeom.Xformable(light)
    x.AddTranslateOp().Set(Gf.Vec3d(*map(float, translate)))
    rot = Gf.Rotation(Gf.Vec3d(0, 0, -1), Gf.Vec3d(*map(float, facing)))
    x.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(rot.GetQuat())
    if scale is not None:
        x.AddScaleOp().Set(Gf.Vec3f(*map(float, scale)))
    return path


#: The rect light of :func:`dome_sun_rect`: far (its size and the prims' small beside the gap) or close.
RECT_FAR = dict(translate=(2.0, 16.0, 2.0), width=10.0, height=10.0, intensity=6.0)
RECT_CLOSE = dict(translate=(1.5, 4.5, 0.75), width=4.0, height=4.0, intensity=6.0)


def dome_sun_rect(path: str | os.PathLike, *, dome: bool = True, sun: bool = True, rect: str | None = "far",
                  sky: str | os.PathLike | None = None, sphere_segments: int = 48) -> Path:
    """A sphere (r 0.6) 0.25 above a floor (half-size 2), albedo 0.8, under any of: a smooth dome (``sky``, or
    constant 0.3), a 10° sun (E 3 at 50° elevation) and a 2×2 (``"far"``) or 0.8×0.8 (``"close"``) RectLight
    facing the sphere."""
    b = StageBuilder(path)
    mat = b.material("Grey", diffuse_color=(ALBEDO,) * 3, specular_color=(0.0, 0.0, 0.0), roughness=1.0)
    b.mesh("Floor", meshes.plane(2.0), material=mat)
    centre = (0.0, 0.85, 0.0)
    b.mesh("Sphere", meshes.uv_sphere(0.6, segments=sphere_segments, rings=sphere_segments // 2), material=mat,
           translate=centre)
    if dome:
        if sky is not None:
            b.dome(texture=sky)
        else:
            b.dome(intensity=0.3)
    if sun:
        e, a = math.radians(50.0), math.radians(-60.0)
        b.distant(intensity=3.0, angle=10.0, normalize=True,
                  direction=(math.cos(e) * math.sin(a), math.sin(e), -math.cos(e) * math.cos(a)))
    if rect is not None:
        spec = dict(RECT_FAR if rect == "far" else RECT_CLOSE)
        where = spec.pop("translate")
        facing = [c - w for c, w in zip(centre, where)]
        area_light(b, "RectLight", "Rect", translate=where, facing=facing, **spec)
    b.camera(eye=(0.0, 2.6, 6.0), target=(0.0, 0.6, 0.0))
    return b.save()
