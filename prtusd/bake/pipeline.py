"""Running a :class:`~prtusd.bake.work.BakePlan`: tiles on an executor, textures assembled, outputs committed.

:func:`bake_stage` is ``prtusd bake`` on one machine or one cluster
(:func:`bake` does the work): it builds the plan (:func:`prtusd.bake.plan.build_plan`),
then per phase (T0, then T1 with ``bounces=1``) makes the phase's
:class:`~prtusd.bake.executor.PhaseJob`, runs its tiles on an executor
(:func:`executor_for`: :class:`~prtusd.bake.executor.LocalExecutor` threads,
or :class:`prtusd.bake.distributed.DaskExecutor` on a cluster) and hands each
result to an :class:`~prtusd.bake.executor.Assembler` (:func:`run_phase`, which
also accounts texels, rays and seconds per mesh). The job, the tile context,
the executors and the assembler are :mod:`prtusd.bake.executor`'s, shared
with :mod:`prtusd.bake.shard`, so every backend gives the same bytes.

:func:`commit` authors the layer over STAGE (kept prims re-authored from
OUT's bake record, their textures untouched) and the bake record
(:mod:`prtusd.store.record`), and commits them.

Commit
    Every texture is written to a temporary and renamed to its **content
    name** (:func:`prtusd.store.record.texture_name`: the SHA-256 of its
    bytes is in the name), so a new texture never takes the name of a file
    the layer on disk references; a re-baked texture with the same bytes
    keeps its file. The renames (:class:`~prtusd.core.output.OutputSet`) run
    in this order: the textures, then the layer — **the commit point** —
    then the record; a layer or record whose bytes did not change is not
    rewritten. Only then are the files removed that the new record no
    longer names, content-named textures that no record names, and the
    temporaries of bakes that are no longer running. A bake that fails or
    is killed before the layer's rename leaves OUT's layer, record and every
    file they name byte-identical (a first bake: no layer); it may leave
    temporaries and unnamed content-named textures, which the next bake
    that commits removes. Killed between the layer's and the record's
    renames, the new layer and its textures are complete and the record is
    the previous bake's, whose files are all still there: readers use a
    record's entry only for the file it names, and the next bake plans from
    that record and rewrites it.

Per-prim decisions (:mod:`prtusd.bake.decisions`), made by the
:class:`~prtusd.bake.executor.Assembler` once a prim's texels are all traced,
each recorded with its reason in ``prt:bake:decisions``:

- **mode** — ``analytic`` (no texture) when no coefficient of any texel departs
  from the unshadowed clamped cosine by more than the sampling tolerance:
  nothing occludes the prim, the renderer evaluates it from the normal, and it
  gets no T1 (no secondary hit can light it: :func:`drop_analytic_interreflection`);
- **bands** — unless forced, the fewest B ≤ ``max_bands`` whose truncation
  error (:func:`prtusd.bake.choices.choose_bands`, with the bake-time light and the
  prim's materials) is under ``band_error``; the texture keeps B² channels;
- **samples** — the rays adaptive sampling spent (mean per texel, share of the
  cap saved);
- **precision** — ``auto``: half unless the values need float;
- **interreflection** — a T1 whose light stays under ``band_error`` of the
  unshadowed direct light changes nothing and is not stored (its input hash is
  recorded, so the next bake keeps it dropped).

The T1 phase reads every T0 back from its EXR (just written, or kept), so it
sees exactly what the renderer and a later T1-only re-bake see.

Opened instances
    USD takes no opinions inside an instance, so the layer authors
    ``instanceable = false`` on every instance above a baked mesh
    (:func:`prtusd.usd.overlay.make_editable`). :func:`commit` says so: one
    warning per opened instance (:func:`prtusd.usd.overlay.opened_instance_warning`,
    reason :data:`prtusd.usd.overlay.OPENED_INSTANCE_REASON`), and ``BakeResult.opened_instances``
    (``openedInstances`` in ``--json``, as ``prtusd uv`` has it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from prtusd.bake import distributed, preview, uvs
from prtusd.bake.executor import (
    Assembler,
    LocalExecutor,
    PhaseJob,
    TileContext,
    back_files,
    make_job,
    t0_files,
)
from prtusd.bake.plan import build_plan, new_record, output_record
from prtusd.bake.settings import BakeResult, BakeSettings, MeshBake
from prtusd.bake.work import BAKE, NONE, BakePlan, Tile
from prtusd.core.errors import PrtError
from prtusd.core.output import OutputSet, remove_stale_temporaries
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry.raytrace import Tracer
from prtusd.store import provenance
from prtusd.store.record import KINDS, is_texture_name, record_path, texture_name
from prtusd.usd import schema
from prtusd.usd.overlay import author_transfer, create_overlay, note_open_reason, opened_instance_warning


def bake_stage(stage_path: str, output: str, settings: BakeSettings, report: Reporter | None = None, *,
               force: bool = False, prims: list[str] | None = None, scheduler: str | None = None,
               retries: int = 2) -> BakeResult:
    """One overlay layer: UVs where missing, T0 for every mesh (and T1 with
    ``bounces=1``), as a new layer; incremental where OUT exists. Every
    instance above a baked mesh is opened: this is the bake of the bake's
    own tests and benchmarks; ``prtusd bake`` (:func:`prtusd.bake.bake_stage`,
    :func:`prtusd.bake.assetscope.bake_stage_scope`) also keeps the
    instances nothing else reaches.

    Parameters
    ----------
    stage_path, output : str
        STAGE (never written) and OUT, the overlay layer.
    settings : BakeSettings
    report : Reporter, optional
    force : bool
        Re-bake every selected texture, fresh or not.
    prims : list of str, optional
        Bake only these mesh paths; every other prim keeps what OUT holds
        for it (stale or not).
    scheduler : str, optional
        A Dask scheduler address, or ``"local"`` for a ``LocalCluster`` of
        ``settings.jobs`` workers (default 2); None traces on local threads.
        :mod:`prtusd.bake.distributed`.
    retries : int
        Dask retries per failed task.

    Returns
    -------
    BakeResult
        What was re-baked and why, what was kept, timings, rays, bytes.

    Notes
    -----
    Where OUT exists, only textures whose input hash changed are re-baked
    (:mod:`prtusd.bake.plan`); kept textures are not rewritten. The layer, the new
    textures and the bake record appear together (temporary names, renamed
    at the end). T1 reads every mesh's T0, so it runs once all T0 exist.
    """
    return bake(stage_path, output, settings, report=report, force=force, prims=prims,
                         scheduler=scheduler, retries=retries)

#: Progress task names of the two phases.
TASKS = {"transfer": "bake", "interreflection": "bounce"}
#: Seconds per unit of a phase's work on the project's 2-core machine (the demo stage, 256², 64 rays,
#: bounces 1: G-buffers 0.08 s, T0 1.2 s, T1 8.0 s): a G-buffer per texel (R²), T0 and T1 per texel and ray
#: (R²·samples, the charts' coverage included). Only their ratios count: they weigh the phases of the
#: overall progress (:func:`progress_phases`).
PHASE_COST = {"gbuffer": 3e-7, "transfer": 7.3e-8, "interreflection": 4.8e-7}


def progress_phases(plan: BakePlan | None) -> list[tuple[str, float]]:
    """The phases :func:`bake` will report and their estimated cost, for ``report.plan``.

    Before the plan (None): the UVs, a twentieth of the whole, then the rest.
    After it: one G-buffer (task ``gbuffer`` of
    :func:`prtusd.geometry.gbuffer.rasterize`) per mesh still to rasterize,
    the T0 rays, the G-buffers only T1 needs, the T1 rays, weighed by
    :data:`PHASE_COST`; nothing to bake gives ``[]`` (done).
    """
    if plan is None:
        return [("uv", 0.05), (TASKS["transfer"], 0.95)]
    phases, rasterized = [], set(plan.gbuffers)
    for kind in KINDS:
        if kind == "interreflection" and not plan.settings.bounces:
            continue
        baking = plan.baking(kind)
        for w in baking:
            if w.g not in rasterized:
                rasterized.add(w.g)
                phases.append(("gbuffer", PHASE_COST["gbuffer"] * int(w.resolution) ** 2))
        rays = sum(int(w.resolution) ** 2 for w in baking) * plan.settings.samples
        if rays:
            phases.append((TASKS[kind], PHASE_COST[kind] * rays))
    return phases


def executor_for(settings: BakeSettings, scheduler: str | None, retries: int, report: Reporter):
    """LocalExecutor, or a DaskExecutor for ``scheduler`` (``"local"`` or an address)."""
    if scheduler is None:
        return LocalExecutor(settings.workers())

    return distributed.DaskExecutor(scheduler, workers=settings.jobs or 2, retries=retries, report=report)


def tile_rays(plan: BakePlan, tile: Tile, data: np.ndarray) -> int:
    """Rays a tile traced: T0 tiles count them per texel (adaptive sampling), T1 tiles use the cap."""
    if tile.kind == "transfer":            # the last column of each side (a two-sided mesh has two)
        b = plan.settings.trace_bands()
        return int(data[:, b * b + b::b * b + b + 1].sum())
    return tile.count * plan.settings.samples


def account(result: BakeResult, plan: BakePlan, tile: Tile, seconds: float, rays: int) -> None:
    """Add a tile's texels, rays and seconds to its mesh's entry of ``result``."""
    entries = {m.path: m for m in result.meshes}
    w = plan.work[tile.mesh]
    entry = entries.get(w.path)
    if entry is None:
        entry = MeshBake(w.path, str(plan.texture_path(w.path, "transfer")), 0, 0, 0.0, w.uv.generated,
                            w.t0_hash or "")
        result.meshes.append(entry)
    if tile.kind == "transfer":
        entry.texels += tile.count
    entry.rays += rays
    entry.seconds += seconds


def run_phase(plan: BakePlan, kind: str, tiles: list[Tile], executor, job: PhaseJob, sink, result: BakeResult,
              report: Reporter) -> None:
    """Run ``tiles`` on ``executor`` and hand each result to ``sink.add(tile, data)``."""
    report.begin(TASKS[kind], sum(t.count for t in tiles), "texels")
    for tile, data, seconds in executor.run(job, tiles):
        rays = tile_rays(plan, tile, data)
        sink.add(tile, data)
        account(result, plan, tile, seconds, rays)
        report.advance(tile.count, rays=rays)
    report.end()


# ----------------------------------------------------------------- committing

def commit(plan: BakePlan, outputs: OutputSet, written: dict, result: BakeResult, finish=None,
           opened_reasons: dict[str, str] | None = None) -> None:
    """Name the new textures by content, author the layer and the bake record, rename, then clean up.

    The order (module docs, "Commit"): textures (new content names, never a
    file the layer on disk references: same bytes keep the file as it is),
    then the layer (**the commit point**), then the record; only then the
    files nothing names any more and the temporaries and textures a killed
    bake left behind are removed.
    """
    name_textures(plan, outputs, written)
    overlay = create_overlay(plan.stage_path, plan.out)
    records = {}
    for w in plan.work:
        rec = output_record(plan, w, written)
        if rec is None:
            continue
        if w.uv.generated:
            uvs.author_uv(overlay, w.mesh, w.uv)
        author_transfer(overlay, w.path, schema.TransferRecord(**rec))
        records[w.g] = rec
        if w.selected and (w.t0 == BAKE or w.t1 == BAKE) and rec.get("decisions"):
            result.decisions[w.path] = json.loads(rec["decisions"])
    previews = preview.author_previews(plan, overlay, outputs, written, records) if plan.settings.preview else {}
    if finish is not None:                      # last edits before the commit (prtusd.bake.assetscope)
        finish(overlay.layer)
    result.opened_instances = list(overlay.opened_instances)
    for prim in overlay.opened_instances:
        reason = (opened_reasons or {}).get(prim)
        if reason is not None:
            note_open_reason(overlay, prim, reason)
        message = opened_instance_warning(prim, reason)
        result.warnings.append(message)
        if plan.report is not None:
            plan.report.warn(message)
    record = dataclasses.replace(new_record(plan, written, records), previews=previews)
    _check_names(record)
    text = record.to_json().encode()
    # The layer before the record: OutputSet renames in this order, the layer's rename is the commit point.
    result.bytes["layerBytes"] = _stage_file(outputs, plan.out, overlay.save_to)
    result.bytes["recordBytes"] = _stage_file(outputs, record_path(plan.out), lambda p: p.write_bytes(text))
    result.bytes["fileBytes"] = sum(v["fileBytes"] for v in written.values())
    result.bytes["textureBytes"] = sum(v["textureBytes"] for v in written.values())
    result.bytes["files"] = len(written) + (result.bytes["recordBytes"] > 0) + (result.bytes["layerBytes"] > 0)
    outputs.commit()
    index = {w.path: w.g for w in plan.work}
    for entry in result.meshes:                 # the committed file, written now or kept (a T1-only re-bake)
        got = written.get((index[entry.path], "transfer"))
        if got is not None:
            entry.texture = str(got["file"]) if got.get("file") else None
        else:
            info = record.prims[entry.path].files.get("transfer") if entry.path in record.prims else None
            entry.texture = str(plan.out.parent / info["path"]) if info else None
    result.removed = _remove_unreferenced(plan, record)


def name_textures(plan: BakePlan, outputs: OutputSet, written: dict) -> None:
    """Give every texture this run wrote its content name (:func:`prtusd.store.record.texture_name`).

    Sets ``written[...]["asset"]`` (relative to OUT's folder) and ``["file"]``.
    A texture whose content name exists with the same bytes (re-baked,
    unchanged) keeps that file untouched and its temporary is dropped.
    """
    for (g, kind), got in sorted(written.items()):
        temp = got.get("temp")
        if temp is None:
            continue
        data = Path(temp).read_bytes()
        digest = provenance.bytes_digest(data)                        # uncached: a temporary's name repeats
        name = texture_name(plan.work[g].path, kind, digest)
        final = plan.folder / name
        if final.is_file() and final.stat().st_size == len(data) and final.read_bytes() == data:
            outputs.drop(temp)
        else:
            outputs.retarget(temp, final)
        got["asset"], got["file"] = f"./{plan.folder.name}/{name}", final


def _check_names(record) -> None:
    """PrtError when two files the record names differ only in case (a case-insensitive file system)."""
    seen: dict[str, str] = {}
    files = [(path, info) for path, prim in record.prims.items() for info in prim.files.values()]
    for path, info in files + list(record.previews.items()):          # a look's texture too
        key = info["path"].casefold()
        if key in seen and seen[key] != path:
            raise PrtError(f"texture names of {seen[key]} and {path} collide ({info['path']})")
        seen[key] = path


def _remove_unreferenced(plan: BakePlan, record) -> list[str]:
    """After the commit: files of the previous bake the new record no longer names (gone prims, dropped
    T1, prims now analytic, re-baked textures), content-named textures no record names (a bake killed
    after renaming them), and temporaries of bakes that are no longer running. Returns what went."""
    named = {info["path"] for prim in record.prims.values() for info in prim.files.values() if info}
    named |= {info["path"] for info in record.previews.values()}
    before = ({info["path"] for prim in plan.previous.prims.values() for info in prim.files.values() if info}
              | {info["path"] for info in plan.previous.previews.values()}
              if plan.previous is not None else set())
    kept = {os.path.normpath(plan.out.parent / rel) for rel in named}
    removed = set()
    for rel in sorted(before - named):
        path = plan.out.parent / rel
        if os.path.normpath(path) not in kept and path.is_file():
            path.unlink()
            removed.add(rel)
    if plan.folder.is_dir():
        for item in sorted(plan.folder.iterdir()):
            if is_texture_name(item.name) and os.path.normpath(item) not in kept and item.is_file():
                item.unlink()
                removed.add(f"./{plan.folder.name}/{item.name}")
    remove_stale_temporaries(plan.folder)
    remove_stale_temporaries(plan.out.parent, match=lambda name: name == plan.out.name)
    return sorted(removed | (before - named))


def drop_analytic_interreflection(plan: BakePlan, written: dict) -> None:
    """A prim whose T0 came out analytic gets no T1: nothing occludes it, so no secondary hit lights it."""
    for w in plan.work:
        got = written.get((w.g, "transfer"))
        if w.t1 == BAKE and got is not None and got["mode"] == "analytic":
            w.t1, w.t1_reasons = NONE, []
            w.decisions["interreflection"] = {
                "value": False, "reason": "nothing occludes it, so no secondary hit carries light to it"}


def _stage_file(outputs: OutputSet, final: Path, write) -> int:
    """Write ``final``'s temporary through ``outputs``, or drop it when ``final`` already holds its bytes;
    bytes written (0: kept).

    An unchanged layer or record keeps its modification time, as kept
    textures do: a build system sees nothing new. The bytes compared are the
    file's own (text or crate, as OUT's suffix says).
    """
    temp = outputs.temp(final)
    write(temp)
    if final.is_file() and final.stat().st_size == temp.stat().st_size and final.read_bytes() == temp.read_bytes():
        outputs.drop(temp)
        return 0
    return temp.stat().st_size


def new_result(plan: BakePlan, backend: str) -> BakeResult:
    result = BakeResult(layer_path=str(plan.out), warnings=list(plan.scene.warnings), backend=backend)
    result.rebaked, result.kept = plan.decisions()
    result.timings = dict(plan.timings)
    return result


def bake(stage_path: str, output: str, settings: BakeSettings, *, report: Reporter | None = None,
         force: bool = False, prims: list[str] | None = None, scheduler: str | None = None,
         retries: int = 2, finish=None, exclude: set[str] | None = None,
         opened_reasons: dict[str, str] | None = None) -> BakeResult:
    """A whole bake on one machine or one cluster: :func:`prtusd.bake.bake_stage` documents it.

    ``finish(layer)``, when given, edits the layer last, before it is committed; the meshes in
    ``exclude`` get nothing in OUT, not even what OUT held (their data comes through a prepended prt
    layer, :mod:`prtusd.bake.assetscope`); ``opened_reasons`` says why an instance was opened, per instance
    (else :data:`prtusd.usd.overlay.OPENED_INSTANCE_REASON`).
    """
    report = ensure(report)
    t_start = time.perf_counter()
    report.plan(progress_phases(None))
    plan = build_plan(stage_path, output, settings, force=force, prims=prims, report=report, exclude=exclude)
    report.plan(progress_phases(plan))
    result = new_result(plan, "local" if scheduler is None else "dask")
    written: dict = {}
    tracer = executor = None
    with contextlib.ExitStack() as stack, OutputSet() as outputs, ThreadPoolExecutor(1) as writer:
        for kind in KINDS:
            if kind == "interreflection":
                drop_analytic_interreflection(plan, written)
            if (kind == "interreflection" and not settings.bounces) or not plan.baking(kind):
                continue
            if executor is None:        # only when there is work: a cluster takes seconds to start
                executor = stack.enter_context(executor_for(settings, scheduler, retries, report))
            t = time.perf_counter()
            tiles = plan.tiles(kind)
            result.timings["gbuffer"] = result.timings.get("gbuffer", 0.0) + time.perf_counter() - t
            t = time.perf_counter()
            job = make_job(plan, kind, *((t0_files(plan, written), back_files(plan, written))
                                         if kind == "interreflection" else (None, None)))
            if executor.name == "local":
                tracer = tracer or Tracer(plan.scene)
                job.context = TileContext(plan.scene, job, tracer, plan.gbuffers, report)
            sink = Assembler(plan, kind, tiles, outputs, writer, written, report)
            run_phase(plan, kind, tiles, executor, job, sink, result, report)
            waited = time.perf_counter()
            sink.close()
            result.timings[kind] = time.perf_counter() - t
            # the writer thread's steps (they overlap the tracing but for the wait on the last texture)
            for step, sec in [("wait", time.perf_counter() - waited)] + list(sink.seconds.items()):
                key = "writer" + step.capitalize()          # camelCase like every JSON key (bake --json)
                result.timings[key] = result.timings.get(key, 0.0) + sec
        t = time.perf_counter()
        commit(plan, outputs, written, result, finish, opened_reasons)
        result.timings["write"] = time.perf_counter() - t
    result.seconds = time.perf_counter() - t_start
    result.timings["total"] = result.seconds
    report.plan([])
    return result
