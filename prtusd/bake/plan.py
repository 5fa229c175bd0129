"""The plan of a bake: what OUT already holds, what to (re-)bake and why, and the work tiles.

Every way of running a bake — local threads, a Dask cluster, farm shards and
their merge — first builds the same :class:`BakePlan` from the same inputs,
so they agree on every decision and every tile.

Conventions
-----------
Bake record
    ``OUT.textures/bake.json`` (:mod:`prtusd.store.record`,
    :data:`prtusd.store.record.RECORD_NAME`; :func:`new_record` and
    :func:`output_record` fill it), written with the layer
    and the textures (one ``OutputSet``, the layer last). Per baked prim it
    holds its geometry hash and world box, its UV hash (and for UVs the bake
    generated, the hash of xatlas's inputs), the ``PrtTransferAPI`` record
    as authored, and each texture file's size; per bake the hashed settings,
    the ray offset ε, the light and materials hashes (T1), and ``pending``
    when a sharded two-phase bake has merged T0 but not T1. JSON with sorted
    keys and no timings: the same bake gives the same bytes. An OUT without
    a readable record of this format is re-baked in full.
What re-bakes (T0)
    A selected prim's T0 is re-baked when forced, when OUT has no record of
    it, when its input hash (:func:`prtusd.store.provenance.transfer_input_hash`: own
    geometry and transform, UVs, settings, ε, and every mesh whose box its
    rays can reach, :mod:`prtusd.geometry.reach`) differs from the recorded one, or
    when its texture file is gone or changed size: the one freshness rule,
    :func:`prtusd.store.provenance.transfer_freshness`, judged with the
    settings and UVs this bake is asked for. A change to mesh A therefore
    re-bakes B only if A's old or new box is within B's reach.
What re-bakes (T1, ``bounces=1``)
    T1 of B reads the T0 of B and of every mesh B's rays can reach, the
    materials (all of them, conservatively) and the light's distribution;
    its hash (:func:`prtusd.store.provenance.interreflection_input_hash`) is
    over exactly those T0 hashes, and a kept T1 is judged by
    :func:`prtusd.store.provenance.interreflection_freshness`. A material or
    light edit changes T1 hashes only, so it re-bakes T1 and no T0.
Selection
    ``prims`` limits the bake to those paths; every other prim keeps its
    record and textures exactly as OUT holds them (stale or not), and T1 of
    a selected prim reads them as they are (their recorded T0 hash enters
    its T1 hash).
UVs
    Packed UVs the stage already has are used as they are; UVs a previous
    bake generated are reused when xatlas's inputs (points, topology,
    resolution) are unchanged — xatlas is deterministic, so they are the UVs
    it would produce — and generated afresh otherwise (:mod:`prtusd.bake.uvs`).
Per-prim resolution (``settings.resolution`` None)
    Each selected prim's texture size comes from its world-space area A,
    the UV coverage f of its charts and the texel density d (texels per
    scene unit; default: the density OUT's previous bake derived, else 1024
    across the scene's bounding-box diagonal; a prim whose geometry, UVs and
    settings are unchanged keeps its recorded size, :mod:`prtusd.bake.sizing`):
    ``R = nice(d·√(A/f))`` (:func:`prtusd.bake.choices.choose_resolutions`),
    with d scaled down until every selected prim fits ``budget_mb`` at the
    bytes per texel the bake may keep (trace bands², 2 or 4 bytes, ×4 with
    T1). f is measured on the UVs the prim has (stage, previous bake) or
    assumed (:data:`prtusd.bake.sizing.DEFAULT_UV_FRACTION`) until xatlas has packed it; then
    the choice is made once more with the measured f and the prims whose
    size changed are packed again. Kept prims keep their size and their
    bytes come off the budget (:mod:`prtusd.bake.sizing`).
Decisions after tracing (:mod:`prtusd.bake.decisions`)
    Bands, analytic mode, precision and whether T1 is kept are decided from
    the traced texels when a prim's last tile is in; they are outputs of
    the bake, recorded in ``prt:bake:decisions``, not inputs of its hash.
Tiles
    Per phase (``transfer``, then ``interreflection``), every re-baked mesh's
    covered texels in row-major order, cut into runs of
    :data:`prtusd.bake.settings.TILE_TEXELS`; tiles are ordered by mesh (scene order)
    then offset. A tile's cost is ``texels × samples`` (every ray traces the
    same BVH; within a phase rays cost alike). :func:`partition` cuts the
    tile list into contiguous pieces of near-equal cost.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from pxr import Sdf

from prtusd.bake.settings import UV_PRIMVAR, BakeSettings
from prtusd.bake.sizing import (
    assign_resolutions,
    bytes_per_texel,
    refine_resolutions,
)
from prtusd.bake.uvs import choose_uvs
from prtusd.bake.work import BAKE, KEEP, NONE, BakePlan, MeshWork, Tile
from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.core.version import __version__
from prtusd.store import provenance
from prtusd.store.record import (
    BakeRecord,
    PrimRecord,
    read_record,
    texture_folder,
)
from prtusd.usd import overlay, schema
from prtusd.usd.instancer import occluding_scene
from prtusd.usd.motion import motion_warnings
from prtusd.usd.stage import open_stage, read_scene


_FILE_ATTRIBUTES = {schema.TRANSFER_FILE: "transfer", schema.INTERREFLECTION_FILE: "interreflection",
                    schema.TRANSFER_BACK_FILE: "back", schema.INTERREFLECTION_EMISSION_FILE: "emission"}


def _old_layer(out: Path) -> tuple[dict[str, np.ndarray], dict[tuple[str, str], str]]:
    """What OUT's layer authors, read without the stage: prim path → ``primvars:prtUV`` values, and
    ``(prim path, kind)`` → the texture asset path it names."""
    if not Path(out).is_file():
        return {}, {}
    try:
        old = Sdf.Layer.OpenAsAnonymous(str(out))
    except Exception:  # noqa: BLE001 - an unreadable old layer just means nothing to reuse
        return {}, {}
    if old is None:
        return {}, {}
    uvs, files = {}, {}

    def visit(path):
        if not path.IsPropertyPath():
            return
        spec = old.GetAttributeAtPath(path)
        if spec is None or spec.default is None:
            return
        if path.name == f"primvars:{UV_PRIMVAR}":
            uvs[str(path.GetPrimPath())] = np.asarray(spec.default, dtype=np.float32).reshape(-1, 2)
        elif path.name in _FILE_ATTRIBUTES and spec.default.path:
            files[(str(path.GetPrimPath()), _FILE_ATTRIBUTES[path.name])] = os.path.normpath(spec.default.path)
    old.Traverse(Sdf.Path.absoluteRootPath, visit)
    return uvs, files


def _consistent(previous: BakeRecord, files: dict[tuple[str, str], str]) -> tuple[BakeRecord, set[str]]:
    """The record's entries that describe OUT's layer, and the prims left out.

    A bake killed between its layer's rename and its record's leaves the
    record one bake behind; texture names carry their content, so an entry
    whose files are not the ones the layer names describes other textures.
    Such a prim is planned as if OUT had never baked it, and baked even when
    ``--prim`` does not name it (what OUT holds of it is not known).
    """
    def agrees(path: str, prim) -> bool:
        named = {kind: os.path.normpath(info["path"]) for kind, info in prim.files.items() if info}
        return named == {kind: f for (p, kind), f in files.items() if p == path}
    behind = {p for p, r in previous.prims.items() if not agrees(p, r)}
    return dataclasses.replace(previous, prims={p: r for p, r in previous.prims.items() if p not in behind}), behind


def _check_sibling_layers(out: Path) -> None:
    """PrtError when another USD layer beside OUT shares OUT's texture folder (``b.usda`` and ``b.usdc``
    would both own ``b.textures/``, and each bake would remove the other's textures)."""
    for suffix in overlay.LAYER_SUFFIXES:
        other = out.with_suffix(suffix)
        if other == out or not other.is_file():
            continue
        folder = texture_folder(out).name
        if any(Path(f).parts[:1] == (folder,) for f in _old_layer(other)[1].values()):
            raise PrtError(f"{other} already owns {texture_folder(out)}; bake {out.name} into another "
                           f"folder or under another name")



# ----------------------------------------------------------------- building

def build_plan(stage_path: str, out: str | os.PathLike, settings: BakeSettings, *, force: bool = False,
               prims: list[str] | None = None, resume: bool = False, report: Reporter | None = None,
               exclude: set[str] | None = None) -> BakePlan:
    """Read STAGE and OUT and decide (module docs).

    Parameters
    ----------
    stage_path, out : path
    settings : BakeSettings
    force : bool
        Re-bake every selected texture.
    prims : list of str, optional
        The selection; unknown paths are a PrtError.
    resume : bool
        Shards and merges: when OUT's record says T1 is ``pending`` after a
        T0 merge, ``force`` applies to T1 only (T0 was just forced).
    report : Reporter, optional
    exclude : set of str, optional
        Meshes this OUT holds nothing for, whatever it held before (their
        data comes through a prepended prt layer).

    Raises
    ------
    PrtError
        Bad STAGE or OUT (as :func:`prtusd.usd.overlay.check_output_path`), or a
        ``prims`` path that names no renderable mesh.
    """
    report = ensure(report)
    t = time.perf_counter()
    plan = BakePlan(stage_path, Path(out), settings, force, prims, resume)
    overlay.check_output_path(stage_path, plan.out)
    plan.stage = open_stage(stage_path)
    plan.report = report
    scene = read_scene(plan.stage, time=settings.time, report=report)

    def warn(message: str) -> None:
        scene.warnings.append(message)
        report.warn(message)
    plan.scene = occluding_scene(scene, warn)
    for message in motion_warnings(plan.stage, [m.path for m in scene.meshes if m.source is None], settings.time):
        warn(message)
    _check_sibling_layers(plan.out)
    plan.previous = read_record(plan.out)
    old_uvs, old_files = _old_layer(plan.out) if plan.previous else ({}, {})
    behind: set[str] = set()
    if plan.previous is not None:
        plan.previous, behind = _consistent(plan.previous, old_files)
    paths = [m.path for m in plan.scene.meshes]
    if plan.prims:
        unknown = [p for p in plan.prims if p not in paths]
        if unknown:
            raise PrtError(f"--prim {unknown[0]} names no renderable mesh of {stage_path}")
    prev = plan.previous.prims if plan.previous else {}
    # instance meshes of PointInstancers are occluders only: their prototype's prim holds their record
    gone = (exclude or set()) | {m.path for m in plan.scene.meshes if m.source is not None}
    plan.work = [MeshWork(g, m, m.path not in gone and (plan.prims is None or m.path in plan.prims or m.path in behind),
                          None if m.path in gone else prev.get(m.path))
                 for g, m in enumerate(plan.scene.meshes)]
    plan.behind = behind
    plan.timings["read"] = time.perf_counter() - t

    t = time.perf_counter()
    plan.old_uvs = old_uvs
    assign_resolutions(plan, first=True)
    choose_uvs(plan, report)
    if settings.resolution is None:
        refine_resolutions(plan, report)
        used = sum(int(w.resolution) ** 2 for w in plan.work if w.uv is not None) * bytes_per_texel(settings)
        if used > settings.budget_mb * 1e6:
            report.warn(f"the texture budget of {settings.budget_mb:g} MB cannot hold even the smallest textures "
                        f"({used / 1e6:.3g} MB at most); raise --budget-mb")
    plan.timings["uv"] = time.perf_counter() - t
    t = time.perf_counter()
    plan.index = provenance.OcclusionIndex(plan.scene)
    _decide_transfer(plan)
    if settings.bounces:
        _decide_interreflection(plan)
    else:
        for w in plan.work:   # T1 goes, except where the prim is not selected
            if not w.selected and w.t0 == KEEP and w.prev.record.get("interreflection_file"):
                w.t1 = KEEP
    plan.timings["plan"] = time.perf_counter() - t
    return plan


def _decide_transfer(plan: BakePlan) -> None:
    forced = plan.force and not (plan.resume and plan.previous is not None
                                 and plan.previous.pending == "interreflection")
    for w in plan.work:
        if w.uv is None:
            w.t0 = NONE
            continue
        if not w.selected:
            w.t0_hash = provenance.transfer_input_hash(plan.index, w.mesh, w.uv.uv, plan.prim_hashed(w),
                                                       schema.FRAME_OBJECT)
            w.t0 = KEEP
            continue
        if forced or plan.previous is None or w.prev is None:
            w.t0_hash = provenance.transfer_input_hash(plan.index, w.mesh, w.uv.uv, plan.prim_hashed(w),
                                                       schema.FRAME_OBJECT)
            w.t0, w.t0_reasons = BAKE, ["forced (--force)" if forced else
                                        "OUT's bake record is one bake behind its layer (an interrupted bake)"
                                        if w.path in plan.behind else "not baked in OUT before" if w.prev is None
                                        and plan.previous is not None else "OUT holds no bake record"
                                        if plan.out.exists() else "new bake"]
            continue
        # The one freshness rule, with the settings this bake is asked for and the UVs it chose.
        # judged as the object-frame record this bake would write (a world-frame one is stale)
        record = dataclasses.replace(w.prev.transfer_record(plan.out.parent), frame=schema.FRAME_OBJECT)
        state = provenance.transfer_freshness(record, w.mesh, plan.index,
                                              uv=w.uv.uv, settings=plan.prim_hashed(w), previous=plan.previous,
                                              size=w.prev.file_bytes("transfer"))
        w.t0_hash = state.expected
        if state.fresh:
            w.t0 = KEEP
        else:
            w.t0, w.t0_reasons = BAKE, list(state.reasons)


def _decide_interreflection(plan: BakePlan) -> None:
    plan.light_hash = provenance.light_distribution_hash(plan.scene.lights)     # recorded: names a reason
    plan.materials_hash = provenance.materials_hash(plan.scene)

    forced = plan.force
    by_path = {w.path: w for w in plan.work}
    for w in plan.work:
        own = w.t0_out_hash()
        if own is None:
            continue
        if w.kept_analytic():
            w.t1 = NONE     # nothing occludes it: no secondary hit carries light to it
            continue
        deps = [w.path, *plan.index.reach(w.mesh)]
        image, materials, light_frame = provenance.t1_light_inputs(plan.scene, w.mesh, deps, schema.FRAME_OBJECT)
        w.t1_hash = provenance.interreflection_input_hash(own, [by_path[p].t0_out_hash() for p in deps], image,
                                                  materials, plan.prim_hashed(w), light_frame)
        has_prev = w.prev is not None and bool(w.prev.record.get("interreflection_file"))
        if not w.selected:
            w.t1 = KEEP if has_prev else NONE
            continue
        if forced:
            w.t1, w.t1_reasons = BAKE, ["forced (--force)"]
        elif w.t0 == BAKE:
            w.t1, w.t1_reasons = BAKE, ["its transfer texture is re-baked"]
        elif not has_prev and w.prev is not None and w.prev.record.get("interreflection_input_hash") == w.t1_hash:
            w.t1 = NONE     # baked with these inputs before and dropped: it changed nothing
        elif not has_prev:
            w.t1, w.t1_reasons = BAKE, ["OUT holds no interreflection texture for it"]
        else:
            # The one freshness rule; its own T0 is kept, hence fresh.
            state = provenance.interreflection_freshness(
                w.prev.transfer_record(plan.out.parent), provenance.Freshness("fresh"),
                {p: by_path[p].t0_out_hash() for p in deps}, image, materials,
                settings=plan.prim_hashed(w), previous=plan.previous, size=w.prev.file_bytes("interreflection"),
                light_frame=light_frame, scene_light=plan.light_hash, scene_materials=plan.materials_hash)
            if state.fresh:
                w.t1 = KEEP
            else:
                w.t1, w.t1_reasons = BAKE, list(state.reasons)


# ----------------------------------------------------------------- shards

def partition(tiles: list[Tile], count: int) -> list[list[Tile]]:
    """Cut ``tiles`` into ``count`` contiguous pieces of near-equal cost.

    Tile j goes to piece ``floor(count · (C_j + c_j/2) / C)``, with ``C_j``
    the cost of the tiles before it and C the total: deterministic, in
    order, and no piece is more than one tile's cost off its share.
    """
    pieces: list[list[Tile]] = [[] for _ in range(count)]
    total = sum(t.cost for t in tiles)
    done = 0.0
    for tile in tiles:
        mid = done + 0.5 * tile.cost
        pieces[min(count - 1, int(count * mid / total)) if total > 0 else 0].append(tile)
        done += tile.cost
    return pieces


# ----------------------------------------------------------------- the new record

def output_record(plan: BakePlan, w: MeshWork, written: dict[tuple[int, str], dict]) -> dict | None:
    """The ``TransferRecord`` fields OUT's layer authors for ``w`` after this run.

    ``written`` maps ``(mesh, kind)`` to what this run decided and wrote
    (``mode``, ``bands``, ``precision``, ``decisions``, ``asset`` its content
    name relative to OUT's folder, :func:`prtusd.bake.pipeline.name_textures`;
    ``temp`` None where no
    file was written: an analytic T0, a T1 that changed nothing); a T1 due but
    not written (a T0 merge before the T1 shards) is left out (pending).
    """
    if w.t0 == NONE:
        return None
    rec = dict(w.prev.record) if w.t0 == KEEP else {}
    if w.t0 == BAKE:
        got = written[(w.g, "transfer")]
        analytic = got["mode"] == "analytic"
        rec = dict(file="" if analytic else got["asset"], bands=int(got["bands"]),
                   uv_primvar=UV_PRIMVAR if w.uv.generated else _stage_uv_name(plan, w),
                   samples=plan.settings.samples, seed=plan.settings.seed, input_hash=w.t0_hash,
                   precision=got["precision"], settings=json.dumps(plan.prim_hashed(w), sort_keys=True),
                   version=__version__, mode=got["mode"], frame=schema.FRAME_OBJECT,
                   back_file=written[(w.g, "back")]["asset"] if (w.g, "back") in written else "")
        rec.update(interreflection_file="", interreflection_input_hash="", emission_file="")
        rec["decisions"] = json.dumps({**w.decisions, **got["decisions"]}, sort_keys=True, separators=(",", ":"))
    if w.selected:
        if w.t1 == BAKE and (w.g, "interreflection") in written:
            got = written[(w.g, "interreflection")]
            rec.update(interreflection_file=got["asset"] if got["temp"] is not None else "",
                       interreflection_input_hash=w.t1_hash, version=__version__,
                       emission_file=written[(w.g, "emission")]["asset"] if (w.g, "emission") in written else "")
            decisions = json.loads(rec.get("decisions") or "{}")
            decisions.update(got["decisions"])
            rec["decisions"] = json.dumps(decisions, sort_keys=True, separators=(",", ":"))
        elif w.t1 == NONE and plan.settings.bounces and w.t1_hash is not None and rec.get("interreflection_input_hash") \
                == w.t1_hash and not rec.get("interreflection_file"):
            pass        # dropped before with these inputs: stays dropped
        elif w.t1 != KEEP:
            rec.update(interreflection_file="", interreflection_input_hash="", emission_file="")
    return rec


def _stage_uv_name(plan: BakePlan, w: MeshWork) -> str:
    """The name of the packed UV primvar the stage gives ``w`` (``prt:uvPrimvar``)."""
    return schema.read_uv(plan.stage.GetPrimAtPath(w.path)).primvar


def new_record(plan: BakePlan, written: dict[tuple[int, str], dict], records: dict[int, dict]) -> BakeRecord:
    """The bake record after this run: ``records`` are the authored TransferRecord fields per mesh."""
    prims = {}
    for w in plan.work:
        rec = records.get(w.g)
        if rec is None:
            continue
        files = {}
        for kind, key in (("transfer", "file"), ("interreflection", "interreflection_file"), ("back", "back_file"),
                          ("emission", "emission_file")):
            if not rec.get(key):
                continue
            asset = rec[key]
            if (w.g, kind) in written and written[(w.g, kind)]["temp"] is not None:
                files[kind] = {"path": asset, "bytes": written[(w.g, kind)]["fileBytes"]}
            else:
                files[kind] = dict(w.prev.files[kind])
        if w.t0 == KEEP and not w.selected:
            prims[w.path] = PrimRecord(**{**w.prev.__dict__, "record": rec, "files": files})
            continue
        prims[w.path] = PrimRecord(path=w.path, geometry=plan.index.geometry[w.path],
                                   bounds=plan.index.bounds[w.g], uv_hash=provenance.uv_hash(w.uv.uv),
                                   uv_generated=w.uv.generated, uv_inputs=w.uv_inputs if w.uv.generated else None,
                                   uv_resolution=int(w.uv.resolution), uv_padding=int(w.uv.padding), record=rec,
                                   texels=int(w.prev.texels if (w.t0 == KEEP and w.prev) else len(plan.covered(w.g))),
                                   files=files)
    pending = None
    if any(w.t1 == BAKE and (w.g, "interreflection") not in written for w in plan.work):
        pending = "interreflection"
    occluders = {p: {"geometry": plan.index.geometry[p], "bounds": plan.index.bounds[g]}
                 for g, p in enumerate(plan.index.paths) if p not in prims}
    return BakeRecord(settings=plan.hashed, bounces=plan.settings.bounces, epsilon=plan.index.epsilon,
                      light=plan.light_hash, materials=plan.materials_hash, prims=prims, pending=pending,
                      occluders=occluders)
