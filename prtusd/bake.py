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
alone (``sampling.py``); tiles are fixed runs of covered texels; results do not
depend on ``jobs``.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import __version__, gbuffer, interreflection as ir, layer, sampling, schema, sh, textures
from . import scene as scenemod
from . import uv as uvmod
from .fsutil import OutputSet
from .progress import Reporter, ensure
from .raytrace import Tracer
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
    path: str
    texture: str | None
    texels: int
    rays: int
    seconds: float
    uv_generated: bool
    input_hash: str


@dataclass
class BakeResult:
    layer_path: str
    meshes: list[MeshBake] = field(default_factory=list)
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def rays(self) -> int:
        return sum(m.rays for m in self.meshes)

    @property
    def texels(self) -> int:
        return sum(m.texels for m in self.meshes)

    def summary(self) -> dict:
        return {"layer": self.layer_path, "seconds": self.seconds, "rays": self.rays, "texels": self.texels,
                "rays_per_s": self.rays / self.seconds if self.seconds else 0.0,
                "meshes": [asdict(m) for m in self.meshes], "warnings": self.warnings}

    def describe(self) -> str:
        rate = self.rays / self.seconds / 1e6 if self.seconds else 0.0
        return (f"baked {len(self.meshes)} meshes, {self.texels} texels, {self.rays} rays in "
                f"{self.seconds:.1f} s ({rate:.2f} Mrays/s) -> {self.layer_path}")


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
    """Hash of every mesh that can occlude (conservatively: all of them)."""
    return _digest(*sorted(mesh_geometry_hash(m) for m in scene.meshes))


def transfer_input_hash(scene_hash: str, mesh: Mesh, uv: np.ndarray, hashed_settings: dict) -> str:
    """What a mesh's T0 read: its geometry, every occluder, its UVs, the settings."""
    return _digest("T0", scene_hash, mesh_geometry_hash(mesh), np.asarray(uv, np.float32),
                   json.dumps(hashed_settings, sort_keys=True))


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


def bake_stage(stage_path: str, output: str, settings: BakeSettings, report: Reporter | None = None) -> BakeResult:
    """``prtusd bake``: UVs where missing, T0 for every mesh (and T1 with
    ``bounces=1``), as a new layer.

    The layer and its textures appear together (temporary names, renamed at the
    end); STAGE and its layers are never written. T1 reads every mesh's T0, so
    it runs as a second pass once all T0 textures exist.
    """


    report = ensure(report)
    t_start = time.perf_counter()
    out = Path(output)
    layer.check_output_path(stage_path, out)
    stage = scenemod.open_stage(stage_path)
    scene = scenemod.read_scene(stage, time=settings.time, report=report)
    uvs = _mesh_uvs(stage, scene, settings.resolution, report)

    tracer = Tracer(scene)
    scene_hash = scene_geometry_hash(scene)
    hashed = settings.hashed()
    result = BakeResult(layer_path=str(out), warnings=list(scene.warnings))

    gbufs = []
    report.begin("gbuffer", len(scene.meshes), "meshes")
    for mesh, muv in zip(scene.meshes, uvs):
        gbufs.append(gbuffer.rasterize(mesh, muv.uv, settings.resolution))
        report.advance(1)
    report.end()
    total_texels = sum(int(g.mask.sum()) for g in gbufs)

    folder = texture_folder(out)
    overlay = layer.create_overlay(stage_path, out)
    with OutputSet() as outputs, ThreadPoolExecutor(settings.workers()) as pool, \
            ThreadPoolExecutor(1) as writer:
        t0_hash, records, finishing = [], [], []
        report.begin("bake", total_texels, "texels")
        for mesh, muv, gbuf in zip(scene.meshes, uvs, gbufs):
            t_mesh = time.perf_counter()
            coeffs, rays = bake_transfer(tracer, gbuf, settings, sampling.string_key(mesh.path), pool, report)
            final = folder / texture_name(mesh.path, "transfer")
            # Dilation and the EXR write overlap the next mesh's rays.
            finishing.append(writer.submit(_finish_texture, outputs.temp(final), coeffs, gbuf.mask, settings,
                                           "transfer", mesh.path, report))
            in_hash = transfer_input_hash(scene_hash, mesh, muv.uv, hashed)
            t0_hash.append(in_hash)
            records.append(dict(file=f"./{folder.name}/{final.name}", bands=settings.bands,
                                uv_primvar=UV_PRIMVAR if muv.generated else _uv_name(stage, mesh),
                                samples=settings.samples, seed=settings.seed, input_hash=in_hash,
                                settings=json.dumps(hashed, sort_keys=True), version=__version__))
            result.meshes.append(MeshBake(mesh.path, str(final), int(gbuf.mask.sum()), rays,
                                          time.perf_counter() - t_mesh, muv.generated, in_hash))
        t0_tex = []
        for rec, fut in zip(records, finishing):
            stored, rec["precision"] = fut.result()
            t0_tex.append(stored)
        report.end()
        if settings.bounces:
            _bake_t1(scene, tracer, uvs, gbufs, t0_tex, t0_hash, records, result, settings, pool, outputs,
                     folder, total_texels, report)
        for mesh, muv, rec in zip(scene.meshes, uvs, records):
            if muv.generated:
                _author_uv(overlay, mesh, muv)

            layer.author_transfer(overlay, mesh.path, schema.TransferRecord(**rec))
        overlay.save_to(outputs.temp(out))
        outputs.commit()
    result.seconds = time.perf_counter() - t_start
    return result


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


def _bake_t1(scene, tracer, uvs, gbufs, t0_tex, t0_hash, records, result, settings, pool, outputs, folder,
             total_texels, report) -> None:
    """Second pass: the one-bounce inter-reflection texture of every mesh."""


    surfaces = ir.SecondarySurfaces(scene, t0_tex, [m.uv for m in uvs], ir.unit_light(scene.dome, settings.bands),
                                    settings.bands, report)
    light_h, mat_h = ir.light_distribution_hash(scene.dome), ir.materials_hash(scene)
    hashed = settings.hashed()
    report.begin("bounce", total_texels, "texels")
    for g, (mesh, gbuf) in enumerate(zip(scene.meshes, gbufs)):
        t_mesh = time.perf_counter()
        t1, rays = ir.bake_interreflection(tracer, surfaces, gbuf, settings, sampling.string_key(mesh.path),
                                           pool, report)
        final = folder / texture_name(mesh.path, "interreflection")
        _finish_texture(outputs.temp(final), t1, gbuf.mask, settings, "interreflection", mesh.path, report)
        records[g]["interreflection_file"] = f"./{folder.name}/{final.name}"
        records[g]["interreflection_input_hash"] = ir.interreflection_input_hash(t0_hash[g], t0_hash, light_h,
                                                                               mat_h, hashed)
        result.meshes[g].rays += rays
        result.meshes[g].seconds += time.perf_counter() - t_mesh
    report.end()


def _uv_name(stage, mesh: Mesh) -> str:

    return schema.read_uv(stage.GetPrimAtPath(mesh.path)).primvar
