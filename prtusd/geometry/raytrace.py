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

embreex releases the GIL inside ``run``, so callers thread over batches.
"""

from __future__ import annotations

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from prtusd.usd.stage import Scene

#: Ray origin offset relative to the scene's diagonal.
RAY_OFFSET = 1.0e-5
#: Minimum offset in float32 ulps of the largest coordinate.
ULP_FACTOR = 64.0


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
        # Embree builds its BVH on the first query: do it here, once, before
        # threads share the scene.
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), query="OCCLUDED")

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
        extra = {} if distances is None else {"dists": np.ascontiguousarray(distances, np.float32)}
        hit = self._scene.run(np.ascontiguousarray(origins, np.float32),
                              np.ascontiguousarray(directions, np.float32), query="OCCLUDED", **extra)
        return np.asarray(hit) != -1

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
        """Closest hits: ``u, v`` (Embree barycentrics of corners 1 and 2),
        ``Ng`` (unnormalized geometric normal e1×e2), ``tfar``, ``primID``,
        ``geomID`` (−1 where the ray escapes)."""
        return self._scene.run(np.ascontiguousarray(origins, np.float32),
                               np.ascontiguousarray(directions, np.float32), output=1)
