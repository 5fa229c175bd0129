"""Meshes: a ``UsdGeomMesh`` read into a world-space :class:`Mesh` of corners, triangles and normals.

Reading is two steps, so that the zero-area tolerance can be relative to
the size of every renderable mesh: :func:`read_raw_mesh` reads and validates
the topology and the world-space points of a visible render-purpose mesh
(a :class:`RawMesh`; None for an invisible, guide or proxy mesh, and with a
warning for an empty one; a malformed mesh raises
:class:`~prtusd.core.errors.PrtError`), then :func:`finish_mesh`
fan-triangulates it over its corners, drops zero-area faces (below
:data:`ZERO_AREA_REL` · size²), computes or transforms the corner normals,
expands the 2-component float primvars to corners and binds the materials
(:class:`prtusd.usd.material.MaterialBindings`). :func:`expand_primvar`
(per element → per corner, any interpolation) and :func:`primvar_values`
are shared with :mod:`prtusd.usd.material`.

The conventions (corners, front-facing winding with ``leftHanded`` and
mirroring transforms accounted for, unit world-space corner normals from the
inverse-transpose, faceted or smooth computed normals, subdivision surfaces
read on their cage, instance proxies and their ``instance_roots``) are the
reading contract of :mod:`prtusd.usd.stage`; matrices are
:mod:`prtusd.usd.xform`'s column-vector ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pxr import UsdGeom

from prtusd.core.errors import PrtError
from prtusd.shmath.vec import unit
from prtusd.usd.xform import normal_matrix, to_matrix

#: Faces with area below ``ZERO_AREA_REL · size²`` are zero-area.
ZERO_AREA_REL = 1e-12

_UV_TYPES = {"texCoord2f[]", "float2[]", "texCoord2d[]", "double2[]", "texCoord2h[]", "half2[]"}


@dataclass
class Mesh:
    """One renderable mesh (or one placement of an instanced mesh)."""

    path: str                      # composed prim path (instance proxies included)
    points: np.ndarray             # (P, 3) float64 world-space points
    face_vertex_counts: np.ndarray  # (F,) int32
    face_vertex_indices: np.ndarray  # (C,) int32 point of each corner
    triangles: np.ndarray          # (T, 3) int32 corner indices, front-facing winding
    tri_face: np.ndarray           # (T,) int32 source face of each triangle
    normals: np.ndarray            # (C, 3) float32 unit world-space corner normals
    face_material: np.ndarray      # (F,) int32 index into Scene.materials
    primvars: dict[str, np.ndarray] = field(default_factory=dict)  # name → (C, d) per corner
    double_sided: bool = False
    subdivision_scheme: str = "catmullClark"
    local_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))  # column-vector
    instance_root: str | None = None  # nearest instanceable ancestor of an instance proxy
    skipped_faces: int = 0         # zero-area faces left out of ``triangles``
    #: every instance above an instance proxy, outermost first (nested instancing);
    #: an overlay must turn ``instanceable`` off on all of them to author on the mesh
    instance_roots: tuple[str, ...] = ()
    normals_source: str = "computed"  # authored | computed
    #: (C, 3) float64: ``normals`` before their float32 rounding, what the geometry hash reads (a rigid
    #: motion's 1e-16 rounding of them keeps the hash; float32's 6e-8 does not). None: hash ``normals``.
    #: Code that changes ``normals`` sets this too (or None).
    normals64: np.ndarray | None = None
    #: the prim whose transfer record this mesh shares: a PointInstancer prototype's mesh, for each of its
    #: instances (:mod:`prtusd.usd.instancer`; ``path`` then names no prim); None: ``path`` itself
    source: str | None = None

    @property
    def corner_points(self) -> np.ndarray:
        """(C, 3) float64 world position of every corner."""
        return self.points[self.face_vertex_indices]

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    def triangle_positions(self) -> np.ndarray:
        """(T, 3, 3) float64 world positions of each triangle's corners."""
        return self.corner_points[self.triangles]


# -- meshes ------------------------------------------------------------------


@dataclass
class RawMesh:
    prim: object
    path: str
    points: np.ndarray           # (P, 3) world
    counts: np.ndarray
    indices: np.ndarray
    linear: np.ndarray           # (3, 3) column-vector linear part of local_to_world
    local_to_world: np.ndarray
    flip: bool
    scheme: str
    double_sided: bool
    instance_roots: tuple[str, ...]
    source: str | None = None     # the prototype mesh of a PointInstancer instance (Mesh.source)
    skinned: bool = False         # posed by UsdSkel (prtusd.usd.skel): authored normals are at rest, not used
    #: a PointInstancer instance: its prototype mesh read in its root's space, and the (4, 4) placement of
    #: that space (prtusd.usd.instancer.finish_instance finishes the template once and places it)
    template: RawMesh | None = None
    place: np.ndarray | None = None
    #: the previous read's Mesh of a prim nothing time-varying touches (prtusd.usd.stage.read_scene's
    #: ``reuse``): kept as it was, only its material indices are taken again
    kept: Mesh | None = None


def kept_raw(prim, mesh: Mesh) -> RawMesh:
    """A :class:`RawMesh` standing for ``mesh``, the previous read of ``prim`` (``kept``)."""
    return RawMesh(prim=prim, path=mesh.path, points=mesh.points, counts=np.asarray(mesh.face_vertex_counts, np.int64),
                   indices=np.asarray(mesh.face_vertex_indices, np.int64), linear=mesh.local_to_world[:3, :3],
                   local_to_world=mesh.local_to_world, flip=False, scheme=mesh.subdivision_scheme,
                   double_sided=mesh.double_sided, instance_roots=mesh.instance_roots, kept=mesh)


def _instance_roots(prim) -> tuple[str, ...]:
    roots = []
    p = prim.GetParent()
    while p and not p.IsPseudoRoot():
        if p.IsInstance():
            roots.append(str(p.GetPath()))
        p = p.GetParent()
    return tuple(reversed(roots))


def _visible_up_to(prim, root, tc) -> bool:
    """Visibility from ``prim`` up to ``root`` alone (a PointInstancer prototype's, as Hydra reads it)."""
    while prim:
        if UsdGeom.Imageable(prim).GetVisibilityAttr().Get(tc) == UsdGeom.Tokens.invisible:
            return False
        if prim == root:
            return True
        prim = prim.GetParent()
    return True


def read_raw_mesh(prim, tc, xcache, warn, local_to_world: np.ndarray | None = None,
                  skel=None, visibility_root=None) -> RawMesh | None:
    """Topology, validation and world points of a visible render mesh, or None.

    ``local_to_world`` (column-vector) replaces the cache's transform: a PointInstancer prototype's mesh is
    read relative to its prototype root (:mod:`prtusd.usd.instancer`). ``skel``
    (:class:`prtusd.usd.skel.SkelPoser`) poses a skinned mesh: its points in skeleton space, placed by
    the Skeleton's local-to-world instead of the mesh's own transform. ``visibility_root``: visibility is
    read from the prim up to that prim only (a prototype root: what is above it does not hide instances)."""
    mesh = UsdGeom.Mesh(prim)
    if (mesh.ComputeVisibility(tc) == UsdGeom.Tokens.invisible if visibility_root is None
            else not _visible_up_to(prim, visibility_root, tc)):
        return None
    if mesh.ComputePurpose() not in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render):
        return None
    path = str(prim.GetPath())
    pts = mesh.GetPointsAttr().Get(tc)
    counts = mesh.GetFaceVertexCountsAttr().Get(tc)
    indices = mesh.GetFaceVertexIndicesAttr().Get(tc)
    if pts is None or len(pts) == 0 or counts is None or len(counts) == 0:
        warn(f"mesh {path} has no points or no faces; skipped.")
        return None
    posed = skel.pose(prim, tc, xcache, warn) if skel is not None else None
    if posed is not None:
        pts, local_to_world = posed
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices if indices is not None else [], dtype=np.int64)
    if not np.isfinite(pts).all():
        bad = int(np.flatnonzero(~np.isfinite(pts).all(1))[0])
        raise PrtError(f"mesh {path} has a NaN or infinite point (index {bad}).")
    if (counts < 3).any():
        f = int(np.flatnonzero(counts < 3)[0])
        raise PrtError(f"mesh {path} has a face with {int(counts[f])} vertices (face {f}); "
                       "every face needs at least 3.")
    if int(counts.sum()) != len(indices):
        raise PrtError(f"mesh {path} has faceVertexCounts summing to {int(counts.sum())} but "
                       f"{len(indices)} faceVertexIndices.")
    if len(indices) and (indices.min() < 0 or indices.max() >= len(pts)):
        bad = int(indices.max()) if indices.max() >= len(pts) else int(indices.min())
        raise PrtError(f"mesh {path} has faceVertexIndices out of range (index {bad}, "
                       f"{len(pts)} points).")
    m = to_matrix(xcache.GetLocalToWorldTransform(prim)) if local_to_world is None else local_to_world
    lin = m[:3, :3]
    world = pts @ lin.T + m[:3, 3]
    if not np.isfinite(world).all():
        raise PrtError(f"mesh {path} has a non-finite world transform.")
    left = mesh.GetOrientationAttr().Get(tc) == UsdGeom.Tokens.leftHanded
    flip = left != (np.linalg.det(lin) < 0)
    return RawMesh(
        prim=prim, path=path, points=world, counts=counts, indices=indices, linear=lin,
        local_to_world=m, flip=bool(flip),
        scheme=str(mesh.GetSubdivisionSchemeAttr().Get(tc)),
        double_sided=bool(mesh.GetDoubleSidedAttr().Get(tc)),
        instance_roots=_instance_roots(prim) if prim.IsInstanceProxy() else (), skinned=posed is not None)


def _fan(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan triangulation over corners: ((T, 3) corner indices, (T,) face)."""
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = counts - 2
    tri_face = np.repeat(np.arange(len(counts)), ntri)
    first = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    k = np.arange(int(ntri.sum())) - np.repeat(first, ntri)
    c0 = starts[tri_face]
    return np.stack([c0, c0 + k + 1, c0 + k + 2], 1), tri_face







def expand_primvar(values: np.ndarray, interp: str, raw: RawMesh, corner_face: np.ndarray,
            what: str, warn) -> np.ndarray | None:
    """Per-element primvar values → (C, d) per corner, or None (warned) on a size mismatch."""
    n_faces, n_corners, n_points = len(raw.counts), len(raw.indices), len(raw.points)
    need = {"constant": 1, "uniform": n_faces, "vertex": n_points, "varying": n_points,
            "faceVarying": n_corners}.get(interp)
    if need is None:
        warn(f"{what} of mesh {raw.path} has interpolation {interp!r}; ignored.")
        return None
    if len(values) < need or (interp != "constant" and len(values) != need):
        warn(f"{what} of mesh {raw.path} has {len(values)} values where {interp} "
             f"interpolation needs {need}; ignored.")
        return None
    if interp == "constant":
        return np.repeat(values[:1], n_corners, 0)
    if interp == "uniform":
        return values[corner_face]
    if interp in ("vertex", "varying"):
        return values[raw.indices]
    return values


def primvar_values(pv, tc) -> np.ndarray | None:
    vals = pv.ComputeFlattened(tc)
    if vals is None:
        return None
    return np.asarray(vals, dtype=np.float64)


def _authored_normals(raw: RawMesh, corner_face, tc, warn) -> np.ndarray | None:
    mesh = UsdGeom.Mesh(raw.prim)
    if raw.skinned:
        if mesh.GetNormalsAttr().HasAuthoredValue() or UsdGeom.PrimvarsAPI(raw.prim).HasPrimvar("normals"):
            warn(f"the authored normals of skinned mesh {raw.path} are the rest pose's; normals computed from "
                 "the posed points instead.")
        return None
    pv = UsdGeom.PrimvarsAPI(raw.prim).GetPrimvar("normals")
    if pv and pv.HasAuthoredValue():
        vals, interp, what = primvar_values(pv, tc), pv.GetInterpolation(), "primvars:normals"
    else:
        attr = mesh.GetNormalsAttr()
        if not attr.HasAuthoredValue():
            return None
        vals, interp, what = attr.Get(tc), mesh.GetNormalsInterpolation(), "normals"
        vals = None if vals is None else np.asarray(vals, dtype=np.float64)
    if vals is None or len(vals) == 0:
        return None
    vals = vals.reshape(-1, 3)
    if not np.isfinite(vals).all():
        warn(f"{what} of mesh {raw.path} has NaN or infinite values; normals computed instead.")
        return None
    return expand_primvar(vals, str(interp), raw, corner_face, what, warn)


def finish_mesh(raw: RawMesh, area_tol: float, materials, tc, warn) -> Mesh | None:
    """The :class:`Mesh` of ``raw``: fan triangles, zero-area faces left out, normals, primvars, materials.

    ``materials`` is the stage's :class:`prtusd.usd.material.MaterialBindings` (its ``for_mesh``);
    None when no face is left.
    """
    tri, tri_face = _fan(raw.counts)
    if raw.flip:
        tri = tri[:, [0, 2, 1]]
    corner_pts = raw.points[raw.indices]
    p0, p1, p2 = (corner_pts[tri[:, i]] for i in range(3))
    cross = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    n_faces = len(raw.counts)
    face_area = np.bincount(tri_face, weights=area, minlength=n_faces)
    keep = (area >= area_tol) & (face_area[tri_face] >= area_tol)
    skipped = int((face_area < area_tol).sum())
    if skipped:
        if skipped == n_faces:
            warn(f"mesh {raw.path} has only zero-area faces; skipped.")
            return None
        warn(f"{skipped} zero-area face(s) of mesh {raw.path} skipped.")
    tri, tri_face, cross = tri[keep], tri_face[keep], cross[keep]
    corner_face = np.repeat(np.arange(n_faces), raw.counts)

    # face area vectors (sum of the fan's cross products = 2·area·n), world space
    face_vec = np.stack([np.bincount(tri_face, weights=cross[:, i], minlength=n_faces)
                         for i in range(3)], 1)
    up = np.zeros(3)
    up[1] = 1.0
    face_n = unit(face_vec, np.broadcast_to(up, face_vec.shape))
    corner_face_n = face_n[corner_face]

    normals = _authored_normals(raw, corner_face, tc, warn)
    source = "authored"
    if normals is not None:
        normals = unit(normals @ normal_matrix(raw.linear).T, corner_face_n)
    else:
        source = "computed"
        if raw.scheme == "none":
            normals = corner_face_n
        else:
            # smooth: each face's area vector added to each of its points
            corner_vec = face_vec[corner_face]
            point_n = np.stack([np.bincount(raw.indices, weights=corner_vec[:, a],
                                            minlength=len(raw.points)) for a in range(3)], 1)
            normals = unit(point_n[raw.indices], corner_face_n)
    if raw.scheme != "none":
        warn(f"mesh {raw.path} has subdivisionScheme {raw.scheme!r}; it is baked on the cage "
             "(not refined) with smooth normals.")

    primvars = {}
    for pv in UsdGeom.PrimvarsAPI(raw.prim).GetPrimvarsWithValues():
        if str(pv.GetTypeName()) not in _UV_TYPES:
            continue
        name = str(pv.GetPrimvarName())
        vals = primvar_values(pv, tc)
        if vals is None:
            continue
        exp = expand_primvar(vals.reshape(-1, 2), str(pv.GetInterpolation()), raw, corner_face,
                      f"primvars:{name}", warn)
        if exp is not None:
            primvars[name] = exp.astype(np.float32)

    face_material = materials.for_mesh(raw, corner_face)
    primvars.update(materials.color_primvars(raw, corner_face, face_material))
    return Mesh(
        path=raw.path, points=raw.points,
        face_vertex_counts=raw.counts.astype(np.int32),
        face_vertex_indices=raw.indices.astype(np.int32),
        triangles=tri.astype(np.int32), tri_face=tri_face.astype(np.int32),
        normals=normals.astype(np.float32), face_material=face_material,
        primvars=primvars, double_sided=raw.double_sided, subdivision_scheme=raw.scheme,
        local_to_world=raw.local_to_world,
        instance_root=raw.instance_roots[-1] if raw.instance_roots else None,
        instance_roots=raw.instance_roots, skipped_faces=skipped, normals_source=source,
        normals64=np.asarray(normals, np.float64), source=raw.source)
