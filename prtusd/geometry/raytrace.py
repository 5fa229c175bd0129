"""Embree ray queries over every mesh of a scene (embreex).

One :class:`Tracer` holds all meshes in one Embree scene, so every mesh
occludes every other; geometry id ``g`` is ``scene.meshes[g]``. Embree works
in float32 world coordinates.

Ray offsets (docs/conventions.md, "units"): a ray leaves its surface point from
``p + ε·n_g`` where ``n_g`` is the geometric normal on the side of the
shading normal, and ``ε = max(RAY_OFFSET · scene size, ULP_FACTOR · ulp(max
|coordinate|))``. The first term scales with the scene (no absolute
constant); the second keeps the offset above float32 rounding of large
coordinates, where an intersection's position error is a few ulps of the
coordinate's magnitude. That is the scene's default; the bake passes each
prim its own ε (``offset(..., epsilon=)``: the first term relative to the
prim and its reach set, :meth:`prtusd.store.provenance.OcclusionIndex.ray_offset`).

Cutouts (a material with ``opacityThreshold > 0``, :attr:`prtusd.usd.material.Material.cutout`):
their triangles also go into a second Embree scene of their own, and the
occlusion scene holds only the others. embreex has no filter functions, so a
ray reaches through cut geometry by a closest-hit loop: hit, read the opacity
(:meth:`prtusd.usd.mattable.MaterialTable.values`) at the hit's ``st``, and
where it is below the threshold continue from ε past the hit (at most
:data:`CUT_LAYERS` layers). :meth:`Tracer.occluded` asks the opaque scene
first and loops only the rays it lets through; :meth:`Tracer.intersect`
loops on the full scene where the closest hit is cut. So the bake's T0 and
T1 and the reference see the same cut geometry; a scene without cutouts
traces exactly as before. Cost: one closest-hit query per cut layer a ray
crosses, on top of the occlusion query (docs/materials.md measures it).

embreex releases the GIL inside ``run``, so callers thread over batches.
"""

from __future__ import annotations

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from prtusd.usd.mattable import material_table
from prtusd.usd.stage import Scene

#: Ray origin offset relative to the scene's diagonal.
RAY_OFFSET = 1.0e-5
#: Minimum offset in float32 ulps of the largest coordinate.
ULP_FACTOR = 64.0
#: Most cut layers a ray passes through before it counts as blocked.
CUT_LAYERS = 32


def ray_epsilon(scene: Scene) -> float:
    """The ray origin offset ε of a scene (module docs), without building a BVH.

    Part of every T0 input hash (:mod:`prtusd.bake`): a texture is only as
    reproducible as its rays' origins.
    """
    max_coord = 0.0
    for mesh in scene.meshes:
        if mesh.triangle_count:
            max_coord = max(max_coord, float(np.abs(mesh.triangle_positions().astype(np.float32)).max()))
    return max(RAY_OFFSET * scene.size(), ULP_FACTOR * float(np.spacing(np.float32(max_coord))))


class Tracer:
    """Occlusion and closest-hit queries against all meshes of a scene.

    Parameters
    ----------
    scene : Scene
        Its meshes' triangles (world space) become one Embree scene.
    """

    def __init__(self, scene: Scene) -> None:
        self._scene = rtcs.EmbreeScene()
        self._meshes = []
        self.triangle_counts = []
        for mesh in scene.meshes:
            tris = mesh.triangle_positions().astype(np.float32)
            self._meshes.append(TriangleMesh(self._scene, tris))
            self.triangle_counts.append(len(tris))
        self.epsilon = ray_epsilon(scene)
        self.cut = _CutGeometry.of(scene)
        self._opaque = self._scene
        if self.cut is not None:
            self._opaque, self._opaque_empty = self.cut.opaque_scene(scene)
        # Embree builds its BVH on the first query: do it here, once, before
        # threads share the scene.
        for sc in {id(self._scene): self._scene, id(self._opaque): self._opaque}.values():
            sc.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), query="OCCLUDED")

    def offset(self, points: np.ndarray, geo_normals: np.ndarray, normals: np.ndarray, *,
               epsilon: float | None = None) -> np.ndarray:
        """Ray origins (t, 3) float32 lifted off the surface by ε (``epsilon``, default the scene's).

        ``geo_normals`` are flipped to the side of ``normals`` (the shading
        normals the rays are distributed about).
        """
        ng = np.asarray(geo_normals, dtype=np.float64)
        side = np.sign(np.einsum("ij,ij->i", ng, np.asarray(normals, dtype=np.float64)))
        side[side == 0] = 1.0
        eps = self.epsilon if epsilon is None else float(epsilon)
        return (np.asarray(points, dtype=np.float64) + (eps * side)[:, None] * ng).astype(np.float32)

    def occluded(self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray | None = None) -> np.ndarray:
        """(n,) bool: does the ray hit anything (closer than ``distances``, in units of the direction, if given)?

        origins, directions : (n, 3) float32 (directions need not be unit).
        """
        origins = np.ascontiguousarray(origins, np.float32)
        directions = np.ascontiguousarray(directions, np.float32)
        extra = {} if distances is None else {"dists": np.ascontiguousarray(distances, np.float32)}
        if self.cut is None:
            return np.asarray(self._scene.run(origins, directions, query="OCCLUDED", **extra)) != -1
        hit = np.zeros(len(directions), bool) if self._opaque_empty else \
            np.asarray(self._opaque.run(origins, directions, query="OCCLUDED", **extra)) != -1
        rest = np.flatnonzero(~hit)
        if rest.size:
            hit[rest] = self.cut.blocked(origins[rest], directions[rest], self.epsilon,
                                         None if distances is None else np.asarray(distances, np.float64)[rest])
        return hit

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
        """Closest hits: ``u, v`` (Embree barycentrics of corners 1 and 2),
        ``Ng`` (unnormalized geometric normal e1×e2), ``tfar``, ``primID``,
        ``geomID`` (−1 where the ray escapes)."""
        origins = np.ascontiguousarray(origins, np.float32)
        directions = np.ascontiguousarray(directions, np.float32)
        hits = self._scene.run(origins, directions, output=1)
        if self.cut is None:
            return hits
        hits = {k: np.array(v) for k, v in hits.items()}
        offset = np.zeros(len(directions), np.float64)
        org = origins.astype(np.float64)
        step = _parameter_step(directions, self.epsilon)
        for _ in range(CUT_LAYERS):
            live = np.flatnonzero(hits["geomID"] >= 0)
            passes = self.cut.passes_full(hits["geomID"][live], hits["primID"][live], hits["u"][live],
                                          hits["v"][live])
            live = live[passes]
            if not live.size:
                break
            advance = hits["tfar"][live].astype(np.float64) + step[live]
            offset[live] += advance
            org[live] += directions[live] * advance[:, None]
            again = self._scene.run(org[live].astype(np.float32), directions[live], output=1)
            for k in hits:
                hits[k][live] = again[k]
        else:
            live = np.flatnonzero(hits["geomID"] >= 0)
            live = live[self.cut.passes_full(hits["geomID"][live], hits["primID"][live], hits["u"][live],
                                             hits["v"][live])]
            hits["geomID"][live] = -1
        found = hits["geomID"] >= 0
        hits["tfar"] = np.where(found, hits["tfar"] + offset, hits["tfar"]).astype(np.float32)
        return hits


def _parameter_step(directions: np.ndarray, epsilon: float) -> np.ndarray:
    """(n,) ε past a hit in each ray's parameter (units of its direction's length; not a normalisation)."""
    length = np.sqrt(np.einsum("ij,ij->i", directions.astype(np.float64), directions.astype(np.float64)))
    return epsilon * np.reciprocal(np.where(length > 0.0, length, 1.0))


class _CutGeometry:
    """The cut triangles of a scene: their own Embree scene, materials and ``st`` (module docs)."""

    def __init__(self, scene: Scene, table, cut_mats: set) -> None:
        self.table = table
        self.is_cut, st, mats, tris = [], [], [], []
        materials = scene.materials or []
        for mesh in scene.meshes:
            tri_mat = np.asarray(mesh.face_material, np.int64)[mesh.tri_face]
            cut = np.isin(tri_mat, list(cut_mats))
            self.is_cut.append(cut)
            tri_st = np.zeros((len(tri_mat), 3, 2))
            for mi in np.unique(tri_mat[cut]):
                sel = cut & (tri_mat == mi)
                prim = mesh.primvars.get(materials[int(mi)].st_primvar, mesh.primvars.get("st"))
                if prim is not None and prim.ndim == 2 and prim.shape[1] >= 2:
                    tri_st[sel] = np.asarray(prim, np.float64)[mesh.triangles[sel], :2]
            st.append(tri_st)
            mats.append(tri_mat)
            tris.append(mesh.triangle_positions()[cut])
        self.full_st, self.full_mat = st, mats
        self.st = np.concatenate([a[c] for a, c in zip(st, self.is_cut)])
        self.mat = np.concatenate([a[c] for a, c in zip(mats, self.is_cut)])
        self.scene = rtcs.EmbreeScene()
        self._mesh = TriangleMesh(self.scene, np.concatenate(tris).astype(np.float32))
        self.scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), query="OCCLUDED")

    @classmethod
    def of(cls, scene: Scene) -> "_CutGeometry | None":
        materials = scene.materials or []
        cut_mats = {i for i, m in enumerate(materials) if getattr(m, "cutout", False)}
        if not cut_mats or not any(np.isin(np.asarray(m.face_material), list(cut_mats)).any()
                                   for m in scene.meshes if m.triangle_count):
            return None
        return cls(scene, material_table(materials), cut_mats)

    def opaque_scene(self, scene: Scene):
        """(Embree scene of the triangles that are not cut, whether it is empty)."""
        out, empty = rtcs.EmbreeScene(), True
        self._opaque_meshes = []
        for mesh, cut in zip(scene.meshes, self.is_cut):
            tris = mesh.triangle_positions()[~cut]
            if len(tris):
                self._opaque_meshes.append(TriangleMesh(out, tris.astype(np.float32)))
                empty = False
        return out, empty

    def _passes(self, mat, st_corners, u, v) -> np.ndarray:
        """Does a ray pass the hit (opacity below its material's threshold)?"""
        u = np.asarray(u, np.float64)[:, None]
        v = np.asarray(v, np.float64)[:, None]
        st = (1.0 - u - v) * st_corners[:, 0] + u * st_corners[:, 1] + v * st_corners[:, 2]
        return self.table.values(mat, st, "opacity") < self.table.threshold[mat]

    def passes_full(self, geom, prim, u, v) -> np.ndarray:
        """:meth:`_passes` for hits in the full scene (mesh ``geom``, triangle ``prim``)."""
        out = np.zeros(len(geom), bool)
        for g in np.unique(geom):
            sel = geom == g
            tri = prim[sel]
            cut = self.is_cut[g][tri]
            if cut.any():
                idx = np.flatnonzero(sel)[cut]
                out[idx] = self._passes(self.full_mat[g][tri[cut]], self.full_st[g][tri[cut]], u[idx], v[idx])
        return out

    def blocked(self, origins, directions, epsilon: float, distances=None) -> np.ndarray:
        """(n,) bool: does an opaque texel of the cut geometry stop the ray (closer than ``distances``)?"""
        out = np.zeros(len(directions), bool)
        left = None if distances is None else np.array(distances, np.float64)
        org = origins.astype(np.float64)
        step = _parameter_step(directions, epsilon)
        active = np.arange(len(directions))
        for _ in range(CUT_LAYERS):
            if not active.size:
                return out
            extra = {} if left is None else {"dists": left[active].astype(np.float32)}
            hits = self.scene.run(org[active].astype(np.float32), directions[active], output=1, **extra)
            found = np.asarray(hits["geomID"]) >= 0
            active = active[found]
            prim = np.asarray(hits["primID"])[found]
            passes = self._passes(self.mat[prim], self.st[prim], np.asarray(hits["u"])[found],
                                  np.asarray(hits["v"])[found])
            out[active[~passes]] = True
            t = np.asarray(hits["tfar"], np.float64)[found][passes]
            active = active[passes]
            org[active] += directions[active] * (t + step[active])[:, None]
            if left is not None:
                left[active] -= t + step[active]
                active = active[left[active] > 0.0]
        out[active] = True
        return out
