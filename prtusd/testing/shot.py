"""A shot that references one baked asset twice: the measurement of object-space transfer.

:func:`groove_asset` writes an asset file: ``/Groove`` (defaultPrim, kind
``component``) holding ``/Groove/Geom/Groove``, a one-sided V-shaped groove
standing on y = 0 and opening toward +z. Its two walls (unequal widths and
heights) shade each other, so its transfer is concave and self-occluded, and
a 90° turn about Y gives another shape (it then opens toward +x).

Every face normal is horizontal (none looks up or down) and within
:data:`WALL_TILT_DEG` of +z, so a copy's rays (half-space rule, :mod:`prtusd.geometry.reach`)
reach only what lies in front of it: the shot's copies
(:data:`COPY_A` turned 90° about Y and moved, :data:`COPY_B` moved) stand
where neither copy's rays reach the other. So the shot of the *baked* asset
is fresh without a re-bake, and a stage-scope bake of the same set gives
each copy the very textures the asset bake gave it (same prim-frame rays,
same RNG key): the mutual-occlusion residual is exactly zero.
:data:`NEAR_A` is a place in reach of copy A and of nothing else,
:data:`FAR_AWAY` one in reach of no copy.

:func:`shot` writes the shot (``/Shot``, kind ``assembly``): both copies
referencing one asset file's defaultPrim, the non-symmetric dome of
:func:`write_dome` (a bright soft blob off every axis) and a camera framing
both copies' open sides. :func:`add_box` writes a layer over a shot adding
one box mesh (the neighbour of the freshness cases). Y-up, metres.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
from pxr import Sdf, UsdGeom

from prtusd.testing.meshes import MeshData, box, sky_image, write_latlong_exr
from prtusd.testing.stages import StageBuilder

#: Root prim (defaultPrim, kind ``component``) of the asset file, and its mesh.
ASSET_ROOT = "/Groove"
ASSET_MESH = "/Groove/Geom/Groove"

#: Angle of each wall's normal from +z (degrees).
WALL_TILT_DEG = 25.0

#: The shot's root and its copies: (name, translate, rotateY degrees).
SHOT_ROOT = "/Shot"
COPY_A = ("CopyA", (3.0, 0.0, -3.0), 90.0)
COPY_B = ("CopyB", (0.0, 0.0, 0.0), 0.0)
#: Copy A moved in front of copy B (B's rays reach it; A's do not reach B): the residual a copy within
#: reach would have, for the benchmark.
NEAR_COPY_A = ("CopyA", (2.2, 0.0, -0.4), 90.0)

#: Where :func:`add_box` puts the neighbour: in front of copy A only, and far from every copy's rays.
NEAR_A = (3.7, 0.4, -3.6)
FAR_AWAY = (-40.0, -150.0, -60.0)

#: Direction of the dome's blob (light frame, +Y up): off every axis.
BLOB_DIR = (0.75, 0.45, 0.5)


def copy_paths(name: str) -> tuple[str, str]:
    """(copy prim, its mesh) in the shot."""
    return f"{SHOT_ROOT}/{name}", f"{SHOT_ROOT}/{name}{ASSET_MESH[len(ASSET_ROOT):]}"


def groove(tilt_deg: float = WALL_TILT_DEG, *, left: float = 0.9, right: float = 0.55,
           left_height: float = 1.5, right_height: float = 1.1, rows: int = 4) -> MeshData:
    """The V groove: walls from the valley line (x = z = 0) out to x = −``left`` and x = +``right``.

    Each wall is ``rows`` × ``rows`` quads, counter-clockwise seen from the
    open (+z) side; the left wall's normal is ``(sin a, 0, cos a)``, the
    right's ``(−sin a, 0, cos a)``. Faceted (no normals authored).
    """
    t = np.tan(np.radians(tilt_deg))
    pts, faces = [], []
    for sign, width, height in ((-1.0, left, left_height), (1.0, right, right_height)):
        base = len(pts)
        for i in range(rows + 1):                       # along the wall, valley line first
            for j in range(rows + 1):                   # up
                x = sign * width * i / rows
                pts.append((x, height * j / rows, abs(x) * t))
        for i in range(rows):
            for j in range(rows):
                a, b = base + i * (rows + 1) + j, base + (i + 1) * (rows + 1) + j
                quad = [a, b, b + 1, a + 1]              # CCW from +z on the right wall
                faces.append(quad[::-1] if sign < 0 else quad)
    counts = np.full(len(faces), 4)
    return MeshData(np.asarray(pts, float), counts, np.asarray(faces).ravel())


def write_dome(path: str | os.PathLike, *, height: int = 64, width: int = 128) -> Path:
    """The non-symmetric latlong: a dim sky and ground plus a soft bright blob toward :data:`BLOB_DIR`."""
    image = sky_image(height, width, sun_dir=BLOB_DIR, sun_radiance=15.0, sun_angle_deg=14.0,
                      zenith=(0.2, 0.3, 0.6), horizon=(0.5, 0.5, 0.55), ground=(0.12, 0.1, 0.08))
    return write_latlong_exr(path, image)


def groove_asset(path: str | os.PathLike, *, color: Sequence[float] = (0.7, 0.6, 0.5),
                 tilt_deg: float = WALL_TILT_DEG) -> Path:
    """The asset file alone: ``/Groove`` (kind ``component``), its material and the :func:`groove` mesh
    (walls ``tilt_deg`` off +z); no light."""
    b = StageBuilder(path, root=ASSET_ROOT, kind="component")
    material = b.material("Grey", diffuse_color=color, roughness=0.8)
    geom = b.xform("Geom")
    b.mesh("Groove", groove(tilt_deg), parent=geom, material=material)
    return b.save()


def shot(path: str | os.PathLike, *, asset: str | os.PathLike, dome: str | os.PathLike,
         copies: Sequence[tuple] = (COPY_A, COPY_B)) -> Path:
    """The shot: ``copies`` (:data:`COPY_A`, :data:`COPY_B`) referencing ``asset``'s defaultPrim, the dome,
    a camera."""
    b = StageBuilder(path, root=SHOT_ROOT, kind="assembly", looks=False)
    for name, translate, turn in copies:
        b.xform(name, translate=translate, rotate_xyz=(0.0, turn, 0.0) if turn else None,
                references=[(asset, None)])
    b.dome(intensity=1.0, texture=dome)
    b.camera(eye=(4.6, 2.2, 1.6), target=(1.5, 0.6, -1.5), focal_length=22.0)
    return b.save()


def deactivate(path: str | os.PathLike, base: str | os.PathLike, prim: str) -> Path:
    """A layer at ``path`` sublayering ``base`` with ``prim`` deactivated (``base`` is never written)."""
    path = Path(path).absolute()
    layer = Sdf.Layer.CreateNew(str(path))
    _copy_root(layer, base)
    Sdf.CreatePrimInLayer(layer, prim).active = False
    if not layer.Save():
        raise OSError(f"cannot write {path}")
    return path


def _copy_root(layer: Sdf.Layer, base: str | os.PathLike) -> None:
    """Sublayer ``base`` (relative) and copy the root metadata a sublayer's stage does not pass on."""
    base = Path(base).absolute()
    folder = Path(layer.realPath).parent
    layer.subLayerPaths.append("./" + os.path.relpath(base, folder).replace(os.sep, "/"))
    src = Sdf.Layer.FindOrOpen(str(base))
    layer.defaultPrim = src.defaultPrim
    layer.customLayerData = dict(src.customLayerData)
    for key in (UsdGeom.Tokens.upAxis, UsdGeom.Tokens.metersPerUnit):
        layer.pseudoRoot.SetInfo(key, src.pseudoRoot.GetInfo(key))


def add_box(path: str | os.PathLike, shot_file: str | os.PathLike, *, translate: Sequence[float],
            name: str = "Neighbour", half: float = 0.25) -> Path:
    """A layer at ``path`` sublayering ``shot_file`` that adds the box ``/Shot/<name>`` at ``translate``.

    The shot's layers are never written; re-writing ``path`` with another
    ``translate`` moves the box.
    """
    path = Path(path).absolute()
    layer = Sdf.Layer.CreateNew(str(path)) if not path.exists() else Sdf.Layer.FindOrOpen(str(path))
    layer.Clear()
    _copy_root(layer, shot_file)
    Sdf.CreatePrimInLayer(layer, SHOT_ROOT).specifier = Sdf.SpecifierOver
    data = box(half)
    spec = Sdf.CreatePrimInLayer(layer, f"{SHOT_ROOT}/{name}")
    spec.specifier, spec.typeName = Sdf.SpecifierDef, "Mesh"
    values = {"points": (Sdf.ValueTypeNames.Point3fArray, [tuple(map(float, p)) for p in data.points]),
              "faceVertexCounts": (Sdf.ValueTypeNames.IntArray, [int(c) for c in data.face_vertex_counts]),
              "faceVertexIndices": (Sdf.ValueTypeNames.IntArray, [int(i) for i in data.face_vertex_indices]),
              "subdivisionScheme": (Sdf.ValueTypeNames.Token, "none"),
              "xformOp:translate": (Sdf.ValueTypeNames.Double3, tuple(map(float, translate))),
              "xformOpOrder": (Sdf.ValueTypeNames.TokenArray, ["xformOp:translate"])}
    for attr, (kind, value) in values.items():
        Sdf.AttributeSpec(spec, attr, kind).default = value
    if not layer.Save():
        raise OSError(f"cannot write {path}")
    return path


# --------------------------------------------------------------------------
# the measurement

#: The stage-scope bakes of the twin shot (the shot on the *unbaked* asset): name -> (stage, extra args).
#: ``seed0``/``seed1`` bake both copies; ``solo_<copy>`` bakes that copy with the other deactivated.
STAGE_BAKES = {"seed0": ("twin", ["--seed", "0"]), "seed1": ("twin", ["--seed", "1"]),
               "solo_CopyA": ("twin_solo_CopyA", ["--seed", "0"]),
               "solo_CopyB": ("twin_solo_CopyB", ["--seed", "0"])}


def write_inputs(root: str | os.PathLike, copies: Sequence[tuple] = (COPY_A, COPY_B)) -> dict[str, Path]:
    """The inputs under ``root``: the dome, the asset file, the twin shot and its solo layers.

    Returns name -> path (``dome``, ``asset``, ``twin``, ``twin_solo_CopyA``,
    ``twin_solo_CopyB``); the shot of the baked asset is :func:`write_shot`'s,
    once ``asset_baked.usda`` exists.
    """
    root = Path(root).absolute()
    out = {"dome": write_dome(root / "env" / "blob.exr"), "asset": groove_asset(root / "asset.usda")}
    out["twin"] = shot(root / "twin.usda", asset=out["asset"], dome=out["dome"], copies=copies)
    for (name, _, _), (other, _, _) in (copies, copies[::-1]):
        out[f"twin_solo_{name}"] = deactivate(root / f"twin_solo_{name}.usda", out["twin"], copy_paths(other)[0])
    return out


def write_shot(root: str | os.PathLike, copies: Sequence[tuple] = (COPY_A, COPY_B)) -> Path:
    """``root/shot.usda``: the shot referencing ``root/asset_baked.usda`` (the asset's own bake) twice."""
    root = Path(root).absolute()
    return shot(root / "shot.usda", asset=root / "asset_baked.usda", dome=root / "env" / "blob.exr",
                copies=copies)


def copy_mask(frame, ids: dict[str, int], name: str) -> np.ndarray:
    """(H, W) bool: the covered pixels whose primId is copy ``name``'s mesh."""
    return (frame.aovs["primId"][..., 0] == ids[copy_paths(name)[1]]) & (frame.color[..., 3] == 1)


def relative_rmse(a, b, mask: np.ndarray) -> float:
    """RMSE of frame ``a``'s colour against ``b``'s over ``mask``, relative to ``b``'s RMS."""
    ca, cb = a.color[mask][:, :3].astype(np.float64), b.color[mask][:, :3].astype(np.float64)
    return float(np.sqrt(np.mean((ca - cb) ** 2)) / np.sqrt(np.mean(cb ** 2)))


def copy_table(frames: dict, ids: dict[str, int]) -> list[dict]:
    """Per copy: relative RMSE of the reference-twice render (``frames["shot"]``) against the stage-scope
    bakes (``seed0``, ``seed1``), the seed-to-seed RMSE, the bound's ratio (``vs_seed0 / seeds``; the
    asset bake draws seed 0's rays, so ``vs_seed1`` is the comparison across seeds) and the mutual-occlusion
    residual (the copy's ``solo_`` bake against ``seed0``: what the other copy's occlusion changes).
    ``ids`` are the shot's primIds; every frame has the same pixels' coverage (the caller checks)."""
    rows = []
    for name, _, _ in (COPY_A, COPY_B):
        mask = copy_mask(frames["seed0"], ids, name)
        row = {"copy": name, "pixels": int(mask.sum()),
               "vs_seed0": relative_rmse(frames["shot"], frames["seed0"], mask),
               "vs_seed1": relative_rmse(frames["shot"], frames["seed1"], mask),
               "seeds": relative_rmse(frames["seed1"], frames["seed0"], mask),
               "residual": relative_rmse(frames[f"solo_{name}"], frames["seed0"], mask)}
        row["ratio"] = row["vs_seed0"] / row["seeds"] if row["seeds"] else float("inf")
        rows.append(row)
    return rows
