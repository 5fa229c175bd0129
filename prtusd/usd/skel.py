"""UsdSkel: a skinned mesh posed at the scene's time code, or refused with one line.

:class:`SkelPoser` (one per :func:`prtusd.usd.stage.read_scene`) answers,
for a mesh prim, None when it is not skinned (no ``skel:skeleton`` bound
through ``UsdSkelBindingAPI``, on it or inherited), else its posed points and
their transform: UsdSkel's linear blend skinning
(``UsdSkel.Cache``, ``SkeletonQuery.ComputeSkinningTransforms``,
``SkinningQuery.ComputeSkinnedPoints``, the geomBindTransform included)
gives points in **skeleton space**, so the mesh's own xformOps do not apply
and the transform is the Skeleton's local-to-world. Authored normals are
rest-pose normals: a posed mesh has its normals computed from the posed
points (:attr:`prtusd.usd.mesh.RawMesh.skinned`).

Refused (:class:`~prtusd.core.errors.PrtError`, one line naming the mesh),
never read at rest in silence: a skinned mesh under no ``SkelRoot``, one
with blend shapes (not applied here), one UsdSkel cannot pose (invalid
joint influences or skeleton). A skeleton whose animation varies over time
deforms its meshes: the warning says the bake holds the pose at one time
code and other frames read stale (their points differ, so their T0 input
hash does).
"""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdSkel, Vt

from prtusd.core.errors import PrtError
from prtusd.usd.xform import to_matrix


def _when(tc) -> str:
    return "the default time" if tc.IsDefault() else f"time {tc.GetValue():g}"


def is_skinned(prim: Usd.Prim) -> bool:
    """Whether a Skeleton is bound to ``prim`` (on it or inherited): its points are UsdSkel's to pose."""
    return bool(UsdSkel.BindingAPI(prim).GetInheritedSkeleton())


class SkelPoser:
    """Poses skinned meshes through one ``UsdSkel.Cache`` (module docs)."""

    def __init__(self) -> None:
        self.cache = UsdSkel.Cache()
        self._roots: set[str] = set()

    def pose(self, prim: Usd.Prim, tc, xcache, warn) -> tuple[np.ndarray, np.ndarray] | None:
        """(posed points (P, 3) float64 in skeleton space, the Skeleton's (4, 4) column-vector local-to-world),
        or None for a mesh no skeleton is bound to."""
        if not prim.HasAPI(UsdSkel.BindingAPI) and not UsdSkel.BindingAPI(prim).GetInheritedSkeleton():
            return None
        skeleton = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
        if not skeleton:
            return None
        path = prim.GetPath()
        root = UsdSkel.Root.Find(prim)
        if not root:
            raise PrtError(f"skinned mesh {path} (skeleton {skeleton.GetPath()}) is under no SkelRoot, so UsdSkel "
                           "cannot pose it; put it under a SkelRoot or remove its skel:skeleton binding.")
        if str(root.GetPath()) not in self._roots:
            self.cache.Populate(root, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
            self._roots.add(str(root.GetPath()))
        query = self.cache.GetSkinningQuery(prim)
        skel_query = self.cache.GetSkelQuery(skeleton)
        if not query or not skel_query:
            raise PrtError(f"skinned mesh {path} cannot be posed by UsdSkel (its joint influences or skeleton "
                           f"{skeleton.GetPath()} are invalid); fix the binding or remove it.")
        if query.HasBlendShapes():
            raise PrtError(f"skinned mesh {path} has blend shapes, which prtusd does not apply yet; it would be "
                           "read at rest.")
        points = prim.GetAttribute("points").Get(tc)
        if points is None or not query.HasJointInfluences():
            return None
        points = Vt.Vec3fArray(points)
        xforms = skel_query.ComputeSkinningTransforms(tc)
        if xforms is None or not query.ComputeSkinnedPoints(xforms, points, tc):
            raise PrtError(f"skinned mesh {path} could not be posed by UsdSkel at {_when(tc)} (skeleton "
                           f"{skeleton.GetPath()}); fix its joint influences or animation.")
        anim = skel_query.GetAnimQuery()
        if anim and anim.JointTransformsMightBeTimeVarying():
            warn(f"skinned mesh {path} deforms over time (UsdSkel animation of {skeleton.GetPath()}): it is read "
                 f"posed at {_when(tc)}, and a bake holds that pose only; other frames read stale.")
        return np.asarray(points, dtype=np.float64), to_matrix(xcache.GetLocalToWorldTransform(skeleton.GetPrim()))
