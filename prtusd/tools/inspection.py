"""What a stage holds and the state of its PRT data (``prtusd inspect``).

:func:`inspect_stage` reads a stage and returns a JSON-able document;
:func:`prtusd.tools.inspect_table.format_table` turns it into the aligned
plain-text table the CLI prints on a terminal. The state of every texture
is not decided here: it is the one freshness rule of
:mod:`prtusd.store.provenance` (:class:`~prtusd.store.provenance.StageInputs`,
:func:`~prtusd.store.provenance.transfer_freshness`,
:func:`~prtusd.store.provenance.interreflection_freshness`), which
:mod:`prtusd.tools.check`, the bake's plan and the renderer call too, so they
can never disagree. Headers come from
:func:`prtusd.store.textures.read_texture_header`, UV primvars from
:func:`prtusd.usd.primvars.read_uv_primvar`.

Conventions
-----------
- **States.** Per mesh ``state`` and ``reason`` are its T0's, one of
  :data:`prtusd.store.provenance.STATES` (``fresh``, ``stale``, ``missing``,
  or ``unbaked`` for a renderable mesh without a transfer record; a prim
  whose record is incomplete is ``stale`` with the reading error as its
  reason). ``counts`` counts the meshes per state.
- **Time.** Without ``time`` every record is judged at its own bake time
  (its settings' ``time``); with ``time`` every texture is judged at that
  time code (a mesh that moved since the bake is then stale there).
- **T1** (``prt:interreflection:file``) has its own state
  (:data:`prtusd.store.provenance.T1_STATES`) and reason in
  ``prt.interreflection``, judged at the same time code as T0 and counted
  apart (``interreflectionCounts``); the reasons name what changed where
  the bake record beside the texture (``bake.json``,
  :data:`prtusd.store.record.RECORD_NAME`) tells.
- **Modes.** A prim in ``"analytic"`` mode (``prt:transfer:mode``, see
  :mod:`prtusd.usd.schema`) has no texture: it is never ``missing``; its state
  is ``fresh`` or ``stale`` by the same input hash as a texture (the hash
  covers its occluders), its ``prt.transfer`` is None and its bytes are 0.
  ``modeCounts`` counts the baked prims per mode.
- **Bytes.** ``textureBytes`` is the in-memory size Σ width·height·
  channels·bytes per channel (2 for half, 4 for float; the paper's
  measure, :func:`prtusd.store.textures.texture_bytes`); ``fileBytes`` the size
  on disk. Both are given per texture, per mesh (T0 + T1) and in total;
  ``transferBytes`` and ``interreflectionBytes`` split ``textureBytes`` into
  T0 and T1, per mesh and in total. Textures are sized from their EXR header
  only (OpenImageIO ``ImageInput.spec``): no pixels are read.
- **Decisions** (``prt:bake:decisions``): ``prt.decisions`` is the parsed
  object (``{}`` when none was recorded; None with ``prt.decisionsError``
  when it is not a JSON object);
  :func:`prtusd.tools.inspect_table.decision_lines` turns it into one
  line per decision, value, figures and reason
  (``bands 4 (error 0.61 % ≤ 1 %, max 5): ...``), which the table prints
  under the meshes.
- **Document keys** are camelCase; paths are prim paths or absolute file
  paths, ``asset`` fields hold asset paths as authored. ``format`` names the
  document's version (:data:`DOC_FORMAT`).
- **De-instanced prims** (``openedInstances``): the instances a layer
  opened, i.e. prims whose strongest ``instanceable`` opinion is false over
  a weaker true, with the layers and the reason
  (:func:`prtusd.usd.overlay.de_instanced`).
- The module never prints; scene warnings go to ``report`` and into the
  document's ``warnings``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pxr import Usd, UsdLux

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter
from prtusd.render.shadow import sun_path_of
from prtusd.store.provenance import BAKE_TIME, STATES, T1_STATES, StageInputs, bake_time
from prtusd.store.textures import TextureHeader, read_texture_header
from prtusd.usd import assets, schema
from prtusd.usd.material import Material
from prtusd.usd.mesh import Mesh
from prtusd.usd.assetref import kept_in_stage
from prtusd.usd.overlay import de_instanced
from prtusd.usd.primvars import read_uv_primvar
from prtusd.usd.stage import Scene, open_stage

DOC_FORMAT = "prtusd.inspect/1"
"""Identifier of the document layout; bumped when keys change meaning."""


# --------------------------------------------------------------------------
# the document


def _texture_doc(asset: str, file: str, header: TextureHeader | None, error: str | None) -> dict[str, Any]:
    doc: dict[str, Any] = {"asset": asset, "file": file, "exists": bool(file) and assets.exists(file)}
    if header is not None:
        doc.update(width=header.width, height=header.height, channels=header.channels,
                   precision=header.precision, headerBands=header.bands, kind=header.kind,
                   basis=header.basis, textureBytes=header.texture_bytes, fileBytes=header.file_bytes)
    else:
        doc.update(width=None, height=None, channels=None, precision=None, headerBands=None,
                   kind=None, basis=None, textureBytes=0,
                   fileBytes=(assets.size(file) or 0) if doc["exists"] else 0)
    if error:
        doc["error"] = error
    return doc


def _header_or_error(file: str) -> tuple[TextureHeader | None, str | None]:
    if not file:
        return None, "no texture authored"
    try:
        return read_texture_header(file), None
    except PrtError as exc:
        return None, str(exc)


def material_summary(material: Material) -> dict[str, Any]:
    """The parts of a material the renderer shades with, JSON-able."""
    tex = material.diffuse_texture
    return {"path": material.path, "source": material.source,
            "diffuseColor": [round(float(c), 6) for c in material.diffuse_color],
            "diffuseTexture": tex.file if tex is not None else None,
            "roughness": float(material.roughness), "metallic": float(material.metallic),
            "textures": {name: t.file for name, t in sorted(material.textures.items())},
            "colorPrimvar": material.color_primvar,
            "emissiveColor": [round(float(c), 6) for c in material.emissive_color],
            "opacity": float(material.opacity), "opacityThreshold": float(material.opacity_threshold)}


def _prt_doc(inputs: StageInputs, prim, record: schema.TransferRecord, time: float | None) -> dict[str, Any]:
    at = BAKE_TIME if time is None else time        # not given: each record at its own bake time
    fresh = inputs.transfer(str(prim.GetPath()), record, at)
    state, reason = fresh.state, fresh.reason
    t0 = None
    if not record.analytic:
        header, error = _header_or_error(record.file)
        t0 = _texture_doc(record.file_asset, record.file, header, error if state == "missing" else None)
    try:
        settings = record.settings_dict
    except ValueError:
        settings = None
    decisions_error = None
    try:
        decisions = record.decisions_dict
    except ValueError as exc:
        decisions, decisions_error = None, f"{schema.BAKE_DECISIONS} is not a JSON object: {exc}"
    doc: dict[str, Any] = {
        "state": state, "reason": reason, "mode": record.mode, "bands": record.bands,
        "coefficients": record.coefficients,
        "precision": record.precision, "uvPrimvar": record.uv_primvar, "samples": record.samples,
        "seed": record.seed, "inputHash": record.input_hash, "bakeTime": bake_time(record),
        "settings": settings, "version": record.version, "decisions": decisions,
        "transfer": t0, "interreflection": None}
    if decisions_error:
        doc["decisionsError"] = decisions_error
    if record.interreflection_asset:
        h1, e1 = _header_or_error(record.interreflection_file)
        t1 = inputs.interreflection(str(prim.GetPath()), record, at)
        t1_state, t1_reason = t1.state, t1.reason
        t1 = _texture_doc(record.interreflection_asset, record.interreflection_file, h1,
                          e1 if t1_state == "missing" else None)
        t1.update(state=t1_state, reason=t1_reason, inputHash=record.interreflection_input_hash)
        doc["interreflection"] = t1
    if record.back_asset:                       # a two-sided mesh's back-face T0 (fresh with T0)
        hb, eb = _header_or_error(record.back_file)
        doc["back"] = _texture_doc(record.back_asset, record.back_file, hb, eb if state == "missing" else None)
    return doc


def _uv_doc(prim, record: schema.TransferRecord | None, time: float | None) -> dict[str, Any]:
    uv = schema.read_uv(prim)
    name = record.uv_primvar if record is not None else (uv.primvar if uv is not None else None)
    if name is None:
        return {"primvar": None, "present": False, "lengthOk": None, "resolution": 0, "padding": 0}
    at = time if time is not None or record is None else bake_time(record)
    doc = read_uv_primvar(prim, name, at).to_dict()
    doc["resolution"] = uv.resolution if uv is not None else 0
    doc["padding"] = uv.padding if uv is not None else 0
    return doc


def _mesh_doc(inputs: StageInputs, prim, mesh: Mesh | None, scene: Scene, time: float | None) -> dict[str, Any]:
    record, broken = None, None
    try:
        record = schema.read_transfer(prim) if prim else None
    except PrtError as exc:  # prt:transfer:file without bands, UV primvar, samples or seed
        broken = str(exc)
    used = sorted(set(int(i) for i in mesh.face_material)) if mesh is not None else []
    doc: dict[str, Any] = {
        "path": str(prim.GetPath()) if prim else mesh.path,
        "renderable": mesh is not None,
        "triangles": mesh.triangle_count if mesh is not None else 0,
        "faces": len(mesh.face_vertex_counts) if mesh is not None else 0,
        "corners": len(mesh.face_vertex_indices) if mesh is not None else 0,
        "materials": [material_summary(scene.materials[i]) for i in used],
        "uv": _uv_doc(prim, record, time),
        "prt": None, "state": "unbaked", "reason": None, "transferBytes": 0, "interreflectionBytes": 0,
        "textureBytes": 0, "fileBytes": 0}
    if broken is not None:
        doc.update(state="stale", reason=broken)
    if record is not None:
        prt = _prt_doc(inputs, prim, record, time)
        doc.update(prt=prt, state=prt["state"], reason=prt["reason"])
        for key, tex in (("transferBytes", prt["transfer"]), ("interreflectionBytes", prt["interreflection"]),
                         ("transferBytes", prt.get("back"))):
            if tex is not None:
                doc[key] += tex["textureBytes"]
                doc["textureBytes"] += tex["textureBytes"]
                doc["fileBytes"] += tex["fileBytes"]
    return doc


def _dome_doc(scene: Scene) -> dict[str, Any]:
    d = scene.dome
    return {"path": d.path, "texture": d.texture_file, "scale": [float(s) for s in d.scale],
            "default": bool(d.is_default), "poleAxis": d.pole_axis,
            "resolution": [int(d.image.shape[1]), int(d.image.shape[0])] if d.image is not None else None}


def _other_lights(stage, scene: Scene) -> list[dict[str, Any]]:
    """Every light but the background dome; ``supported`` when the scene's light set holds it; a read
    DistantLight's ``sunPath``: how ``render --sun auto`` takes its direct term (``sharp`` or ``prt``); an area
    light's ``closePrims``: the prims too close to it for the per-prim approximation (docs/lights.md)."""
    read = {light.path: light for light in scene.lights.lights}
    out = []
    for prim in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        if prim.HasAPI(UsdLux.LightAPI) and str(prim.GetPath()) != scene.dome.path:
            light = read.get(str(prim.GetPath()))
            out.append({"path": str(prim.GetPath()), "type": str(prim.GetTypeName()), "supported": light is not None,
                        **({"sunPath": sun_path_of(light)} if getattr(light, "kind", None) == "distant" else {}),
                        **({"closePrims": [{"prim": p, "ratio": float(r)} for p, r in light.close_prims]}
                           if getattr(light, "kind", None) == "area" else {})})
    return out


def _baked_prims(stage) -> list:
    return [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
            if schema.has_transfer(p)]


def inspect_stage(stage_path: str | os.PathLike, time: float | None = None,
                  report: Reporter | None = None) -> dict[str, Any]:
    """Describe a stage and the state of its PRT data.

    Parameters
    ----------
    stage_path : path
        A USD stage (typically a bake's overlay layer).
    time : float or None
        Time code to read the scene at and to judge textures at; None reads
        the default time and judges every texture at its own bake time.
    report : Reporter or None
        Receives the scene reader's warnings.

    Returns
    -------
    dict
        JSON-able: ``format``, ``stage``, ``time``, ``upAxis``,
        ``metersPerUnit``, ``meshes`` (one entry per renderable mesh and per
        prim with a transfer record, sorted by path: ``path``,
        ``renderable``, ``triangles``, ``faces``, ``corners``, ``materials``,
        ``uv``, ``prt`` (with ``mode`` and ``decisions``), ``state``,
        ``reason``, ``transferBytes``, ``interreflectionBytes``,
        ``textureBytes``, ``fileBytes``), ``dome``, ``otherLights``,
        ``cameras``, ``transferBytes``, ``interreflectionBytes``,
        ``textureBytes``, ``fileBytes``, ``counts`` (per state of
        :data:`STATES`), ``modeCounts`` (baked prims per mode of
        :data:`prtusd.usd.schema.MODES`), ``interreflectionCounts`` (T1
        textures per state of :data:`T1_STATES`), ``openedInstances``
        (``path``, ``layer``, ``instancedIn``, ``reason`` per de-instanced
        prim), ``keptInstances`` (``path``, ``reason`` per instance a
        stage-scope bake kept, :func:`prtusd.usd.assetref.kept_in_stage`) and ``warnings``.

    Raises
    ------
    PrtError
        The stage is missing or unparsable, or the scene cannot be read
        (see :func:`prtusd.usd.stage.read_scene`).
    """
    stage = open_stage(stage_path)
    inputs = StageInputs(stage, report)
    scene = inputs.scene(time)
    by_path = {m.path: m for m in scene.meshes if m.source is None}
    for m in scene.meshes:         # a PointInstancer's instances: one row, their prototype mesh's
        if m.source is not None:
            by_path.setdefault(m.source, m)
    paths = sorted(set(by_path) | {str(p.GetPath()) for p in _baked_prims(stage)})
    meshes = [_mesh_doc(inputs, stage.GetPrimAtPath(p), by_path.get(p), scene, time) for p in paths]
    counts = {s: sum(1 for m in meshes if m["state"] == s) for s in STATES}
    t1s = [m["prt"]["interreflection"] for m in meshes if m["prt"] and m["prt"]["interreflection"]]
    t1_counts = {s: sum(1 for t in t1s if t["state"] == s) for s in T1_STATES}
    primary = scene.primary_camera
    return {
        "format": DOC_FORMAT,
        "stage": str(Path(stage_path).absolute()),
        "time": time,
        "upAxis": scene.up_axis,
        "metersPerUnit": scene.meters_per_unit,
        "meshes": meshes,
        "dome": _dome_doc(scene),
        "otherLights": _other_lights(stage, scene),
        "cameras": [{"path": c.path, "projection": c.projection, "focalLength": c.focal_length,
                     "primary": c.path == primary} for c in scene.cameras],
        "transferBytes": sum(m["transferBytes"] for m in meshes),
        "interreflectionBytes": sum(m["interreflectionBytes"] for m in meshes),
        "textureBytes": sum(m["textureBytes"] for m in meshes),
        "fileBytes": sum(m["fileBytes"] for m in meshes),
        "counts": counts,
        "modeCounts": {mode: sum(1 for m in meshes if m["prt"] and m["prt"]["mode"] == mode)
                       for mode in schema.MODES},
        "interreflectionCounts": t1_counts,
        "openedInstances": de_instanced(stage),
        "keptInstances": kept_in_stage(stage),
        "warnings": list(scene.warnings),
    }
