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
OUT's bake record, their textures untouched), writes the bake record
(:mod:`prtusd.store.record`) and renames everything at once
(:class:`~prtusd.core.output.OutputSet`, the layer last; a layer or record
whose bytes did not change is not rewritten), then removes the files the new
bake no longer references.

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
"""

from __future__ import annotations

import contextlib
import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from prtusd.bake import distributed, uvs
from prtusd.bake.executor import (
    Assembler,
    LocalExecutor,
    PhaseJob,
    TileContext,
    make_job,
    t0_files,
)
from prtusd.bake.plan import build_plan, new_record, output_record
from prtusd.bake.settings import BakeResult, BakeSettings, MeshBake
from prtusd.bake.work import BAKE, NONE, BakePlan, Tile
from prtusd.core.output import OutputSet
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry.raytrace import Tracer
from prtusd.store.record import KINDS, record_path
from prtusd.usd import schema
from prtusd.usd.overlay import author_transfer, create_overlay


def bake_stage(stage_path: str, output: str, settings: BakeSettings, report: Reporter | None = None, *,
               force: bool = False, prims: list[str] | None = None, scheduler: str | None = None,
               retries: int = 2) -> BakeResult:
    """``prtusd bake``: UVs where missing, T0 for every mesh (and T1 with
    ``bounces=1``), as a new layer; incremental where OUT exists.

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


def executor_for(settings: BakeSettings, scheduler: str | None, retries: int, report: Reporter):
    """LocalExecutor, or a DaskExecutor for ``scheduler`` (``"local"`` or an address)."""
    if scheduler is None:
        return LocalExecutor(settings.workers())

    return distributed.DaskExecutor(scheduler, workers=settings.jobs or 2, retries=retries, report=report)


def tile_rays(plan: BakePlan, tile: Tile, data: np.ndarray) -> int:
    """Rays a tile traced: T0 tiles count them per texel (adaptive sampling), T1 tiles use the cap."""
    if tile.kind == "transfer":
        return int(data[:, -1].sum())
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

def commit(plan: BakePlan, outputs: OutputSet, written: dict, result: BakeResult) -> None:
    """Author the layer and the bake record, rename everything, remove what is no longer referenced."""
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
    record = new_record(plan, written, records)
    text = record.to_json().encode()
    result.bytes["recordBytes"] = _stage_file(outputs, record_path(plan.out), text, lambda p: p.write_bytes(text))
    result.bytes["layerBytes"] = _stage_file(outputs, plan.out, overlay.to_string().encode(), overlay.save_to)
    result.bytes["fileBytes"] = sum(v["fileBytes"] for v in written.values())
    result.bytes["textureBytes"] = sum(v["textureBytes"] for v in written.values())
    result.bytes["files"] = len(written) + (result.bytes["recordBytes"] > 0) + (result.bytes["layerBytes"] > 0)
    outputs.commit()
    # Files of the previous bake the new record no longer names (gone prims, dropped T1, prims now analytic).
    named = {info["path"] for prim in record.prims.values() for info in prim.files.values() if info}
    before = ({info["path"] for prim in plan.previous.prims.values() for info in prim.files.values() if info}
              if plan.previous is not None else set())
    removed = before - named
    for rel in sorted(removed):
        path = plan.out.parent / rel
        if path.is_file():
            path.unlink()
    result.removed = sorted(removed)


def drop_analytic_interreflection(plan: BakePlan, written: dict) -> None:
    """A prim whose T0 came out analytic gets no T1: nothing occludes it, so no secondary hit lights it."""
    for w in plan.work:
        got = written.get((w.g, "transfer"))
        if w.t1 == BAKE and got is not None and got["mode"] == "analytic":
            w.t1, w.t1_reasons = NONE, []
            w.decisions["interreflection"] = {
                "value": False, "reason": "nothing occludes it, so no secondary hit carries light to it"}


def _stage_file(outputs: OutputSet, final: Path, content: bytes, write) -> int:
    """Write ``final`` through ``outputs`` unless it already holds ``content``; bytes written (0: kept).

    An unchanged layer or record keeps its modification time, as kept
    textures do: a build system sees nothing new.
    """
    if final.is_file() and final.read_bytes() == content:
        return 0
    temp = outputs.temp(final)
    write(temp)
    return temp.stat().st_size


def new_result(plan: BakePlan, backend: str) -> BakeResult:
    result = BakeResult(layer_path=str(plan.out), warnings=list(plan.scene.warnings), backend=backend)
    result.rebaked, result.kept = plan.decisions()
    result.timings = dict(plan.timings)
    return result


def bake(stage_path: str, output: str, settings: BakeSettings, *, report: Reporter | None = None,
         force: bool = False, prims: list[str] | None = None, scheduler: str | None = None,
         retries: int = 2) -> BakeResult:
    """A whole bake on one machine or one cluster: :func:`prtusd.bake.bake_stage` documents it."""
    report = ensure(report)
    t_start = time.perf_counter()
    plan = build_plan(stage_path, output, settings, force=force, prims=prims, report=report)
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
            job = make_job(plan, kind, t0_files(plan, written) if kind == "interreflection" else None)
            if executor.name == "local":
                tracer = tracer or Tracer(plan.scene)
                job.context = TileContext(plan.scene, job, tracer, plan.gbuffers, report)
            sink = Assembler(plan, kind, tiles, outputs, writer, written, report)
            run_phase(plan, kind, tiles, executor, job, sink, result, report)
            sink.close()
            result.timings[kind] = time.perf_counter() - t
        t = time.perf_counter()
        commit(plan, outputs, written, result)
        result.timings["write"] = time.perf_counter() - t
    result.seconds = time.perf_counter() - t_start
    result.timings["total"] = result.seconds
    return result
