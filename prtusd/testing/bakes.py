"""Hand bakes: what ``prtusd bake`` writes, without tracing a ray, for the inspect/check/render tests.

:func:`hand_bake` writes an overlay with a faceVarying UV primvar, an SH
texture of random texels per mesh and ``PrtTransferAPI`` with the input hash
computed by the bake's own functions (:mod:`prtusd.store.provenance`), so
``prtusd inspect``, ``prtusd check`` and the renderer's staleness and analytic
paths are testable without the bake running. :func:`edit_layer` and
:func:`move_sphere` then break such a stage one thing at a time (an attribute
edited, the occluder moved so the floor goes stale); :data:`DECISIONS` is a
complete ``prt:bake:decisions`` document to author with ``decisions=``.

Used by ``tests/test_inspect.py``, ``tests/test_check.py`` and
``tests/test_render_analytic.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pxr import Gf, Usd, UsdGeom

from prtusd.bake.settings import BakeSettings
from prtusd.store import provenance, textures
from prtusd.store.record import texture_folder, texture_name
from prtusd.usd import schema
from prtusd.usd.overlay import author_transfer, author_uv_primvar, create_overlay
from prtusd.usd.stage import open_stage, read_scene

UV_PRIMVAR = "prtUV"
RES = 8          # texels per side of the hand-baked textures
BANDS = 2        # k = 4 coefficients

#: A ``prt:bake:decisions`` document with every decision the bake records (values made up, consistent).
DECISIONS = {
    "bands": {"value": 2, "max": 5, "error": 0.0061, "target": 0.01, "light": {"path": "/World/DomeLight"},
              "reason": "smallest B whose truncation error is under the target"},
    "resolution": {"value": RES, "density": 93.1, "area": 100.0, "reason": "area times texel density"},
    "mode": {"value": "texture", "reason": "the sphere occludes it"},
    "samples": {"value": 6.5, "cap": 8, "tolerance": 0.005, "saved": 0.19, "reason": "standard error met"},
    "precision": {"value": "half", "reason": "every value fits half"},
    "interreflection": {"value": False, "reason": "changes the result by 0.1 %, under 1 %"},
}


def corner_uvs(mesh) -> np.ndarray:
    """(C, 2) float32 UVs in [0, 1], one per corner (any values do: nothing rasterizes them)."""
    c = len(mesh.face_vertex_indices)
    t = np.linspace(0.0, 1.0, c, dtype=np.float64)
    return np.stack([t, 1.0 - t], 1).astype(np.float32)


def hand_bake(source: Path, out: Path, *, only: list[str] | None = None, bands: int = BANDS,
              resolution: int = RES, precision: str = "half", time: float | None = None,
              analytic: tuple[str, ...] = (), decisions: dict[str, dict] | None = None) -> dict[str, Path]:
    """Write OUT as ``prtusd bake`` would, with random texels; returns prim path → texture file.

    Prims in ``analytic`` get ``prt:transfer:mode = "analytic"`` and no
    texture (and no entry in the result); ``decisions`` maps prim path →
    its ``prt:bake:decisions``.
    """
    scene = read_scene(open_stage(source), time=time)
    hashed = BakeSettings(resolution=resolution, samples=8, bands=bands, precision=precision,
                               time=time).hashed()
    overlay = create_overlay(source, out)
    folder = texture_folder(Path(out))
    folder.mkdir(parents=True, exist_ok=True)
    scene_hash = provenance.OcclusionIndex(scene)
    rng = np.random.default_rng(7)
    written = {}
    for mesh in scene.meshes:
        if only is not None and mesh.path not in only:
            continue
        uv = corner_uvs(mesh)
        author_uv_primvar(overlay, mesh.path, UV_PRIMVAR, uv, resolution=resolution, padding=2)
        input_hash = provenance.transfer_input_hash(scene_hash, mesh, uv, hashed)
        chosen = (decisions or {}).get(mesh.path, "")
        if mesh.path in analytic:
            author_transfer(overlay, mesh.path, schema.TransferRecord(
                file="", bands=bands, uv_primvar=UV_PRIMVAR, samples=8, seed=0, input_hash=input_hash,
                precision=precision, settings=json.dumps(hashed, sort_keys=True), mode="analytic",
                decisions=chosen))
            continue
        tex = folder / texture_name(mesh.path, "transfer")
        data = rng.normal(size=(resolution, resolution, bands * bands)).astype(np.float32)
        textures.write_sh_texture(tex, data, bands=bands, precision=precision)
        record = schema.TransferRecord(
            file=str(tex), bands=bands, uv_primvar=UV_PRIMVAR, samples=8, seed=0,
            input_hash=input_hash, precision=precision, settings=json.dumps(hashed, sort_keys=True),
            decisions=chosen)
        author_transfer(overlay, mesh.path, record)
        written[mesh.path] = tex
    overlay.save()
    return written


def edit_layer(path: Path, edit) -> None:
    """Open the layer at ``path`` as a stage, let ``edit(stage)`` author on it, save."""
    stage = Usd.Stage.Open(str(path))
    edit(stage)
    stage.GetRootLayer().Save()


def move_sphere(source: Path, dy: float = 0.25) -> None:
    """Move ``/World/Sphere`` of the stage at ``source`` up by ``dy`` (its first xformOp, a translate)."""
    def edit(stage):
        op = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Sphere")).GetOrderedXformOps()[0]
        op.Set(op.Get() + Gf.Vec3d(0.0, dy, 0.0))
    edit_layer(source, edit)
