"""Running a :class:`~prtusd.plan.BakePlan`: tiles on an executor, textures assembled, outputs committed.

The pieces every backend shares, so that they give the same bytes:

- :class:`PhaseJob` — what a tile needs besides its own numbers (the stage
  path, time, settings, UVs, for T1 the T0 files); plain data a Dask worker
  receives. :class:`TileContext` turns it into a scene, a tracer and
  G-buffers, in this process (from the plan) or on a worker (opening the
  stage itself).
- An executor maps tiles to arrays: :class:`LocalExecutor` (threads) here,
  :class:`prtusd.distributed.DaskExecutor` on a cluster. A tile's result
  depends on the tile alone (counter-based RNG, fixed tiles), never on
  where or in which order it ran.
- :class:`Assembler` puts tiles into each mesh's texture, dilates it and
  writes the EXR to a temporary name once its last tile is in (in a writer
  thread, overlapping the next tiles); :mod:`prtusd.shard` feeds it tiles
  read from shard parts instead.
- :func:`commit` authors the layer over STAGE (kept prims re-authored from
  OUT's bake record, their textures untouched), writes the bake record and
  renames everything at once (``OutputSet``, the layer last), then removes
  the files the new bake no longer references.

The T1 phase reads every T0 back from its EXR (just written, or kept), so it
sees exactly what the renderer and a later T1-only re-bake see.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterator

import numpy as np

from . import bake as bk
from . import interreflection as ir
from . import layer, sampling, schema, sh, textures
from .errors import PrtError
from .fsutil import OutputSet
from .plan import KINDS, BakePlan, Tile, build_plan, new_record, output_record, record_path
from .progress import Reporter, ensure
from .raytrace import Tracer

#: Progress task names of the two phases.
TASKS = {"transfer": "bake", "interreflection": "bounce"}


# ----------------------------------------------------------------- jobs and contexts

@dataclass
class PhaseJob:
    """Everything the tiles of one phase need (sent to Dask workers without ``context``).

    Attributes
    ----------
    kind : {"transfer", "interreflection"}
    key : str
        The plan hash of the phase (:meth:`prtusd.plan.BakePlan.plan_hash`).
    stage_path : str
        Absolute path of STAGE (workers open it from shared storage).
    time : float or None
    settings : dict
        :class:`prtusd.bake.BakeSettings` fields.
    uvs : list of ((C, 2) float32 or None)
        Per mesh, its transfer UVs (None: not baked, no texture).
    t0_files : list of (str or None), optional
        T1 phase: per mesh, the T0 EXR to read (None: unshadowed).
    fingerprint : str
        :meth:`prtusd.plan.BakePlan.fingerprint`: a worker that reads other
        geometry refuses to work.
    paths : list of str
        Mesh paths in scene order (for messages).
    token : str
        Unique per job: workers cache their context under it.
    context : TileContext or None
        The in-process context; never serialized.
    """

    kind: str
    key: str
    stage_path: str
    time: float | None
    settings: dict
    uvs: list
    t0_files: list | None
    fingerprint: str
    paths: list
    token: str = ""
    context: "TileContext | None" = None

    def spec(self) -> "PhaseJob":
        """The job without its in-process context (what a worker receives)."""
        return replace(self, context=None)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["context"] = None
        return state


class TileContext:
    """A scene, its tracer and the G-buffers of the meshes being baked: computes tiles.

    Parameters
    ----------
    scene : Scene
    job : PhaseJob
    tracer : Tracer, optional
        Built on ``scene`` when not given.
    gbuffers : dict, optional
        Mesh index → G-buffer already rasterized (the plan's).
    report : Reporter, optional
        For the T1 surfaces' warnings.
    """

    def __init__(self, scene, job: PhaseJob, tracer: Tracer | None = None, gbuffers: dict | None = None,
                 report: Reporter | None = None) -> None:
        self.scene = scene
        self.job = job
        self.settings = bk.BakeSettings(**job.settings)
        self.tracer = tracer if tracer is not None else Tracer(scene)
        self._gbufs = dict(gbuffers or {})
        self._texels: dict[int, tuple] = {}
        self._surfaces = None
        self._report = ensure(report)
        self._lock = threading.Lock()
        self._zonal = sh.clamped_cosine_zonal(self.settings.bands)

    @classmethod
    def open(cls, job: PhaseJob) -> "TileContext":
        """A worker's context: open STAGE at the job's time and check its geometry."""
        from . import scene as scenemod

        stage = scenemod.open_stage(job.stage_path)
        scene = scenemod.read_scene(stage, time=job.time)
        got = bk._digest("scene", *[(m.path, bk.mesh_geometry_hash(m)) for m in scene.meshes])
        if got != job.fingerprint:
            raise PrtError(f"{job.stage_path} as this worker reads it differs from what the client planned "
                           "(is the stage on shared storage, and unchanged since the bake started?)")
        return cls(scene, job)

    def _tile_inputs(self, g: int) -> tuple:
        with self._lock:
            if g not in self._texels:
                if g not in self._gbufs:
                    from . import gbuffer

                    self._gbufs[g] = gbuffer.rasterize(self.scene.meshes[g], self.job.uvs[g],
                                                       self.settings.resolution)
                gbuf = self._gbufs[g]
                flat = np.flatnonzero(gbuf.mask.ravel())
                self._texels[g] = (flat.astype(np.int64), gbuf.position.reshape(-1, 3)[flat],
                                   gbuf.geo_normal.reshape(-1, 3)[flat], gbuf.normal.reshape(-1, 3)[flat])
            return self._texels[g]

    def surfaces(self) -> ir.SecondarySurfaces:
        """The T1 pass's secondary surfaces, from the T0 files of the job (built once)."""
        with self._lock:
            if self._surfaces is None:
                k = self.settings.bands ** 2
                tex, uvs = [], []
                for g, path in enumerate(self.job.t0_files):
                    if path is None:
                        tex.append(None)
                        uvs.append(None)
                        continue
                    data = textures.read_sh_texture(path, expect_bands=self.settings.bands,
                                                    expect_kind="transfer").data
                    if data.shape[2] != k:
                        raise PrtError(f"T0 texture {path} has {data.shape[2]} channels, expected {k}")
                    tex.append(data)
                    uvs.append(self.job.uvs[g])
                self._surfaces = ir.SecondarySurfaces(self.scene, tex, uvs,
                                                      ir.unit_light(self.scene.dome, self.settings.bands),
                                                      self.settings.bands, self._report)
            return self._surfaces

    def compute(self, tile: Tile) -> np.ndarray:
        """The tile's coefficients: (count, k) float32 for T0, (count, k, 3) for T1."""
        flat, pos, geo, nrm = self._tile_inputs(tile.mesh)
        sl = slice(tile.start, tile.start + tile.count)
        s = self.settings
        key = sampling.string_key(self.scene.meshes[tile.mesh].path)
        if tile.kind == "transfer":
            return bk.transfer_tile(self.tracer, pos[sl], geo[sl], nrm[sl], flat[sl], s.samples, s.bands, s.seed,
                                    key, self._zonal)
        return ir.interreflection_tile(self.tracer, self.surfaces(), pos[sl], geo[sl], nrm[sl], flat[sl],
                                       s.samples, s.seed, key)


def make_job(plan: BakePlan, kind: str, t0_files: list | None = None) -> PhaseJob:
    """The :class:`PhaseJob` of a plan's phase (no context)."""
    return PhaseJob(kind=kind, key=plan.plan_hash(kind), stage_path=plan.stage_path, time=plan.settings.time,
                    settings=asdict(plan.settings), uvs=[w.uv.uv if w.uv is not None else None for w in plan.work],
                    t0_files=t0_files, fingerprint=plan.fingerprint(), paths=[w.path for w in plan.work],
                    token=uuid.uuid4().hex)


def t0_files(plan: BakePlan, written: dict) -> list:
    """Per mesh, the T0 EXR the T1 phase reads: this run's temporary file, or the kept one."""
    out = []
    for w in plan.work:
        if (w.g, "transfer") in written:
            out.append(str(written[(w.g, "transfer")]["temp"]))
        elif w.t0_out_hash() is not None:
            path = plan.texture_path(w.path, "transfer")
            if not path.is_file():
                raise PrtError(f"{w.path}: its kept transfer texture {path} is missing; re-bake it "
                               "(--prim or --force)")
            out.append(str(path))
        else:
            out.append(None)
    return out


# ----------------------------------------------------------------- executors

class LocalExecutor:
    """Tiles on a thread pool of ``jobs`` threads, results in tile order (Embree releases the GIL)."""

    name = "local"

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, int(jobs))
        self._pool: ThreadPoolExecutor | None = None

    def __enter__(self) -> "LocalExecutor":
        self._pool = ThreadPoolExecutor(self.jobs)
        return self

    def __exit__(self, *exc) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, job: PhaseJob, tiles: list[Tile]) -> Iterator[tuple[Tile, np.ndarray, float]]:
        ctx = job.context

        def work(tile: Tile):
            t = time.perf_counter()
            data = ctx.compute(tile)
            return tile, data, time.perf_counter() - t

        yield from self._pool.map(work, tiles)


def executor_for(settings: bk.BakeSettings, scheduler: str | None, retries: int, report: Reporter):
    """LocalExecutor, or a DaskExecutor for ``scheduler`` (``"local"`` or an address)."""
    if scheduler is None:
        return LocalExecutor(settings.workers())
    from . import distributed

    return distributed.DaskExecutor(scheduler, workers=settings.jobs or 2, retries=retries, report=report)


# ----------------------------------------------------------------- assembling textures

class Assembler:
    """Tiles → one texture per mesh → dilated, written to its temporary name (module docs).

    ``written[(mesh, kind)]`` receives ``{"temp", "precision", "fileBytes",
    "textureBytes"}`` once the texture is on disk.
    """

    def __init__(self, plan: BakePlan, kind: str, tiles: list[Tile], outputs: OutputSet,
                 writer: ThreadPoolExecutor, written: dict, report: Reporter) -> None:
        self.plan, self.kind, self.outputs, self.writer, self.written = plan, kind, outputs, writer, written
        self.report = report
        self._k = plan.settings.bands ** 2
        self._images: dict[int, np.ndarray] = {}
        self._left: dict[int, int] = {w.g: 0 for w in plan.baking(kind)}
        for tile in tiles:
            self._left[tile.mesh] += 1
        self._futures = []
        for g, left in self._left.items():
            if left == 0:                  # no covered texel: an empty texture all the same
                self._finish(g)

    def _image(self, g: int) -> np.ndarray:
        if g not in self._images:
            r = self.plan.settings.resolution
            shape = (r * r, self._k) if self.kind == "transfer" else (r * r, self._k, 3)
            self._images[g] = np.zeros(shape, dtype=np.float32)
        return self._images[g]

    def add(self, tile: Tile, data: np.ndarray) -> None:
        flat = self.plan.covered(tile.mesh)
        self._image(tile.mesh)[flat[tile.start:tile.start + tile.count]] = data
        self._left[tile.mesh] -= 1
        if self._left[tile.mesh] == 0:
            self._finish(tile.mesh)

    def _finish(self, g: int) -> None:
        r = self.plan.settings.resolution
        img = self._image(g)
        img = img.reshape((r, r) + img.shape[1:])
        self._images.pop(g, None)
        path = self.plan.work[g].path
        temp = self.outputs.temp(self.plan.texture_path(path, self.kind))
        mask = self.plan.gbuffer(g).mask
        self._futures.append(self.writer.submit(self._write, g, temp, img, mask, path))

    def _write(self, g, temp, img, mask, path) -> None:
        _, precision = bk._finish_texture(temp, img, mask, self.plan.settings, self.kind, path, self.report)
        channels = int(np.prod(img.shape[2:]))
        self.written[(g, self.kind)] = {
            "temp": temp, "precision": precision, "fileBytes": os.path.getsize(temp),
            "textureBytes": textures.texture_bytes(img.shape[1], img.shape[0], channels, precision)}

    def close(self) -> None:
        """Wait for every texture; raises what a write raised."""
        left = [self.plan.work[g].path for g, n in self._left.items() if n > 0]
        if left:
            raise PrtError(f"{self.kind} tiles missing for {', '.join(left)}")
        for fut in self._futures:
            fut.result()


def account(result: bk.BakeResult, plan: BakePlan, tile: Tile, seconds: float) -> None:
    """Add a tile's texels, rays and seconds to its mesh's entry of ``result``."""
    entries = {m.path: m for m in result.meshes}
    w = plan.work[tile.mesh]
    entry = entries.get(w.path)
    if entry is None:
        entry = bk.MeshBake(w.path, str(plan.texture_path(w.path, "transfer")), 0, 0, 0.0, w.uv.generated,
                            w.t0_hash or "")
        result.meshes.append(entry)
    if tile.kind == "transfer":
        entry.texels += tile.count
    entry.rays += tile.count * plan.settings.samples
    entry.seconds += seconds


def run_phase(plan: BakePlan, kind: str, tiles: list[Tile], executor, job: PhaseJob, sink, result: bk.BakeResult,
              report: Reporter) -> None:
    """Run ``tiles`` on ``executor`` and hand each result to ``sink.add(tile, data)``."""
    report.begin(TASKS[kind], sum(t.count for t in tiles), "texels")
    for tile, data, seconds in executor.run(job, tiles):
        sink.add(tile, data)
        account(result, plan, tile, seconds)
        report.advance(tile.count, rays=tile.count * plan.settings.samples)
    report.end()


# ----------------------------------------------------------------- committing

def commit(plan: BakePlan, outputs: OutputSet, written: dict, result: bk.BakeResult) -> None:
    """Author the layer and the bake record, rename everything, remove what is no longer referenced."""
    overlay = layer.create_overlay(plan.stage_path, plan.out)
    records = {}
    for w in plan.work:
        rec = output_record(plan, w, written)
        if rec is None:
            continue
        if w.uv.generated:
            bk._author_uv(overlay, w.mesh, w.uv)
        layer.author_transfer(overlay, w.path, schema.TransferRecord(**rec))
        records[w.g] = rec
    text = new_record(plan, written, records).to_json().encode()
    result.bytes["recordBytes"] = _stage_file(outputs, record_path(plan.out), text, lambda p: p.write_bytes(text))
    result.bytes["layerBytes"] = _stage_file(outputs, plan.out, overlay.to_string().encode(), overlay.save_to)
    result.bytes["fileBytes"] = sum(v["fileBytes"] for v in written.values())
    result.bytes["textureBytes"] = sum(v["textureBytes"] for v in written.values())
    result.bytes["files"] = len(written) + (result.bytes["recordBytes"] > 0) + (result.bytes["layerBytes"] > 0)
    outputs.commit()
    for rel in plan.removed:
        path = plan.out.parent / rel
        if path.is_file():
            path.unlink()
    result.removed = list(plan.removed)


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


def new_result(plan: BakePlan, backend: str) -> bk.BakeResult:
    result = bk.BakeResult(layer_path=str(plan.out), warnings=list(plan.scene.warnings), backend=backend)
    result.rebaked, result.kept = plan.decisions()
    result.timings = dict(plan.timings)
    return result


def bake(stage_path: str, output: str, settings: bk.BakeSettings, *, report: Reporter | None = None,
         force: bool = False, prims: list[str] | None = None, scheduler: str | None = None,
         retries: int = 2) -> bk.BakeResult:
    """A whole bake on one machine or one cluster: :func:`prtusd.bake.bake_stage` documents it."""
    report = ensure(report)
    t_start = time.perf_counter()
    plan = build_plan(stage_path, output, settings, force=force, prims=prims, report=report)
    result = new_result(plan, "local" if scheduler is None else "dask")
    written: dict = {}
    tracer = executor = None
    with contextlib.ExitStack() as stack, OutputSet() as outputs, ThreadPoolExecutor(1) as writer:
        for kind in KINDS:
            if kind == "interreflection" and not settings.bounces or not plan.baking(kind):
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
                job.context = TileContext(plan.scene, job, tracer, plan._gbufs, report)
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


__all__ = ["PhaseJob", "TileContext", "LocalExecutor", "Assembler", "make_job", "t0_files", "run_phase",
           "commit", "bake", "TASKS"]
