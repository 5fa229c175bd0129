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

Per-prim decisions (issue 7), made by the :class:`Assembler` once a prim's
texels are all traced, each recorded with its reason in ``prt:bake:decisions``:

- **mode** — ``analytic`` (no texture) when no coefficient of any texel departs
  from the unshadowed clamped cosine by more than the sampling tolerance:
  nothing occludes the prim, the renderer evaluates it from the normal, and it
  gets no T1 (no secondary hit can light it);
- **bands** — unless forced, the fewest B ≤ ``max_bands`` whose truncation
  error (:func:`prtusd.adaptive.choose_bands`, with the bake-time light and the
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
from .plan import BAKE, KINDS, NONE, BakePlan, Tile, build_plan, new_record, output_record, record_path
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
    resolutions : list of int
        Per mesh, its texture size (0: not baked).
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
    resolutions: list = None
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
        self._zonal = sh.clamped_cosine_zonal(self.settings.trace_bands())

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
                                                       int(self.job.resolutions[g]))
                gbuf = self._gbufs[g]
                flat = np.flatnonzero(gbuf.mask.ravel())
                self._texels[g] = (flat.astype(np.int64), gbuf.position.reshape(-1, 3)[flat],
                                   gbuf.geo_normal.reshape(-1, 3)[flat], gbuf.normal.reshape(-1, 3)[flat])
            return self._texels[g]

    def surfaces(self) -> ir.SecondarySurfaces:
        """The T1 pass's secondary surfaces, from the T0 files of the job (built once)."""
        with self._lock:
            if self._surfaces is None:
                bands = self.settings.trace_bands()
                k = bands * bands
                tex, uvs = [], []
                for g, path in enumerate(self.job.t0_files):
                    if path is None:
                        tex.append(None)
                        uvs.append(None)
                        continue
                    data = textures.read_sh_texture(path, expect_kind="transfer").data
                    # Per-prim band counts: fewer bands are zero (what the prim's texture says), more are cut.
                    fitted = np.zeros(data.shape[:2] + (k,), np.float32)
                    n = min(k, data.shape[2])
                    fitted[..., :n] = data[..., :n]
                    tex.append(fitted)
                    uvs.append(self.job.uvs[g])
                self._surfaces = ir.SecondarySurfaces(self.scene, tex, uvs,
                                                      ir.unit_light(self.scene.dome, bands),
                                                      bands, self._report)
            return self._surfaces

    def compute(self, tile: Tile) -> np.ndarray:
        """The tile's coefficients: (count, k) float32 for T0, (count, k, 3) for T1."""
        flat, pos, geo, nrm = self._tile_inputs(tile.mesh)
        sl = slice(tile.start, tile.start + tile.count)
        s = self.settings
        key = sampling.string_key(self.scene.meshes[tile.mesh].path)
        if tile.kind == "transfer":
            return bk.transfer_tile(self.tracer, pos[sl], geo[sl], nrm[sl], flat[sl], s.samples, s.trace_bands(),
                                    s.seed, key, self._zonal, tolerance=s.tolerance or None)
        return ir.interreflection_tile(self.tracer, self.surfaces(), pos[sl], geo[sl], nrm[sl], flat[sl],
                                       s.samples, s.seed, key)


def make_job(plan: BakePlan, kind: str, t0_files: list | None = None) -> PhaseJob:
    """The :class:`PhaseJob` of a plan's phase (no context)."""
    return PhaseJob(kind=kind, key=plan.plan_hash(kind), stage_path=plan.stage_path, time=plan.settings.time,
                    settings=asdict(plan.settings), uvs=[w.uv.uv if w.uv is not None else None for w in plan.work],
                    t0_files=t0_files, fingerprint=plan.fingerprint(), paths=[w.path for w in plan.work],
                    resolutions=[int(w.resolution) if w.uv is not None else 0 for w in plan.work],
                    token=uuid.uuid4().hex)


def t0_files(plan: BakePlan, written: dict) -> list:
    """Per mesh, the T0 EXR the T1 phase reads: this run's temporary file, or the kept one."""
    out = []
    for w in plan.work:
        if (w.g, "transfer") in written:
            temp = written[(w.g, "transfer")]["temp"]
            out.append(str(temp) if temp is not None else None)      # analytic: unshadowed
        elif w.kept_analytic():
            out.append(None)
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
    """Tiles → one texture per mesh → decided, dilated, written to its temporary name (module docs).

    Once a mesh's last tile is in, the writer thread decides what the texture
    needs (:func:`decide_transfer`, :func:`decide_interreflection`: bands,
    analytic or not, precision, a T1 that changes nothing dropped) and writes
    it. ``written[(mesh, kind)]`` receives ``{"temp" (None: no file),
    "mode", "bands", "precision", "decisions", "fileBytes", "textureBytes",
    "rays"}``.
    """

    def __init__(self, plan: BakePlan, kind: str, tiles: list[Tile], outputs: OutputSet,
                 writer: ThreadPoolExecutor, written: dict, report: Reporter) -> None:
        self.plan, self.kind, self.outputs, self.writer, self.written = plan, kind, outputs, writer, written
        self.report = report
        b = plan.settings.trace_bands()
        self._k = b * b
        self._columns = self._k + b + 1 if kind == "transfer" else self._k
        self._images: dict[int, np.ndarray] = {}
        self._left: dict[int, int] = {w.g: 0 for w in plan.baking(kind)}
        for tile in tiles:
            self._left[tile.mesh] += 1
        self._futures = []
        self._lights = None
        for g, left in self._left.items():
            if left == 0:                  # no covered texel: an empty texture all the same
                self._finish(g)

    def _image(self, g: int) -> np.ndarray:
        if g not in self._images:
            r = self.plan.work[g].resolution
            shape = (r * r, self._columns) if self.kind == "transfer" else (r * r, self._k, 3)
            self._images[g] = np.zeros(shape, dtype=np.float32)
        return self._images[g]

    def add(self, tile: Tile, data: np.ndarray) -> None:
        flat = self.plan.covered(tile.mesh)
        self._image(tile.mesh)[flat[tile.start:tile.start + tile.count]] = data
        self._left[tile.mesh] -= 1
        if self._left[tile.mesh] == 0:
            self._finish(tile.mesh)

    def _finish(self, g: int) -> None:
        img = self._image(g)
        self._images.pop(g, None)
        self._futures.append(self.writer.submit(self._write, g, img))

    def _write(self, g: int, img: np.ndarray) -> None:
        plan, w = self.plan, self.plan.work[g]
        light = bake_light(plan)
        if self.kind == "transfer":
            got = decide_transfer(plan, w, img, light)
        else:
            got = decide_interreflection(plan, w, img, light, self._prim_bands(w))
        data = got.pop("data")
        got["temp"] = None
        got["fileBytes"] = got["textureBytes"] = 0
        if data is not None:
            temp = self.outputs.temp(plan.texture_path(w.path, self.kind))
            r = w.resolution
            data = data.reshape((r, r) + data.shape[1:])
            got["precision"], why = store_texture(temp, data, plan.gbuffer(g).mask, got["bands"], self.kind,
                                                  plan.settings.precision, w.path, self.report)
            got["decisions"].setdefault("precision" if self.kind == "transfer" else "interreflectionPrecision",
                                        {"value": got["precision"], "reason": why})
            channels = int(np.prod(data.shape[2:]))
            got["temp"] = temp
            got["fileBytes"] = os.path.getsize(temp)
            got["textureBytes"] = textures.texture_bytes(r, r, channels, got["precision"])
        self.written[(g, self.kind)] = got

    def _prim_bands(self, w) -> int:
        """The band count of ``w``'s T0 (decided in this run, or as OUT keeps it)."""
        got = self.written.get((w.g, "transfer"))
        if got is not None:
            return int(got["bands"])
        return int(w.prev.record["bands"]) if w.prev is not None else self.plan.settings.trace_bands()

    def close(self) -> None:
        """Wait for every texture; raises what a write raised."""
        left = [self.plan.work[g].path for g, n in self._left.items() if n > 0]
        if left:
            raise PrtError(f"{self.kind} tiles missing for {', '.join(left)}")
        for fut in self._futures:
            fut.result()


# ----------------------------------------------------------------- per-prim decisions

def bake_light(plan: BakePlan) -> dict:
    """The light the decisions assume (the stage's dome at bake time), once per plan.

    ``{"sh": (k, 3) world-space SH at the trace bands, scale applied, "unit": the same without the
    dome's scale (what T1 is stored against), "description": dict}``.
    """
    cached = plan.light
    if cached is None:
        from . import adaptive

        dome = plan.scene.dome
        cached = {"sh": adaptive.light_sh(dome, plan.settings.trace_bands()),
                  "unit": ir.unit_light(dome, plan.settings.trace_bands()),
                  "description": adaptive.light_description(dome)}
        plan.light = cached
    return cached


def _band_weights(plan: BakePlan, w, light: dict) -> np.ndarray:
    """Per band, the largest weight among the materials ``w`` is bound to (:func:`prtusd.adaptive.band_weights`)."""
    from . import adaptive

    b = plan.settings.trace_bands()
    mats = plan.scene.materials
    used = np.unique(np.asarray(w.mesh.face_material)) if len(w.mesh.face_material) else np.array([-1])
    weights = [adaptive.band_weights(mats[int(i)] if 0 <= int(i) < len(mats) else None, light["sh"], b)
               for i in used]
    return np.max(np.stack(weights), axis=0)


def decide_transfer(plan: BakePlan, w, img: np.ndarray, light: dict) -> dict:
    """Mode, bands and samples of one prim's T0 from its traced texels (``img``: (R², k + B + 1)).

    Returns ``{"mode", "bands", "precision", "decisions", "rays", "data"}``
    with ``data`` the (R², bands²) coefficients to store, None when analytic.
    """
    from . import adaptive

    s = plan.settings
    b = s.trace_bands()
    coeffs, noise, rays = adaptive.split_tile(img, b)
    covered = plan.covered(w.g)
    cov_coeffs, cov_noise, cov_rays = coeffs[covered], noise[covered], rays[covered]
    decisions = {}
    mean = float(cov_rays.mean()) if len(covered) else 0.0
    total = int(cov_rays.sum())
    saved = 1.0 - mean / s.samples if s.samples else 0.0
    if s.tolerance:
        reason = (f"{mean:.1f} rays per texel on average (cap {s.samples}): texels stop once every coefficient's "
                  f"standard error is under {s.tolerance:g}; {saved:.0%} of the cap's rays saved")
    else:
        reason = f"fixed: {s.samples} rays per texel (--tolerance 0)"
    decisions["samples"] = {"value": round(mean, 3), "cap": int(s.samples), "tolerance": float(s.tolerance),
                            "saved": round(saved, 4), "rays": total, "reason": reason}
    mode = "texture"
    if s.analytic and len(covered):
        normals = plan.gbuffer(w.g).normal.reshape(-1, 3)[covered]
        dev = float(adaptive.unshadowed_deviation(cov_coeffs, normals, b))
        limit = analytic_tolerance(s)
        if dev <= limit:
            mode = "analytic"
            decisions["mode"] = {"value": mode, "deviation": dev, "tolerance": limit,
                                 "reason": f"nothing occludes it: its transfer is the unshadowed clamped cosine "
                                           f"within {dev:.2g} ≤ {limit:g} everywhere; no texture, the renderer "
                                           "evaluates it from the normal"}
        else:
            decisions["mode"] = {"value": mode, "deviation": dev, "tolerance": limit,
                                 "reason": f"occluded: its transfer departs from the unshadowed cosine by up to "
                                           f"{dev:.3g} (> {limit:g})"}
    else:
        decisions["mode"] = {"value": mode, "reason": "analytic prims off (--no-analytic)" if not s.analytic
                             else "no covered texel"}
    if s.bands:
        bands = int(s.bands)
        decisions["bands"] = {"value": bands, "light": light["description"], "reason": f"forced (--bands {bands})"}
    elif not len(covered):
        bands = 1
        decisions["bands"] = {"value": bands, "light": light["description"], "reason": "no covered texel"}
    else:
        choice = adaptive.choose_bands(cov_coeffs, cov_noise, _band_weights(plan, w, light), target=s.band_error,
                                       max_bands=b)
        bands = int(choice.bands)
        decisions["bands"] = {"value": bands, "max": b, "target": float(s.band_error),
                              "light": light["description"], "reason": choice.reason}
        below = choice.errors.get(bands - 1)
        if bands == b and below is not None and below > s.band_error:
            # At the cap: the bands beyond it were not traced, so its own error is not measured.
            decisions["bands"].update(capped=True, errorBelowCap=float(below))
        else:
            decisions["bands"]["error"] = float(choice.error)
    data = None if mode == "analytic" else np.ascontiguousarray(coeffs[:, :bands * bands])
    return {"mode": mode, "bands": bands, "precision": "half" if s.precision == "auto" else s.precision,
            "decisions": decisions, "rays": total, "data": data}


#: Largest coefficient deviation from the unshadowed cosine an analytic prim may have when
#: sampling is fixed (``tolerance`` 0): about what one occluded ray in 256 moves T_00 by (0.0035).
ANALYTIC_TOLERANCE = 0.005


def analytic_tolerance(settings: bk.BakeSettings) -> float:
    """Largest coefficient deviation from the unshadowed cosine an analytic prim may have."""
    return float(settings.tolerance) if settings.tolerance else ANALYTIC_TOLERANCE


def decide_interreflection(plan: BakePlan, w, img: np.ndarray, light: dict, bands: int) -> dict:
    """One prim's T1 cut to its T0's bands, or dropped when its light changes nothing (``data`` None)."""
    from . import adaptive

    s = plan.settings
    k = bands * bands
    data = np.ascontiguousarray(img[:, :k])
    covered = plan.covered(w.g)
    # T1 is stored per unit light scale: measured against the unit light.
    share = float(adaptive.interreflection_share(data[covered], light["unit"][:k], bands)) if len(covered) else 0.0
    keep = share >= s.band_error or not s.analytic
    reason = (f"secondary light reaches {share:.2%} of the unshadowed direct light "
              f"({'≥' if share >= s.band_error else '<'} the {s.band_error:g} target)")
    if not keep:
        reason += ": it changes nothing, no texture"
    elif share < s.band_error:
        reason += "; kept (--no-analytic stores every texture)"
    decisions = {"interreflection": {"value": bool(keep), "share": share, "target": float(s.band_error),
                                     "reason": reason}}
    return {"mode": "texture", "bands": bands, "precision": "half" if s.precision == "auto" else s.precision,
            "decisions": decisions, "rays": int(len(covered)) * int(s.samples), "data": data if keep else None}


def store_texture(path, data: np.ndarray, mask: np.ndarray, bands: int, kind: str, mode: str, prim: str,
                  report: Reporter) -> tuple[str, str]:
    """Dilate and write one SH texture at the precision ``mode`` asks for; (precision, why)."""
    from . import adaptive, gbuffer

    data, _ = gbuffer.dilate(data, mask, texels=bk.DILATE_TEXELS)
    precision, why = adaptive.choose_precision(data, mask, mode)
    if precision == "half" and textures.needs_float(data):
        report.warn(f"{prim}: {kind} values exceed the half-float range; stored as 32-bit float")
        precision, why = "float", "half was asked but values exceed the half-float range"
    textures.write_sh_texture_to(path, data, bands=bands, kind=kind, precision=precision)
    return precision, why


def tile_rays(plan: BakePlan, tile: Tile, data: np.ndarray) -> int:
    """Rays a tile traced: T0 tiles count them per texel (adaptive sampling), T1 tiles use the cap."""
    if tile.kind == "transfer":
        return int(data[:, -1].sum())
    return tile.count * plan.settings.samples


def account(result: bk.BakeResult, plan: BakePlan, tile: Tile, seconds: float, rays: int) -> None:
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
    entry.rays += rays
    entry.seconds += seconds


def run_phase(plan: BakePlan, kind: str, tiles: list[Tile], executor, job: PhaseJob, sink, result: bk.BakeResult,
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
            if kind == "interreflection":
                drop_analytic_interreflection(plan, written)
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
