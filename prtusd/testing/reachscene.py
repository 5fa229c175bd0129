"""A small scene whose prims reach some of each other and not others: for incremental-bake and freshness tests.

Y up (:func:`write_reach_scene`):

- ``/World/Floor``  a 2-triangle plane at y = 0 facing +y (half-size 2);
- ``/World/Sphere`` above it at y = 1 (a closed mesh: it reaches every box);
- ``/World/Basement`` a box entirely below the floor (y ∈ [−1.3, −0.7]);
- ``/World/Wall``   a plane at x = 2.5 facing +x, with nothing beyond it.

So the floor's rays reach the sphere and the wall but not the basement; the
wall's rays reach nothing; the closed meshes reach everything
(:data:`REACH`). Moving the basement sideways (or the sphere up) keeps the
scene's box, so the ray offset ε and every unaffected hash stay put.

``anchor=True`` adds ``/World/Anchor``, a small plane at y = −5 facing −y:
its rays reach nothing, only the closed meshes reach it, and it holds the
bottom of the scene's box, so the basement may also rise into the floor's
reach (``basement_y``) without moving ε.

:func:`grid_uvs` gives packed lightmap UVs without xatlas, authored on the
stage by ``write_reach_scene(uvs=...)`` so bakes do not run the packer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, UsdGeom, Vt

from prtusd.testing import meshes
from prtusd.testing.stages import StageBuilder
from prtusd.usd import schema

#: Every mesh of the scene (and the anchor of ``anchor=True``).
PRIMS = ("/World/Floor", "/World/Sphere", "/World/Basement", "/World/Wall")
ANCHOR = "/World/Anchor"
#: The far-away plane of ``far=True``.
FAR = "/World/Far"
#: What each mesh's rays can reach (module docs).
REACH = {"/World/Floor": {"/World/Sphere", "/World/Wall"},
         "/World/Sphere": {"/World/Floor", "/World/Basement", "/World/Wall"},
         "/World/Basement": {"/World/Floor", "/World/Sphere", "/World/Wall"},
         "/World/Wall": set()}


def write_reach_scene(path: Path, *, basement_x: float = -1.0, basement_y: float = -1.0, sphere_y: float = 1.0,
                      sphere_color=(0.8, 0.8, 0.8), intensity: float = 1.0, dome_rotate_y: float = 0.0,
                      anchor: bool = False, uvs: dict | None = None, world: np.ndarray | None = None,
                      far: bool = False, wall_scale=None, wall_turn: float = 0.0) -> Path:
    """The scene of the module docs; ``uvs`` (path → (uv, resolution, padding)) authors packed
    lightmap UVs on the stage itself, so bakes use them instead of running xatlas (entries for
    prims the scene does not have are skipped). ``world`` (4×4, column-vector) is a transform of
    ``/World``, everything under it moving together (the dome included); ``far`` adds :data:`FAR`,
    a small plane far to the side just below the floor's plane, which only the closed meshes
    reach; ``wall_scale`` scales the wall (about its own origin), ``wall_turn`` turns it about its
    normal (degrees)."""
    rz = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # +y -> +x
    b = StageBuilder(path)
    grey = b.material("Grey", diffuse_color=(0.6, 0.6, 0.6))
    ball = b.material("Ball", diffuse_color=sphere_color)
    b.mesh("Floor", meshes.plane(2.0), material=grey)
    b.mesh("Sphere", meshes.uv_sphere(0.4, segments=8, rings=4), material=ball, translate=(0.0, sphere_y, 0.0))
    b.mesh("Basement", meshes.box(0.3), material=grey, translate=(basement_x, basement_y, 0.0))
    b.mesh("Wall", meshes.plane(1.0).transformed(rz), material=grey, translate=(2.5, 1.0, 0.0), scale=wall_scale,
           rotate_xyz=(wall_turn, 0.0, 0.0) if wall_turn else None)
    if far:
        b.mesh("Far", meshes.plane(0.5), material=grey, translate=(-40.0, -0.5, 0.0))
    if world is not None:
        m = np.asarray(world, float).T                                    # column-vector → GfMatrix4d rows
        UsdGeom.Xformable(b.stage.GetPrimAtPath("/World")).AddTransformOp().Set(Gf.Matrix4d(m.tolist()))
    if anchor:
        down = np.diag([1.0, -1.0, -1.0])                                 # +y -> -y
        b.mesh("Anchor", meshes.plane(0.5).transformed(down), material=grey, translate=(0.0, -5.0, 0.0))
    b.dome(intensity=intensity, rotate_xyz=(0.0, dome_rotate_y, 0.0) if dome_rotate_y else None)
    for prim_path, (uv, resolution, padding) in (uvs or {}).items():
        prim = b.stage.GetPrimAtPath(prim_path)
        if not prim:
            continue
        pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar("lightmapUV", Sdf.ValueTypeNames.TexCoord2fArray,
                                                     UsdGeom.Tokens.faceVarying)
        pv.Set(Vt.Vec2fArray.FromNumpy(np.asarray(uv, np.float32)))
        schema.apply_uv(prim, uv_primvar="lightmapUV", resolution=resolution, padding=padding)
    return b.save()


def grid_uvs(mesh, resolution: int) -> np.ndarray:
    """(C, 2) UVs without xatlas: each face a regular polygon in its own cell of a square grid.

    Valid (no overlap, no degenerate triangle) but not padded as a real
    packing would be: tests that use it check the pipeline's bookkeeping, not
    texture quality. xatlas is left out because its TaskScheduler can
    deadlock when an Atlas is destroyed (a lost wake-up in its destructor),
    which would hang a test file now and then.
    """
    counts = np.asarray(mesh.face_vertex_counts)
    cells = int(np.ceil(np.sqrt(len(counts))))
    uv = np.zeros((int(counts.sum()), 2), np.float32)
    corner = 0
    for f, n in enumerate(counts):
        cx, cy = (f % cells + 0.5) / cells, (f // cells + 0.5) / cells
        angle = 2 * np.pi * np.arange(n) / n + np.pi / 4
        uv[corner:corner + n] = np.stack([cx + 0.35 / cells * np.cos(angle), cy + 0.35 / cells * np.sin(angle)], 1)
        corner += n
    return uv
