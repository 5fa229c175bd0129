"""A scatter: copies of a small rock asset over a floor, as a PointInstancer or as references.

:func:`rock_asset` writes the asset file (``/Rock``, kind ``component``: a
squat box with a knob on top, so that it shades itself and rotations show).
:func:`scatter_set` writes the set: ``/World/Floor`` and either a
PointInstancer ``/World/Scatter`` whose one prototype
``/World/Scatter/Prototypes/Rock`` references the asset, or the same copies
as ``/World/Copies/Rock_<i>`` references to the asset, each placed by the
float64 rotation the instancer's float quaternion rounds (the two sets'
points agree to 1e-7; USD turns a quaternion into a matrix unnormalized,
so the instancer's half ``orientations`` would scale each copy by up to
1e-4, and its ``orientationsf`` is authored where USD has it). :func:`scatter_matrices` gives the placements (a jittered grid,
turned about +Y, seeded).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Gf, Kind, Usd, UsdGeom, Vt

from prtusd.testing.meshes import box, plane, rigid, rot_y, uv_sphere
from prtusd.testing.stages import StageBuilder

ROCK = "/Rock"
SCATTER = "/World/Scatter"
PROTOTYPE = f"{SCATTER}/Prototypes/Rock"


def rock_asset(path: str | os.PathLike, *, size: float = 0.1) -> Path:
    """The rock asset: ``/Rock`` (component) with ``/Rock/Geom/Body`` (a box on y = 0) and
    ``/Rock/Geom/Knob`` (a small sphere on its top, off-centre). Returns ``path``."""
    b = StageBuilder(path, root=ROCK, kind="component", looks=False)
    geom = b.xform("Geom")
    b.mesh("Body", box((size, 0.8 * size, size)), parent=geom, translate=(0.0, 0.8 * size, 0.0))
    b.mesh("Knob", uv_sphere(0.4 * size, segments=8, rings=4), parent=geom,
           translate=(0.5 * size, 1.75 * size, 0.3 * size))
    return b.save()


def scatter_placements(count: int, *, spread: float = 1.5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(positions (N, 3) on y = 0, turns (N,) about +Y in degrees) of ``count`` copies on a jittered grid of
    half-size ``spread``."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(count)))
    cell = 2 * spread / side
    ij = np.array([(i, j) for i in range(side) for j in range(side)][:count], float)
    xz = -spread + (ij + 0.5 + rng.uniform(-0.25, 0.25, ij.shape)) * cell
    positions = np.stack([xz[:, 0], np.zeros(count), xz[:, 1]], 1)
    return positions, rng.uniform(0.0, 360.0, count)


def scatter_set(path: str | os.PathLike, *, asset: str | os.PathLike, count: int = 50, spread: float = 1.5,
                as_references: bool = False, invisible_ids=(), floor: bool = True, seed: int = 0,
                camera=((0.0, 2.2, 3.2), (0.0, 0.0, 0.0))) -> Path:
    """The set (module docs): a PointInstancer of ``count`` copies, or (``as_references``) the same copies as
    references to the asset; ``invisible_ids`` authored on the instancer (left out of the references)."""
    b = StageBuilder(path, kind="assembly")
    if floor:
        b.mesh("Floor", plane(spread + 0.5), material=b.material("Floor", diffuse_color=(0.6, 0.6, 0.6)))
    positions, turns = scatter_placements(count, spread=spread, seed=seed)
    half = np.radians(turns) / 2
    orientations = np.stack([np.cos(half), np.zeros(count), np.sin(half), np.zeros(count)], 1)
    inst = UsdGeom.PointInstancer.Define(b.stage, SCATTER)
    proto = b.xform("Rock", parent=f"{SCATTER}/Prototypes", references=[(asset, None)])
    inst.CreatePrototypesRel().SetTargets([proto])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0] * count))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in positions]))
    if hasattr(inst, "CreateOrientationsfAttr"):    # float quaternions: |q| = 1 to 1e-7 (half: 1e-4, a scale)
        inst.CreateOrientationsfAttr(Vt.QuatfArray([Gf.Quatf(float(q[0]), Gf.Vec3f(*map(float, q[1:])))
                                                    for q in orientations]))
    else:
        inst.CreateOrientationsAttr(Vt.QuathArray([Gf.Quath(float(q[0]), Gf.Vec3h(*map(float, q[1:])))
                                                   for q in orientations]))
    if invisible_ids:
        inst.CreateInvisibleIdsAttr(Vt.Int64Array([int(i) for i in invisible_ids]))
    if as_references:
        b.stage.RemovePrim(SCATTER)
        copies = b.xform("Copies")
        for point in sorted(set(range(count)) - {int(i) for i in invisible_ids}):
            matrix = rigid(rot_y(turns[point]), positions[point])
            b.xform(f"Rock_{int(point)}", parent=copies, transform=matrix, references=[(asset, None)])
            Usd.ModelAPI(b.stage.GetPrimAtPath(f"{copies}/Rock_{int(point)}")).SetKind(Kind.Tokens.component)
    b.dome(intensity=1.0)
    b.camera(eye=camera[0], target=camera[1])
    return b.save()
