"""The bake: the paper's Alg. 1 for every mesh of a stage.

For each mesh: lightmap UVs (``uv.py``, where the stage has none packed for
this resolution), a UV-space G-buffer of world positions and normals
(``gbuffer.py``), then for every covered texel ``samples`` cosine-weighted
rays against every mesh of the scene (``raytrace.py``), the transfer
``T(ω) = V(ω)·max(0, n·ω)`` projected on real SH with ``bands`` bands
(``sh.py``), dilation, and one OpenEXR texture (``textures.py``) referenced
from a new overlay layer (``layer.py``, ``schema.py``).

Estimator (DESIGN.md): the unshadowed clamped cosine is a control variate,

    T_i = c_i(n) − (π/N) Σ_s (1 − V(ω_s)) y_i(ω_s),   ω_s ~ cos θ / π,

where ``c_i(n)`` are the closed-form clamped-cosine coefficients rotated to
the texel's normal. It is exact where nothing occludes and only occluded rays
need SH evaluation. A texel whose rays are mostly occluded uses the plain
estimator ``T_i = (π/N) Σ_s V(ω_s) y_i(ω_s)`` over its visible rays instead:
both are unbiased, they differ by the pattern's quadrature error of the
unshadowed cosine (independent of V), and SH evaluation never exceeds half the
rays.

Determinism: each texel's rays depend on ``(seed, prim path, texel index)``
alone (``sampling.py``); tiles are fixed runs of :data:`TILE_TEXELS` covered
texels; results do not depend on ``jobs``, shards or workers.

Input hashes (``prt:bake:inputHash``, what :mod:`prtusd.inspect` and
:mod:`prtusd.check` recompute): a mesh's T0 hash covers its own geometry
(points, topology, shading normals, world transform: all in
:func:`mesh_geometry_hash`), its transfer UVs, the hashed settings, the
scene's ray offset ε (:func:`prtusd.raytrace.ray_epsilon`: it moves every
ray origin), and the geometry of **every other mesh whose box its rays can
reach** (:mod:`prtusd.reach`). A mesh that cannot be reached does not enter
the hash, so moving it leaves the texture fresh — and a moved mesh that
enters or leaves the reach changes the set, so the hash changes then. The
scene-level part lives in an :class:`OcclusionIndex`, built once per scene.

The stage-level pipeline (incremental decisions, shards, backends) is
:mod:`prtusd.plan` and :mod:`prtusd.pipeline`; :func:`bake_stage` is its
front door.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import gbuffer, layer, reach, sampling, schema, sh, textures
from . import scene as scenemod
from . import uv as uvmod
from .progress import Reporter, ensure
from .raytrace import Tracer, ray_epsilon
from .scene import Mesh, Scene

#: Covered texels per work item. Fixed: results never depend on it.
TILE_TEXELS = 256
#: Dilation rings around every chart (the paper uses 3).
DILATE_TEXELS = 3
#: Name of the UV primvar prtusd authors (without ``primvars:``).
UV_PRIMVAR = "prtUV"
#: Estimator identifier, part of the input hash.
ESTIMATOR = "cv-cosine-hammersley-v1"


@dataclass
class BakeSettings:
    """What a bake is asked for (DESIGN.md's defaults).

    ``jobs`` (threads, or local Dask workers) and ``bounces`` do not change a
    texture's bytes and are left out of :meth:`hashed`; ``bounces`` decides
    whether T1 exists at all.
    """

    resolution: int = 1024
    samples: int = 256
    bands: int = 5
    precision: str = "half"
    seed: int = 0
    jobs: int = 0
    time: float | None = None
    bounces: int = 0

    def hashed(self) -> dict:
        """The settings that change a texture's content (not ``jobs``)."""
        return {"resolution": self.resolution, "samples": self.samples, "bands": self.bands,
                "precision": self.precision, "seed": self.seed, "time": self.time,
                "estimator": ESTIMATOR}

    def workers(self) -> int:
        return self.jobs if self.jobs > 0 else (os.cpu_count() or 1)


@dataclass
class MeshBake:
    """One mesh's work in a bake (only meshes that were traced are listed)."""

    path: str
    texture: str | None
    texels: int
    rays: int
    seconds: float
    uv_generated: bool
    input_hash: str


@dataclass
class BakeResult:
    """What a bake, shard or merge did; :meth:`summary` is the ``--json`` document.

    ``rebaked`` and ``kept`` hold one entry per texture (``{"prim", "texture":
    "transfer" | "interreflection", "reasons" | "state"}``); ``timings`` are
    seconds per phase; ``bytes`` what was written (``textureBytes``, the
    in-memory measure of DESIGN.md, and ``fileBytes`` on disk).
    """

    layer_path: str
    meshes: list[MeshBake] = field(default_factory=list)
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)
    backend: str = "local"
    rebaked: list[dict] = field(default_factory=list)
    kept: list[dict] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    bytes: dict[str, int] = field(default_factory=lambda: {"textureBytes": 0, "fileBytes": 0, "files": 0})
    shard: dict | None = None

    @property
    def rays(self) -> int:
        return sum(m.rays for m in self.meshes)

    @property
    def texels(self) -> int:
        return sum(m.texels for m in self.meshes)

    def summary(self) -> dict:
        doc = {"format": "prtusd.bake-result/1", "layer": self.layer_path, "backend": self.backend,
               "seconds": self.seconds, "rays": self.rays, "texels": self.texels,
               "rays_per_s": self.rays / self.seconds if self.seconds else 0.0,
               "meshes": [asdict(m) for m in self.meshes], "rebaked": self.rebaked, "kept": self.kept,
               "removed": self.removed, "timings": self.timings, "bytes": self.bytes,
               "warnings": self.warnings}
        if self.shard is not None:
            doc["shard"] = self.shard
        return doc

    def describe(self) -> str:
        rate = self.rays / self.seconds / 1e6 if self.seconds else 0.0
        if self.shard is not None and self.backend == "shard":
            head = (f"shard {self.shard['index']}/{self.shard['count']} ({self.shard['phase'] or 'nothing to bake'}): "
                    f"{self.shard['tiles']} tiles, {self.texels} texels, {self.rays} rays in {self.seconds:.1f} s "
                    f"-> {self.shard['folder']}")
            return head
        lines = [f"baked {len(self.rebaked)} textures ({len(self.meshes)} meshes), kept {len(self.kept)}, "
                 f"{self.texels} texels, {self.rays} rays in {self.seconds:.1f} s ({rate:.2f} Mrays/s) "
                 f"-> {self.layer_path}"]
        for item in self.rebaked:
            lines.append(f"  re-baked {item['prim']} {item['texture']}: {'; '.join(item['reasons'])}")
        return "\n".join(lines)


# ----------------------------------------------------------------- hashing

def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str(p.dtype).encode())
            h.update(str(p.shape).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b"\0")
    return h.hexdigest()


def mesh_geometry_hash(mesh: Mesh) -> str:
    """Hash of a mesh's world-space geometry and shading normals."""
    return _digest(mesh.path, mesh.points.astype(np.float64), mesh.face_vertex_indices.astype(np.int64),
                   mesh.triangles.astype(np.int64), mesh.normals.astype(np.float32))


def scene_geometry_hash(scene: Scene) -> str:
    """Hash of every mesh of the scene (all of them; T0 hashes use :class:`OcclusionIndex`)."""
    return _digest(*sorted(mesh_geometry_hash(m) for m in scene.meshes))


def uv_hash(uv: np.ndarray) -> str:
    """Hash of a mesh's transfer UVs (float32, as the G-buffer reads them)."""
    return _digest("uv", np.asarray(uv, np.float32))


def uv_inputs_hash(mesh: Mesh, resolution: int) -> str:
    """Hash of everything :func:`prtusd.uv.generate_uvs` reads: equal hashes give equal UVs."""
    return _digest("xatlas", mesh.points.astype(np.float64), mesh.face_vertex_counts.astype(np.int64),
                   mesh.face_vertex_indices.astype(np.int64), mesh.triangles.astype(np.int64),
                   mesh.tri_face.astype(np.int64), int(resolution), uvmod.default_padding(resolution))


class OcclusionIndex:
    """The scene-level inputs of T0 hashes: per mesh its geometry hash and box, the ray offset.

    Parameters
    ----------
    scene : Scene

    Attributes
    ----------
    paths : list of str
        Mesh paths in scene order.
    geometry : dict
        Path → :func:`mesh_geometry_hash`.
    bounds : (M, 2, 3) float64
        World boxes (:func:`prtusd.reach.mesh_bounds`).
    epsilon : float
        :func:`prtusd.raytrace.ray_epsilon`, what the tracer offsets rays by.
    margin : float
        The reach test's margin, ``REACH_MARGIN_OFFSETS · epsilon``.
    """

    def __init__(self, scene: Scene) -> None:
        self._meshes = {m.path: m for m in scene.meshes}
        self.paths = [m.path for m in scene.meshes]
        self.geometry = {m.path: mesh_geometry_hash(m) for m in scene.meshes}
        self.bounds = (np.stack([reach.mesh_bounds(m) for m in scene.meshes]) if scene.meshes
                       else np.zeros((0, 2, 3)))
        self.epsilon = float(ray_epsilon(scene))
        self.margin = reach.REACH_MARGIN_OFFSETS * self.epsilon
        self._reach: dict[str, list[str]] = {}

    def reach(self, mesh: Mesh) -> list[str]:
        """Paths of the other meshes (scene order) whose boxes ``mesh``'s rays can reach."""
        cached = self._meshes.get(mesh.path) is mesh
        if cached and mesh.path in self._reach:
            return self._reach[mesh.path]
        mask = reach.reach_mask(mesh, self.bounds, self.margin)
        found = [p for p, hit in zip(self.paths, mask) if hit and p != mesh.path]
        if cached:
            self._reach[mesh.path] = found
        return found


def occlusion_index(scene: Scene) -> OcclusionIndex:
    """:class:`OcclusionIndex` of ``scene``: build once, hash every mesh against it."""
    return OcclusionIndex(scene)


def transfer_input_hash(index: OcclusionIndex, mesh: Mesh, uv: np.ndarray, hashed_settings: dict) -> str:
    """What a mesh's T0 read: its geometry, its UVs, the settings, the ray offset and
    the geometry of every mesh its rays can reach (module docs)."""
    occluders = [index.geometry[p] for p in index.reach(mesh)]
    return _digest("T0", "reach-v1", mesh_geometry_hash(mesh), repr(index.epsilon), *occluders,
                   np.asarray(uv, np.float32), json.dumps(hashed_settings, sort_keys=True))


# ----------------------------------------------------------------- transfer

def transfer_tile(tracer: Tracer, positions: np.ndarray, geo_normals: np.ndarray, normals: np.ndarray,
                  texels: np.ndarray, samples: int, bands: int, seed: int, prim_key: int,
                  zonal: np.ndarray) -> np.ndarray:
    """T0 for a run of texels.

    Parameters
    ----------
    positions : (t, 3) float64 world positions of the texels' surface points.
    geo_normals, normals : (t, 3) geometric and shading normals (unit).
    texels : (t,) int64 texel indices (row-major), the RNG counter.
    zonal : (B,) clamped-cosine zonal coefficients.

    Returns
    -------
    (t, B²) float32 SH coefficients of V·max(0, n·ω).
    """
    n = np.asarray(normals, dtype=np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    coeffs = sh.rotate_zonal(zonal, n)                              # control variate, exact
    dirs = sampling.texel_directions(samples, seed, prim_key, texels, n).reshape(-1, 3)  # (t·N, 3)
    origins = np.repeat(tracer.offset(positions, geo_normals, n), samples, axis=0)
    occluded = tracer.occluded(origins, dirs).reshape(len(texels), samples)
    # Mostly occluded texels use the plain estimator over their visible rays
    # instead: it needs SH values of the fewer rays (at most half of them).
    plain = occluded.sum(axis=1) > samples // 2
    coeffs[plain] = 0.0
    chosen = np.flatnonzero(np.where(plain[:, None], ~occluded, occluded))
    if chosen.size:
        # float32 basis values (within 2e-6 of float64 at B = 5), float64 sums.
        y = sh.eval_basis(dirs[chosen], bands, dtype=np.float32)
        owner = chosen // samples
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        sums = np.add.reduceat(y, starts, axis=0, dtype=np.float64) * (np.pi / samples)
        texel = owner[starts]
        coeffs[texel] += np.where(plain[texel, None], sums, -sums)
    return coeffs.astype(np.float32)


def bake_transfer(tracer: Tracer, gbuf, settings: BakeSettings, prim_key: int, pool: ThreadPoolExecutor,
                  report: Reporter) -> tuple[np.ndarray, int]:
    """T0 texture (R, R, B²) float32 for one mesh's G-buffer (not dilated)."""
    res, k = gbuf.mask.shape[0], settings.bands ** 2
    flat = np.flatnonzero(gbuf.mask.ravel())
    pos = gbuf.position.reshape(-1, 3)[flat]
    nrm = gbuf.normal.reshape(-1, 3)[flat]
    geo = gbuf.geo_normal.reshape(-1, 3)[flat]
    zonal = sh.clamped_cosine_zonal(settings.bands)
    out = np.zeros((res * res, k), dtype=np.float32)

    def work(start: int) -> tuple[int, np.ndarray]:
        sl = slice(start, start + TILE_TEXELS)
        return start, transfer_tile(tracer, pos[sl], geo[sl], nrm[sl], flat[sl].astype(np.int64),
                                    settings.samples, settings.bands, settings.seed, prim_key, zonal)

    for start, coeffs in pool.map(work, range(0, len(flat), TILE_TEXELS)):
        out[flat[start:start + len(coeffs)]] = coeffs
        report.advance(len(coeffs), rays=len(coeffs) * settings.samples)
    return out.reshape(res, res, k), len(flat) * settings.samples


# ----------------------------------------------------------------- stage level

def texture_folder(layer_path: Path) -> Path:
    return layer_path.with_name(layer_path.stem + ".textures")


def texture_name(prim_path: str, kind: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_]+", "_", prim_path.strip("/")) or "root"
    return f"{stem}.{kind}.exr"


@dataclass
class MeshUV:
    uv: np.ndarray          # (C, 2) float32 per corner
    generated: bool         # True: new, to be authored in the overlay
    resolution: int         # what it was packed for
    padding: int


def _existing_uv(stage, mesh: Mesh, resolution: int) -> MeshUV | None:
    """The mesh's prtusd UVs from the stage, if packed well enough for ``resolution``.

    UVs packed for N with p texels of padding keep p·R/N texels at R; they are
    reused when that is at least the padding a fresh packing for R would get.
    """

    prim = stage.GetPrimAtPath(mesh.path)
    info = schema.read_uv(prim) if prim else None
    if info is None or info.primvar not in mesh.primvars:
        return None
    values = np.asarray(mesh.primvars[info.primvar], dtype=np.float32)
    if values.shape != (len(mesh.face_vertex_indices), 2) or not np.isfinite(values).all():
        return None
    if info.padding * resolution / max(info.resolution, 1) < uvmod.default_padding(resolution):
        return None
    return MeshUV(values, False, info.resolution, info.padding)


def _mesh_uvs(stage, scene: Scene, resolution: int, report: Reporter) -> list[MeshUV]:

    out = []
    report.begin("uv", len(scene.meshes), "meshes")
    for mesh in scene.meshes:
        found = _existing_uv(stage, mesh, resolution)
        if found is None:
            res = uvmod.generate_uvs(mesh, resolution, report=report)
            found = MeshUV(res.uv, True, res.resolution, res.padding)
        out.append(found)
        report.advance(1)
    report.end()
    return out


def generate_uv_layer(stage_path: str, output: str, *, resolution: int = 1024, time=None,
                      report: Reporter | None = None):
    """``prtusd uv``: an overlay layer with lightmap UVs for every mesh lacking them."""

    report = ensure(report)
    out = Path(output)
    layer.check_output_path(stage_path, out)
    stage = scenemod.open_stage(stage_path)
    scene = scenemod.read_scene(stage, time=time, report=report)
    uvs = _mesh_uvs(stage, scene, resolution, report)
    overlay = layer.create_overlay(stage_path, out)
    count = 0
    for mesh, muv in zip(scene.meshes, uvs):
        if muv.generated:
            _author_uv(overlay, mesh, muv)
            count += 1
    overlay.save()

    @dataclass
    class UVLayerResult:
        layer_path: str
        meshes: int

    return UVLayerResult(str(out), count)


def _author_uv(overlay, mesh: Mesh, muv: MeshUV) -> None:

    # The layer's authoring helpers turn instanceable off above instance proxies.
    layer.author_uv_primvar(overlay, mesh.path, UV_PRIMVAR, muv.uv, resolution=muv.resolution,
                            padding=muv.padding)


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
        :mod:`prtusd.distributed`.
    retries : int
        Dask retries per failed task.

    Returns
    -------
    BakeResult
        What was re-baked and why, what was kept, timings, rays, bytes.

    Notes
    -----
    Where OUT exists, only textures whose input hash changed are re-baked
    (:mod:`prtusd.plan`); kept textures are not rewritten. The layer, the new
    textures and the bake record appear together (temporary names, renamed
    at the end). T1 reads every mesh's T0, so it runs once all T0 exist.
    """
    from . import pipeline

    return pipeline.bake(stage_path, output, settings, report=report, force=force, prims=prims,
                         scheduler=scheduler, retries=retries)


def _finish_texture(path: Path, coeffs: np.ndarray, mask: np.ndarray, settings: BakeSettings, kind: str,
                    prim: str, report: Reporter) -> tuple[np.ndarray, str]:
    """Dilate and write one texture; returns it as stored (what the renderer
    and the T1 pass read: rounded to half where stored as half) and its precision."""

    coeffs, _ = gbuffer.dilate(coeffs, mask, texels=DILATE_TEXELS)
    precision = _write_texture(path, coeffs, settings, kind, prim, report)
    return (coeffs.astype(np.float16).astype(np.float32) if precision == "half" else coeffs), precision


def _write_texture(path: Path, data: np.ndarray, settings: BakeSettings, kind: str, prim: str,
                   report: Reporter) -> str:
    """Write one SH texture; half that would overflow is stored as float (warned)."""

    precision = settings.precision
    if precision == "half" and textures.needs_float(data):
        report.warn(f"{prim}: {kind} values exceed the half-float range; stored as 32-bit float")
        precision = "float"
    textures.write_sh_texture_to(path, data, bands=settings.bands, kind=kind, precision=precision)
    return precision
