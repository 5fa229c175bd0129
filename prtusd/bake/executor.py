"""Running tiles: the job a phase sends, the context that computes a tile, and the assembler.

The pieces every backend shares, so that local threads, a Dask cluster and
farm shards give the same bytes:

- :class:`PhaseJob` — what the tiles of one phase need besides their own
  numbers (the stage path, time, settings, UVs and resolutions, for T1 the T0
  files, the plan's fingerprint); plain data a Dask worker receives
  (:func:`make_job`; :func:`t0_files` names the T0 each mesh's T1 reads).
- :class:`TileContext` — a scene, its tracer and the G-buffers: computes a
  tile (:func:`prtusd.bake.transfer.transfer_tile`,
  :func:`prtusd.bake.interreflection.interreflection_tile`) in this process
  or on a worker (:meth:`TileContext.open` opens the stage and refuses
  geometry other than what the client planned).
- :class:`LocalExecutor` — tiles on a thread pool (Embree releases the GIL);
  :class:`prtusd.bake.distributed.DaskExecutor` is the cluster twin. Both
  yield ``(tile, data, seconds)``; a tile's result depends on the tile alone
  (counter-based RNG, fixed tiles), never on where or in which order it ran.
- :class:`Assembler` — puts tiles into each mesh's texture and, once its last
  tile is in, decides and writes it in a writer thread
  (:mod:`prtusd.bake.decisions`) to a temporary name of the run's
  :class:`~prtusd.core.output.OutputSet`; :mod:`prtusd.bake.shard` feeds it
  shard parts.

The stage-level loop over phases and the commit are :mod:`prtusd.bake.pipeline`'s.
"""

from __future__ import annotations

import os
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from typing import Iterator

import numpy as np

from prtusd.bake import interreflection as ir
from prtusd.bake import normalmap, transfer
from prtusd.bake.decisions import (
    bake_light,
    decide_interreflection,
    decide_transfer,
    store_texture,
)
from prtusd.bake.settings import BakeSettings
from prtusd.bake.work import BakePlan, Tile
from prtusd.core.errors import PrtError
from prtusd.core.output import OutputSet
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry import gbuffer
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import lighting, zonal
from prtusd.store import provenance, textures
from prtusd.usd.stage import open_stage, read_scene

# ----------------------------------------------------------------- jobs and contexts

@dataclass
class PhaseJob:
    """Everything the tiles of one phase need (sent to Dask workers without ``context``).

    Attributes
    ----------
    kind : {"transfer", "interreflection"}
    key : str
        The plan hash of the phase (:meth:`prtusd.bake.work.BakePlan.plan_hash`).
    stage_path : str
        Absolute path of STAGE (workers open it from shared storage).
    time : float or None
    settings : dict
        :class:`prtusd.bake.BakeSettings` fields.
    uvs : list of ((C, 2) float32 or None)
        Per mesh, its transfer UVs (None: not baked, no texture).
    t0_files : list of (str or None), optional
        T1 phase: per mesh, the T0 EXR to read (None: unshadowed).
    back_files : list of (str or None), optional
        T1 phase: per mesh, its back-face T0 EXR (None: none; :func:`back_files`).
    fingerprint : str
        :meth:`prtusd.bake.work.BakePlan.fingerprint`: a worker that reads other
        geometry refuses to work.
    paths : list of str
        Mesh paths in scene order (for messages).
    resolutions : list of int
        Per mesh, its texture size (0: not baked).
    token : str
        Unique per job: workers cache their context under it.
    keys, epsilons : list, optional
        Per mesh, its ray RNG key (:func:`prtusd.store.provenance.content_key`) and ray
        offset (:meth:`prtusd.store.provenance.OcclusionIndex.ray_offset`; 0: not baked);
        recomputed from the scene where absent.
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
    keys: list = None
    epsilons: list = None
    context: "TileContext | None" = None
    back_files: list = None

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
        self.settings = BakeSettings(**job.settings)
        self.tracer = tracer if tracer is not None else Tracer(scene)
        self.gbuffers = dict(gbuffers or {})
        self._texels: dict[int, tuple] = {}
        self._surfaces = None
        self._backs: dict[int, bool] = {}
        self._tables: dict = {}
        self._report = ensure(report)
        self._lock = threading.Lock()
        self._zonal = zonal.clamped_cosine_zonal(self.settings.trace_bands())
        self.frames = [provenance.mesh_frame(m)[0] for m in scene.meshes]
        if job.keys is None or job.epsilons is None:
            index = provenance.OcclusionIndex(scene)
            self.keys = [provenance.content_key(m) for m in scene.meshes]
            self.epsilons = [index.ray_offset(m) if job.uvs[g] is not None else 0.0
                             for g, m in enumerate(scene.meshes)]
        else:
            self.keys, self.epsilons = list(job.keys), list(job.epsilons)

    @classmethod
    def open(cls, job: PhaseJob) -> "TileContext":
        """A worker's context: open STAGE at the job's time and check its geometry."""
        stage = open_stage(job.stage_path)
        scene = read_scene(stage, time=job.time)
        got = provenance.scene_fingerprint([m.path for m in scene.meshes],
                                           {m.path: provenance.mesh_geometry_hash(m) for m in scene.meshes})
        if got != job.fingerprint:
            raise PrtError(f"{job.stage_path} as this worker reads it differs from what the client planned "
                           "(is the stage on shared storage, and unchanged since the bake started?)")
        return cls(scene, job)

    def _tile_inputs(self, g: int) -> tuple:
        with self._lock:
            if g not in self._texels:
                if g not in self.gbuffers:
                    self.gbuffers[g] = gbuffer.rasterize(self.scene.meshes[g], self.job.uvs[g],
                                                       int(self.job.resolutions[g]))
                    normalmap.bend_normals(self.scene, self.scene.meshes[g], self.gbuffers[g], self._tables)
                gbuf = self.gbuffers[g]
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
                tex, uvs, frames, backs = [], [], [], []
                for g, path in enumerate(self.job.t0_files):
                    back = (self.job.back_files or [None] * len(self.job.t0_files))[g]
                    backs.append(None if back is None or path is None else
                                 _fit(textures.read_sh_texture(back, expect_kind="transfer").data, k))
                    if path is None:
                        tex.append(None)
                        uvs.append(None)
                        frames.append(None)
                        continue
                    got = textures.read_sh_texture(path, expect_kind="transfer")
                    data = got.data
                    # A kept texture baked before the object frame (an out-of-date OUT under --prim) is in
                    # world coordinates: light it unrotated.
                    frames.append(self.frames[g] if got.frame == "object" else np.eye(3))
                    # Per-prim band counts: fewer bands are zero (what the prim's texture says), more are cut.
                    fitted = np.zeros(data.shape[:2] + (k,), np.float32)
                    n = min(k, data.shape[2])
                    fitted[..., :n] = data[..., :n]
                    tex.append(fitted)
                    uvs.append(self.job.uvs[g])
                self._surfaces = ir.SecondarySurfaces(self.scene, tex, uvs,
                                                      lighting.light_coefficients(self.scene.lights, bands, unit=True),
                                                      bands, self._report,
                                                      frames=frames, back_textures=backs)
            return self._surfaces

    def back(self, g: int) -> bool:
        """Whether mesh ``g``'s T0 tiles carry its back side too (:func:`prtusd.bake.transfer.two_sided`)."""
        with self._lock:
            if g not in self._backs:
                self._backs[g] = transfer.two_sided(self.scene.meshes[g])
            return self._backs[g]

    def compute(self, tile: Tile) -> np.ndarray:
        """The tile's coefficients: (count, k + B + 1) float32 for T0 (twice that wide with a back side,
        :func:`prtusd.bake.transfer.transfer_tile_sides`), (count, k, 3) for T1."""
        flat, pos, geo, nrm = self._tile_inputs(tile.mesh)
        sl = slice(tile.start, tile.start + tile.count)
        s = self.settings
        g = tile.mesh
        key, frame, eps = self.keys[g], self.frames[g], self.epsilons[g]
        if tile.kind == "transfer":
            return transfer.transfer_tile_sides(self.tracer, pos[sl], geo[sl], nrm[sl], flat[sl], s.samples,
                                                s.trace_bands(), s.seed, key, self._zonal, back=self.back(g),
                                                tolerance=s.tolerance or None, frame=frame, epsilon=eps)
        return ir.interreflection_tile(self.tracer, self.surfaces(), pos[sl], geo[sl], nrm[sl], flat[sl],
                                       s.samples, s.seed, key, frame=frame, epsilon=eps)


def _fit(data: np.ndarray, k: int) -> np.ndarray:
    """A T0 texture's coefficients fitted to k: fewer are zero-padded, more cut."""
    fitted = np.zeros(data.shape[:2] + (k,), np.float32)
    n = min(k, data.shape[2])
    fitted[..., :n] = data[..., :n]
    return fitted


def make_job(plan: BakePlan, kind: str, t0_files: list | None = None, back: list | None = None) -> PhaseJob:
    """The :class:`PhaseJob` of a plan's phase (no context); ``back`` the back-face T0s (:func:`back_files`)."""
    return PhaseJob(kind=kind, key=plan.plan_hash(kind), stage_path=plan.stage_path, time=plan.settings.time,
                    settings=asdict(plan.settings), uvs=[w.uv.uv if w.uv is not None else None for w in plan.work],
                    t0_files=t0_files, fingerprint=plan.fingerprint(), paths=[w.path for w in plan.work],
                    resolutions=[int(w.resolution) if w.uv is not None else 0 for w in plan.work],
                    token=uuid.uuid4().hex,
                    keys=[provenance.content_key(w.mesh) for w in plan.work],
                    epsilons=[plan.index.ray_offset(w.mesh) if w.uv is not None else 0.0 for w in plan.work],
                    back_files=back)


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
            path = plan.kept_file(w, "transfer") or plan.texture_path(w.path, "transfer")
            if not path.is_file():
                raise PrtError(f"{w.path}: its kept transfer texture {path} is missing; re-bake it "
                               "(--prim or --force)")
            out.append(str(path))
        else:
            out.append(None)
    return out


def back_files(plan: BakePlan, written: dict) -> list:
    """Per mesh, the back-face T0 EXR the T1 phase reads: this run's temporary, the kept one, or None."""
    out = []
    for w in plan.work:
        got = written.get((w.g, "back"))
        kept = plan.kept_file(w, "back") if (w.g, "transfer") not in written else None
        out.append(str(got["temp"]) if got is not None else str(kept) if kept is not None and kept.is_file()
                   else None)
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
        #: wall seconds of the writer thread's steps (``decide``, ``dilate``, ``precision``, ``exr``)
        self.seconds: dict[str, float] = {}
        for g, left in self._left.items():
            if left == 0:                  # no covered texel: an empty texture all the same
                self._finish(g)

    def _image(self, g: int, rows: int | None = None) -> np.ndarray:
        """Mesh ``g``'s texture being filled; T1 tiles with the emitted term have ``rows`` k + 1."""
        if g not in self._images:
            r = self.plan.work[g].resolution
            sides = 2 if self.kind == "transfer" and self.plan.two_sided(self.plan.work[g]) else 1
            shape = (r * r, sides * self._columns) if self.kind == "transfer" else (r * r, rows or self._k, 3)
            self._images[g] = np.zeros(shape, dtype=np.float32)
        return self._images[g]

    def add(self, tile: Tile, data: np.ndarray) -> None:
        flat = self.plan.covered(tile.mesh)
        self._image(tile.mesh, data.shape[1] if data.ndim == 3 else None)[flat[tile.start:tile.start + tile.count]] = data
        self._left[tile.mesh] -= 1
        if self._left[tile.mesh] == 0:
            self._finish(tile.mesh)

    def _finish(self, g: int) -> None:
        img = self._image(g)
        self._images.pop(g, None)
        self._futures.append(self.writer.submit(self._write, g, img))

    def _write(self, g: int, img: np.ndarray) -> None:
        plan, w = self.plan, self.plan.work[g]
        t = time.perf_counter()
        light = bake_light(plan)
        back = emitted = None
        if self.kind == "interreflection" and img.shape[1] > self._k:      # the emitted term E (last row)
            img, emitted = img[:, :self._k], img[:, self._k:]
        if self.kind == "transfer":
            if img.shape[1] > self._columns:            # a two-sided mesh: the back side's T0 beside it
                img, back = img[:, :self._columns], img[:, self._columns:]
            got = decide_transfer(plan, w, img, light, analytic=back is None)
            rear = decide_transfer(plan, w, back, light, analytic=False) if back is not None else None
            if rear is not None and rear["bands"] > got["bands"]:     # the sides share bands: the larger
                bands = int(rear["bands"])
                got["bands"], got["data"] = bands, np.ascontiguousarray(
                    transfer.split_tile(img, plan.settings.trace_bands())[0][:, :bands * bands])
                got["decisions"]["bands"] = {**rear["decisions"]["bands"],
                                             "reason": f"the back faces' ({rear['decisions']['bands']['reason']})"}
        else:
            got = decide_interreflection(plan, w, img, light, self._prim_bands(w))
        self.seconds["decide"] = self.seconds.get("decide", 0.0) + time.perf_counter() - t
        data = got.pop("data")
        got["temp"] = None
        got["fileBytes"] = got["textureBytes"] = 0
        if data is not None:
            temp = self.outputs.temp(plan.texture_path(w.path, self.kind))
            r = w.resolution
            data = data.reshape((r, r) + data.shape[1:])
            got["precision"], why = store_texture(temp, data, plan.gbuffer(g).mask, got["bands"], self.kind,
                                                  plan.settings.precision, w.path, self.report, self.seconds)
            got["decisions"].setdefault("precision" if self.kind == "transfer" else "interreflectionPrecision",
                                        {"value": got["precision"], "reason": why})
            channels = int(np.prod(data.shape[2:]))
            got["temp"] = temp
            got["fileBytes"] = os.path.getsize(temp)
            got["textureBytes"] = textures.texture_bytes(r, r, channels, got["precision"])
        if back is not None:
            self._write_back(g, back, got)
        if emitted is not None and np.any(emitted[plan.covered(g)] != 0.0):
            self._write_emission(g, emitted, got)
        self.written[(g, self.kind)] = got

    def _write_emission(self, g: int, emitted: np.ndarray, t1: dict) -> None:
        """The emitted term E beside T1: a one-band interreflection-layout texture, ``written[(g, "emission")]``
        (:mod:`prtusd.bake.interreflection`, "Emitted term E")."""
        plan, w = self.plan, self.plan.work[g]
        r = w.resolution
        temp = self.outputs.temp(plan.texture_path(w.path, "emission"))
        precision, _ = store_texture(temp, emitted.reshape(r, r, 1, 3), plan.gbuffer(g).mask, 1, "interreflection",
                                     t1["precision"], w.path, self.report)
        self.written[(g, "emission")] = {"temp": temp, "mode": "texture", "bands": 1, "precision": precision,
                                         "decisions": {}, "rays": 0, "fileBytes": os.path.getsize(temp),
                                         "textureBytes": textures.texture_bytes(r, r, 3, precision)}

    def _write_back(self, g: int, back: np.ndarray, front: dict) -> None:
        """A two-sided mesh's back-face T0: the front's bands and precision, ``written[(g, "back")]``."""
        plan, w, r = self.plan, self.plan.work[g], self.plan.work[g].resolution
        coeffs, _, rays = transfer.split_tile(back, plan.settings.trace_bands())
        bands = int(front["bands"])
        data = np.ascontiguousarray(coeffs[:, :bands * bands]).reshape(r, r, bands * bands)
        temp = self.outputs.temp(plan.texture_path(w.path, "back"))
        precision, _ = store_texture(temp, data, plan.gbuffer(g).mask, bands, "transfer", front["precision"],
                                     w.path, self.report)
        self.written[(g, "back")] = {"temp": temp, "mode": "texture", "bands": bands, "precision": precision,
                                     "decisions": {}, "rays": int(rays[plan.covered(g)].sum()),
                                     "fileBytes": os.path.getsize(temp),
                                     "textureBytes": textures.texture_bytes(r, r, bands * bands, precision)}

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
