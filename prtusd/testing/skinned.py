"""A skinned bar: a UsdSkel stage whose pose at time 1 has a closed form, and its plain twin.

:func:`skinned_bar` writes ``/World/Char`` (a SkelRoot) with a two-joint
Skeleton ``Skel`` (``root``, ``root/tip`` at y = 0.5; the Skeleton
translated by :data:`SKEL_OFFSET`), its SkelAnimation (the tip joint
turned :data:`BEND_DEG` about +Z at time 1, rest at time 0) and the box
``Bar`` (x, z in ±0.1, y in [0, 1]) whose bottom points are bound to
``root`` and top points to ``tip``; the mesh's own ``xformOp`` (a translate
of 5 along x) must not apply. :func:`posed_points` is its world pose at a
time by hand (the top points turned about (0, 0.5, 0), then the Skeleton's
offset), and :func:`plain_bar` writes the same floor with a plain mesh
authored at those points.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
from pxr import Gf, UsdGeom, UsdSkel, Vt

from prtusd.testing.meshes import box, plane
from prtusd.testing.stages import StageBuilder

#: The tip joint's turn about +Z at time 1 (degrees), and the Skeleton's translation.
BEND_DEG = 60.0
SKEL_OFFSET = (0.5, 0.0, 0.0)
CHAR = "/World/Char"


def _bar():
    data = replace(box((0.1, 0.5, 0.1)), normals=None)     # normals computed from the (posed) points
    points = np.asarray(data.points, float) + [0.0, 0.5, 0.0]
    return data, points


def posed_points(time: float) -> np.ndarray:
    """(P, 3) world points of the bar at ``time`` (0: rest, 1: bent), by hand."""
    _, points = _bar()
    angle = np.radians(BEND_DEG * float(np.clip(time, 0.0, 1.0)))
    c, s = np.cos(angle), np.sin(angle)
    top = points[:, 1] > 0.5
    rel = points[top] - [0.0, 0.5, 0.0]
    points = points.copy()
    points[top] = np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], 1) + [0, 0.5, 0]
    return points + SKEL_OFFSET


def _scene(b: StageBuilder) -> None:
    b.mesh("Floor", plane(2.0), material=b.material("Floor", diffuse_color=(0.6, 0.6, 0.6)))
    b.dome(intensity=1.0)
    b.camera(eye=(0.5, 1.2, 3.0), target=(0.5, 0.5, 0.0))


def skinned_bar(path: str | os.PathLike, *, skel_root: bool = True) -> Path:
    """The skinned stage (module docs); ``skel_root=False`` puts the bar under a plain Xform (refused)."""
    b = StageBuilder(path)
    b.stage.SetStartTimeCode(0)
    b.stage.SetEndTimeCode(1)
    _scene(b)
    root = (UsdSkel.Root if skel_root else UsdGeom.Xform).Define(b.stage, CHAR)
    skel = UsdSkel.Skeleton.Define(b.stage, f"{CHAR}/Skel")
    UsdGeom.Xformable(skel).AddTranslateOp().Set(Gf.Vec3d(*SKEL_OFFSET))
    joints = ["root", "root/tip"]
    skel.CreateJointsAttr(joints)
    tip = Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 0.5, 0))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1), tip]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1), tip]))
    anim = UsdSkel.Animation.Define(b.stage, f"{CHAR}/Anim")
    anim.CreateJointsAttr(joints)
    anim.CreateTranslationsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(0, 0.5, 0)]))
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * 2))
    rotations = anim.CreateRotationsAttr()
    for time in (0.0, 1.0):
        half = np.radians(BEND_DEG * time) / 2
        rotations.Set(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0), Gf.Quatf(float(np.cos(half)), 0, 0,
                                                                     float(np.sin(half)))]), time)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    data, points = _bar()
    bar = b.mesh("Bar", data, parent=str(root.GetPath()), translate=(5.0, 0.0, 0.0))
    mesh = UsdGeom.Mesh(b.stage.GetPrimAtPath(bar))
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([int(y > 0.5) for y in points[:, 1]]))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * len(points)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
    return b.save()


def plain_bar(path: str | os.PathLike, time: float = 1.0) -> Path:
    """The same scene with a plain mesh authored at :func:`posed_points` ``(time)``."""
    b = StageBuilder(path)
    _scene(b)
    data, _ = _bar()
    bar = b.mesh("Bar", data, parent=b.xform("Char"))
    UsdGeom.Mesh(b.stage.GetPrimAtPath(bar)).GetPointsAttr().Set(
        Vt.Vec3fArray.FromNumpy(posed_points(time).astype(np.float32)))
    return b.save()
