"""PointInstancers: every instance of every prototype mesh as a world-space mesh of its own.

:func:`read_instancer` reads one ``UsdGeomPointInstancer`` at a time code
into :class:`~prtusd.usd.mesh.RawMesh` es, one per (instance, prototype
mesh), that :func:`prtusd.usd.stage.read_scene` finishes like any mesh:

- Per-instance matrices come from USD
  (``ComputeInstanceTransformsAtTime``: ``positions``, ``orientations``,
  ``scales``, the prototype root's own transform), with the mask of
  ``invisibleIds`` and ``inactiveIds`` applied (``ComputeMaskAtTime``), and
  ``protoIndices`` masked in step, since the masked matrices drop the
  masked instances.
- Those matrices are in instancer space and include the prototype root's
  transform, so an instance's mesh is placed at
  ``instancer local-to-world · instance matrix · (prototype root → mesh)``,
  the last factor the mesh's transform relative to its prototype root (the
  cache's world transform of a prototype under the instancer would count
  the instancer twice).
- Each instance mesh is named :func:`instance_path`
  (``<instancer>/__prtInstance<i>/<prototype root name>/<path inside it>``,
  ``i`` the point's index; no prim is there) and carries ``source``, the
  prototype mesh's prim path: the prim whose transfer record every instance
  shares. Prototypes are baked once each, in their own frame
  (:mod:`prtusd.bake.assetscope`), whatever ``--scope`` says.

Occlusion: the instances are flattened into the ray-tracing scene, since
Embree (embreex) offers no instancing there. :func:`occluding_scene` is the
scene the bake traces and freshness judges with: all meshes, or, when the
instances hold more than :data:`OCCLUSION_TRIANGLE_CAP` triangles, the
scene without them (and a warning says so).

A uniform instance scale keeps the prototype's self-occlusion exact (it is
scale-free); a non-uniform one does not, and a warning says so.

Not read: nested instancers (a PointInstancer inside a prototype), UsdSkel
posing in a prototype (its meshes are read at rest, with a warning), per-instance
primvars (warned),
``velocities`` (instances are read at the time code itself), and gprims
other than meshes in a prototype (warned about, as on the stage).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from pxr import Usd, UsdGeom

from prtusd.shmath.vec import unit
from prtusd.usd.mesh import Mesh, RawMesh, finish_mesh, read_raw_mesh
from prtusd.usd.skel import is_skinned
from prtusd.usd.xform import normal_matrix, to_matrix

#: Above this many instanced triangles the instances are left out of occlusion (with a warning).
OCCLUSION_TRIANGLE_CAP = 5_000_000

#: The name of an instance's stand-in prim (:func:`instance_path`), ``<prefix><index>``.
INSTANCE_PREFIX = "__prtInstance"


def instance_path(instancer: str, index: int, rel: str) -> str:
    """The path of instance ``index``'s mesh ``rel`` (relative to its prototype root's parent, e.g.
    ``Rock/Geom``) of ``instancer``: ``<instancer>/__prtInstance<index>/<rel>``."""
    return f"{instancer}/{INSTANCE_PREFIX}{int(index)}/{rel}"


def prototype_roots(prim: Usd.Prim) -> list[Usd.Prim]:
    """The prototypes of a PointInstancer ``prim``, in ``prototypes`` order (targets that name no prim are
    kept as invalid prims, so ``protoIndices`` still index the list)."""
    targets = UsdGeom.PointInstancer(prim).GetPrototypesRel().GetForwardedTargets()
    return [prim.GetStage().GetPrimAtPath(t) for t in targets]


def instancers(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every PointInstancer of ``stage`` (through instance proxies), nested ones left out."""
    found = []
    it = iter(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    for prim in it:
        if prim.IsA(UsdGeom.PointInstancer):
            found.append(prim)
            it.PruneChildren()
    return found


def _prototype_meshes(root: Usd.Prim, tc, xcache, warn) -> list[tuple[RawMesh, str]]:
    """(the mesh read in its prototype root's space, its path relative to the root's parent) per mesh."""
    root_to_world = np.linalg.inv(to_matrix(xcache.GetLocalToWorldTransform(root)))
    out = []
    if root.IsAbstract():
        warn(f"prototype {root.GetPath()} is a class or under one, which is not instanced (as in Hydra); its "
             "instances are empty. Put prototypes under an over or an invisible scope instead.")
        return out
    # prototypes under an ``over`` (not defined) are instanced, as Hydra does
    it = iter(Usd.PrimRange(root, Usd.TraverseInstanceProxies(Usd.PrimIsActive & Usd.PrimIsLoaded
                                                              & ~Usd.PrimIsAbstract)))
    for prim in it:
        if prim.IsA(UsdGeom.PointInstancer):
            warn(f"UsdGeomPointInstancer {prim.GetPath()} inside a prototype (nested instancing) is not "
                 "supported yet; ignored.")
            it.PruneChildren()
        elif prim.IsA(UsdGeom.Mesh):
            if is_skinned(prim):
                warn(f"skinned mesh {prim.GetPath()} (in a prototype) is read at rest: UsdSkel posing is not "
                     "applied to PointInstancer prototypes yet.")
            rel = root_to_world @ to_matrix(xcache.GetLocalToWorldTransform(prim))
            raw = read_raw_mesh(prim, tc, xcache, warn, local_to_world=rel, visibility_root=root)
            if raw is not None:
                out.append((raw, str(prim.GetPath().MakeRelativePath(root.GetPath().GetParentPath()))))
        elif prim.IsA(UsdGeom.Gprim):
            warn(f"UsdGeom{prim.GetTypeName()} {prim.GetPath()} (in a prototype) is not a mesh and is not "
                 "supported yet; ignored.")
    return out


def instance_matrices(prim: Usd.Prim, tc) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(point indices, prototype indices, (N, 4, 4) column-vector matrices in instancer space) of the
    instances the mask keeps."""
    inst = UsdGeom.PointInstancer(prim)
    time = tc if not tc.IsDefault() else Usd.TimeCode.Default()
    proto = inst.GetProtoIndicesAttr().Get(time)
    proto = np.asarray(proto if proto is not None else [], dtype=np.int64)
    mask = np.asarray(inst.ComputeMaskAtTime(time) or [True] * len(proto), dtype=bool)
    if len(mask) != len(proto):
        mask = np.ones(len(proto), bool)
    roots = prototype_roots(prim)
    # one protoIndex out of range fails USD's whole computation with the prototype roots' transforms:
    # then they are left out there and multiplied in here, for the instances whose index is in range
    valid = (proto >= 0) & (proto < len(roots))
    own = bool(valid.all()) or len(proto) == 0
    xforms = inst.ComputeInstanceTransformsAtTime(
        time, time, UsdGeom.PointInstancer.IncludeProtoXform if own else UsdGeom.PointInstancer.ExcludeProtoXform)
    if xforms is None or len(proto) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4, 4))
    matrices = np.array(xforms, dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
    kept = np.flatnonzero(mask)
    if len(matrices) != len(kept):      # USD could not compute them (mismatched arrays): no instance
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4, 4))
    if not own:
        for n, i in enumerate(proto[kept]):
            if 0 <= i < len(roots) and roots[i] and roots[i].IsA(UsdGeom.Xformable):
                matrices[n] = matrices[n] @ to_matrix(UsdGeom.Xformable(roots[i]).GetLocalTransformation(time))
    return kept, proto[kept], matrices


def read_instancer(prim: Usd.Prim, tc, xcache, warn) -> list[RawMesh]:
    """Every instance of ``prim``'s prototype meshes as a world-space :class:`RawMesh` (module docs)."""
    if UsdGeom.Imageable(prim).ComputeVisibility(tc) == UsdGeom.Tokens.invisible:
        return []
    path = str(prim.GetPath())
    roots = prototype_roots(prim)
    protos = [_prototype_meshes(root, tc, xcache, warn) if root else [] for root in roots]
    for target, root in zip(UsdGeom.PointInstancer(prim).GetPrototypesRel().GetForwardedTargets(), roots):
        if not root:
            warn(f"UsdGeomPointInstancer {path}: prototype target {target} names no prim; its instances are "
                 "ignored.")
    per_instance = [pv.GetName() for pv in UsdGeom.PrimvarsAPI(prim).GetAuthoredPrimvars()
                    if pv.GetInterpolation() in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying)]
    if per_instance:
        warn(f"UsdGeomPointInstancer {path}: {', '.join(per_instance)} (per instance) not read yet; every instance "
             "shades as its prototype.")
    points, indices, matrices = instance_matrices(prim, tc)
    bad = indices[(indices < 0) | (indices >= len(roots))]
    if len(bad):
        warn(f"UsdGeomPointInstancer {path} has protoIndices out of range (index {int(bad[0])}, "
             f"{len(roots)} prototypes); those instances are ignored.")
    scales = UsdGeom.PointInstancer(prim).GetScalesAttr().Get(tc)
    if scales is not None and len(scales) and np.ptp(np.asarray(scales, np.float64), axis=1).max() > 1e-6:
        warn(f"UsdGeomPointInstancer {path} scales instances non-uniformly: each prototype is baked once, at its "
             "own shape, so those instances' self-occlusion is approximate (a uniform scale keeps it exact).")
    to_world = to_matrix(xcache.GetLocalToWorldTransform(prim))
    out = []
    for point, proto, matrix in zip(points, indices, matrices):
        if proto < 0 or proto >= len(roots):
            continue
        place = to_world @ matrix
        for raw, rel in protos[proto]:
            m = place @ raw.local_to_world
            lin = m[:3, :3]
            left = raw.flip != (np.linalg.det(raw.linear) < 0)
            out.append(replace(raw, path=instance_path(path, point, rel),
                               points=raw.points @ place[:3, :3].T + place[:3, 3], linear=lin, local_to_world=m,
                               flip=bool(left != (np.linalg.det(lin) < 0)), source=raw.path, template=raw,
                               place=place))
    return out


def finish_instance(raw: RawMesh, finished: dict, area_tol: float, materials, tc, warn) -> Mesh | None:
    """The :class:`Mesh` of an instance ``raw`` (:func:`read_instancer`): its template finished once per
    read (``finished``, by template; :func:`prtusd.usd.mesh.finish_mesh` in the prototype root's space),
    then placed: points and frame by the placement, normals by its inverse-transpose (exact for computed
    normals, whose area vectors transform so, and for authored ones), winding flipped under a mirror."""
    key = id(raw.template)
    if key not in finished:
        finished[key] = finish_mesh(raw.template, area_tol, materials, tc, warn)
    base = finished[key]
    if base is None:
        return None
    lin = raw.place[:3, :3]
    det = np.linalg.det(lin)
    # normal_matrix is |det| times the inverse-transpose: the same directions (its cross products cost more)
    inv_t = np.linalg.inv(lin).T if det != 0 else normal_matrix(lin)
    normals = unit(base.normals64 @ inv_t.T, base.normals64)
    return replace(base, path=raw.path, points=raw.points, local_to_world=raw.local_to_world, source=raw.source,
                   triangles=base.triangles if det >= 0 else base.triangles[:, [0, 2, 1]],
                   normals=normals.astype(np.float32), normals64=normals, primvars=dict(base.primvars))


def instanced_triangles(meshes) -> int:
    """Triangles of the instance meshes (``source`` set) among ``meshes``."""
    return sum(m.triangle_count for m in meshes if m.source is not None)


def occluding_scene(scene, warn=None):
    """``scene`` as the bake traces it and freshness judges it (module docs): unchanged, or without its
    instance meshes when they hold more than :data:`OCCLUSION_TRIANGLE_CAP` triangles; ``warn`` is told the
    instanced triangle count either way."""
    count = instanced_triangles(scene.meshes)
    if count <= OCCLUSION_TRIANGLE_CAP:
        if count and warn is not None:
            warn(f"PointInstancer instances: {count:,} triangles flattened into the ray-tracing scene "
                 f"(occluders only, cap {OCCLUSION_TRIANGLE_CAP:,}; each prototype is baked once, alone).")
        return scene
    if warn is not None:
        warn(f"the PointInstancers' {count:,} instanced triangles exceed the occlusion cap of "
             f"{OCCLUSION_TRIANGLE_CAP:,}; the instances are left out of occlusion (nothing they would "
             "shadow is shadowed by them).")
    return replace(scene, meshes=[m for m in scene.meshes if m.source is None])



def meshes_by_path(scene) -> dict:
    """``{path: mesh}`` of a scene; a PointInstancer prototype mesh's path (``Mesh.source``) answers with its
    first instance, which carries the prototype's primvars (the UVs its record is judged with)."""
    found = {m.path: m for m in scene.meshes}
    for m in scene.meshes:
        if m.source is not None:
            found.setdefault(m.source, m)
    return found
