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
import math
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
    """What a bake is asked for (DESIGN.md's defaults, issue 7's per-prim decisions).

    ``None`` for ``resolution`` or ``bands`` means *decide per prim*
    (:mod:`prtusd.adaptive`): the resolution from the prim's world-space area
    and ``texel_density`` (default: scene-derived) under ``budget_mb``; the
    bands as the fewest (≤ ``max_bands``) whose truncation error stays under
    ``band_error``. With ``tolerance`` > 0, ``samples`` is the cap of adaptive
    sampling, which stops a texel once its coefficients' standard error is
    under ``tolerance``; the default 0 gives every texel ``samples`` rays
    (measured in docs/memory.md: on the bundled stages adaptive sampling saves
    only the cheap rays, those that escape, and splitting a stratified set
    into rounds costs more time and error than it saves). ``analytic`` stores no texture that
    changes nothing: a prim nothing occludes goes without one, and a T1 whose
    light stays under ``band_error`` is dropped. ``precision="auto"`` stores half unless the
    values need float.

    ``jobs`` (threads, or local Dask workers) and ``bounces`` do not change a
    texture's bytes and are left out of :meth:`hashed`; ``bounces`` decides
    whether T1 exists at all.
    """

    resolution: int | None = None
    samples: int = 256
    bands: int | None = None
    precision: str = "auto"
    seed: int = 0
    jobs: int = 0
    time: float | None = None
    bounces: int = 0
    max_bands: int = 5
    texel_density: float | None = None
    budget_mb: float = 64.0
    tolerance: float = 0.0
    band_error: float = 0.01
    analytic: bool = True

    def hashed(self) -> dict:
        """The settings that change a texture's content (not ``jobs``)."""
        return {"resolution": self.resolution, "samples": self.samples, "bands": self.bands,
                "precision": self.precision, "seed": self.seed, "time": self.time,
                "estimator": ESTIMATOR, "maxBands": self.max_bands, "texelDensity": self.texel_density,
                "budgetMB": self.budget_mb, "tolerance": self.tolerance, "bandError": self.band_error,
                "analytic": self.analytic}

    @classmethod
    def fixed(cls, resolution: int = 1024, samples: int = 256, bands: int = 5, precision: str = "half",
              **kwargs) -> "BakeSettings":
        """The same texture for every prim: one size, one band count, ``samples`` rays per texel, a texture
        even where nothing occludes (the bake before per-prim decisions; what the comparisons measure)."""
        kwargs.setdefault("max_bands", bands)
        return cls(resolution=resolution, samples=samples, bands=bands, precision=precision, tolerance=0.0,
                   analytic=False, **kwargs)

    def trace_bands(self) -> int:
        """Bands the rays are projected on: the forced count, else the cap of the per-prim choice."""
        return int(self.bands) if self.bands else int(self.max_bands)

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
    decisions: dict = field(default_factory=dict)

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
               "warnings": self.warnings, "decisions": self.decisions}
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
        for prim, d in sorted(self.decisions.items()):
            lines.append(f"  {prim}: {describe_decisions(d)}")
        if self.decisions:
            lines.append(f"  texture memory {self.bytes.get('textureBytes', 0) / 1e6:.2f} MB")
        return "\n".join(lines)


def describe_decisions(d: dict) -> str:
    """One line for a prim's decisions (``prt:bake:decisions``)."""
    parts = []
    mode = d.get("mode", {}).get("value", "texture")
    if mode == "analytic":
        parts.append("analytic (no texture)")
    else:
        res = d.get("resolution", {}).get("value")
        parts.append(f"{res}x{res}" if res else "texture")
    if "bands" in d:
        parts.append(f"{d['bands']['value']} bands")
    if mode != "analytic" and "precision" in d:
        parts.append(d["precision"]["value"])
    if "samples" in d:
        smp = d["samples"]
        parts.append(f"{smp['value']:.0f} rays/texel (cap {smp['cap']}, {smp['saved']:.0%} saved)")
    if "interreflection" in d:
        parts.append("T1" if d["interreflection"]["value"] else "no T1")
    return ", ".join(parts)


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

#: π·|y_00|: how far a missed occluder of cos-weighted measure 1/n moves T_00, times n.
MISS_ERROR = float(np.sqrt(np.pi) / 2)


def first_round_samples(samples: int, tolerance: float) -> int:
    """Rays of adaptive sampling's first round: ``min(samples, max(16, ⌈MISS_ERROR/tolerance⌉))``.

    A texel whose first-round rays see no occluder has zero observed
    variance and stops, yet an occluder of cos-weighted measure under 1/n0
    can hide between n0 stratified rays, moving T_00 by up to
    ``MISS_ERROR/n0``: this n0 keeps that under the tolerance.
    """
    return int(min(samples, max(16, math.ceil(MISS_ERROR / tolerance))))


def transfer_tile(tracer: Tracer, positions: np.ndarray, geo_normals: np.ndarray, normals: np.ndarray,
                  texels: np.ndarray, samples: int, bands: int, seed: int, prim_key: int,
                  zonal: np.ndarray, *, tolerance: float | None = None,
                  min_samples: int | None = None) -> np.ndarray:
    r"""T0 for a run of texels, with its noise and ray count; fixed or adaptive sampling.

    Per texel the estimator (module docs) is the control variate
    ``T_i = c_i(n) − (π/N) Σ_s (1 − V_s) y_i(ω_s)`` or, where most of the
    first round's rays are occluded, the plain ``T_i = (π/N) Σ_s V_s y_i(ω_s)``.
    Both are ``a_i ± π·ḡ_i`` with ``g_s = y_i(ω_s)`` on the *chosen* rays
    (occluded ones for the control variate, visible ones for the plain
    estimator) and 0 elsewhere, so one pair of sums gives the estimate and
    its noise: the variance of the mean is

    .. math::

        \operatorname{Var}(\hat T_i) = \frac{\pi^2}{N}\,
        \frac{\sum_s g_s^2 - (\sum_s g_s)^2/N}{N - 1},

    the per-ray sample variance over N (i.i.d. rays; the rotated Hammersley
    sets are stratified, so this overestimates the true error: a
    conservative figure, about 12× the squared error of penumbra texels at
    64 rays; a half-occluded texel's T_00 has ``π·sqrt(1/(16π)/N)`` ≈ 0.028
    at N = 256, so tolerances under ≈ 0.03 send penumbras to the cap). Per band the squares need no sums: by the addition
    theorem ``Σ_m y_lm(ω)² = (2l+1)/(4π)``, so ``Σ_m Σ_s g_lm² = h·(2l+1)/(4π)``
    with h the texel's chosen rays; only the adaptive stopping rule, which
    needs each coefficient's variance, sums ``g²``. A texel whose chosen rays
    are none (nothing occludes a control-variate texel, nothing is visible
    to a plain one) has zero variance.

    Sampling
    --------
    ``tolerance`` None or 0 (fixed)
        Every texel traces exactly ``samples`` rays; the coefficients are
        bit-identical to the fixed-count implementation this replaced.
    ``tolerance > 0`` (adaptive, in rounds)
        Round 0 traces ``n0 = min_samples`` rays per texel (default
        :func:`first_round_samples`: ``min(samples, max(16, ⌈0.89/tolerance⌉))``,
        so that what round 0 can miss stays under the tolerance) and fixes each texel's
        estimator (the rule above, on round 0's rays). While a texel's
        largest standard error ``max_i sqrt(Var(T̂_i))`` is ≥ ``tolerance``
        and its count is under ``samples``, it gets round r + 1, which brings
        its cumulative count to ``min(n0·2^(r+1), samples)``. Each round is
        its own rotated Hammersley set keyed by :func:`round_key` (round 0
        uses ``prim_key`` itself, so round 0 alone is the fixed bake with
        ``n0`` samples); the rounds' Σg and Σg² add. A texel's result depends
        only on (seed, prim, texel index, its own convergence), never on the
        tile. Unoccluded control-variate texels and fully occluded plain ones
        have zero variance and stop after round 0. Zero *observed* variance is
        not zero error: an occluder (or gap) smaller than about one stratum
        (cos-weighted measure 1/n0) can be missed by all n0 rays, an error of
        up to about ``π·max|y_i|/n0`` (0.89/n0 on T_00); ``min_samples ≥
        0.89/tolerance`` bounds that by the tolerance.

    Parameters
    ----------
    positions : (t, 3) float64 world positions of the texels' surface points.
    geo_normals, normals : (t, 3) geometric and shading normals (unit).
    texels : (t,) int64 texel indices (row-major), the RNG counter.
    samples : int
        Rays per texel (fixed) or the cap (adaptive).
    zonal : (B,) clamped-cosine zonal coefficients.
    tolerance : float, optional
        Target standard error of every coefficient (adaptive when > 0).
    min_samples : int, optional
        Rays of round 0 (adaptive only), clipped to [1, samples].

    Returns
    -------
    (t, k + B + 1) float32, k = B²
        Columns ``[0:k]`` the SH coefficients of V·max(0, n·ω); ``[k:k+B]``
        per band l the noise power ``Σ_m Var(T̂_lm)``; ``k + B`` the rays
        traced. :func:`prtusd.adaptive.split_tile` splits it.
    """
    if tolerance is not None and not tolerance >= 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance!r}")
    n = np.asarray(normals, dtype=np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    coeffs = sh.rotate_zonal(zonal, n)                              # control variate, exact
    origins = tracer.offset(positions, geo_normals, n)
    t, k = len(texels), bands * bands
    s1 = np.zeros((t, k))
    hits = np.zeros(t, dtype=np.int64)
    if not tolerance:
        dirs, occluded = _trace_round(tracer, origins, n, texels, samples, seed, prim_key)
        # Mostly occluded texels use the plain estimator over their visible rays
        # instead: it needs SH values of the fewer rays (at most half of them).
        plain = occluded.sum(axis=1) > samples // 2
        coeffs[plain] = 0.0
        texel, g1, count, _ = _chosen_sums(dirs, np.where(plain[:, None], ~occluded, occluded), samples, bands)
        sums = g1 * (np.pi / samples)
        coeffs[texel] += np.where(plain[texel, None], sums, -sums)
        s1[texel], hits[texel] = g1, count
        rays = np.full(t, samples, dtype=np.int64)
    else:
        n0 = int(np.clip(first_round_samples(samples, tolerance) if min_samples is None else min_samples,
                         1, max(samples, 1)))
        s2 = np.zeros((t, k))
        rays = np.zeros(t, dtype=np.int64)
        plain = np.zeros(t, dtype=bool)
        active = np.arange(t)
        r = 0
        while active.size:
            total = min(n0 << r, samples)
            dirs, occluded = _trace_round(tracer, origins[active], n[active], texels[active],
                                          total - rays[active[0]], seed, round_key(prim_key, r))
            if r == 0:
                plain = occluded.sum(axis=1) > n0 // 2
            texel, g1, count, g2 = _chosen_sums(dirs, np.where(plain[active, None], ~occluded, occluded),
                                                occluded.shape[1], bands, squares=True)
            row = active[texel]
            s1[row] += g1
            s2[row] += g2
            hits[row] += count
            rays[active] = total
            if total >= samples:
                break
            var = _mean_variance(s1[active], s2[active], rays[active])
            active = active[var.max(axis=1) >= tolerance * tolerance]
            r += 1
        coeffs[plain] = 0.0
        texel = np.flatnonzero(hits)
        sums = s1[texel] * (np.pi / rays[texel])[:, None]
        coeffs[texel] += np.where(plain[texel, None], sums, -sums)
    noise = _band_noise(s1, hits, rays, bands)
    return np.concatenate([coeffs, noise, rays[:, None]], axis=1).astype(np.float32)


def round_key(prim_key: int, r: int) -> int:
    """The sampling key of adaptive round ``r``: ``prim_key`` for round 0, else
    ``mix64(mix64(prim_key) ^ r)`` (:func:`prtusd.sampling.mix64`): a distinct
    Cranley–Patterson rotation per round, the same on every tile and worker."""
    if r == 0:
        return int(prim_key)
    return int(sampling.mix64(sampling.mix64(np.uint64(prim_key & 0xFFFFFFFFFFFFFFFF)) ^ np.uint64(r)))


def _trace_round(tracer: Tracer, origins: np.ndarray, normals: np.ndarray, texels: np.ndarray, count: int,
                 seed: int, key: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` rays per texel: directions (t·count, 3) float32 and occlusion (t, count) bool."""
    dirs = sampling.texel_directions(count, seed, key, texels, normals).reshape(-1, 3)  # (t·N, 3)
    occluded = tracer.occluded(np.repeat(origins, count, axis=0), dirs).reshape(len(texels), count)
    return dirs, occluded


def _chosen_sums(dirs: np.ndarray, chosen_mask: np.ndarray, count: int, bands: int, squares: bool = False):
    """Per texel with chosen rays: its row, Σ y_i, the number of chosen rays, Σ y_i² (``squares``, else None).

    float32 basis values (within 2e-6 of float64 at B = 5), float64 sums of them.
    """
    chosen = np.flatnonzero(chosen_mask)
    if not chosen.size:
        k = bands * bands
        return np.zeros(0, dtype=np.int64), np.zeros((0, k)), np.zeros(0, dtype=np.int64), np.zeros((0, k))
    y = sh.eval_basis(dirs[chosen], bands, dtype=np.float32)
    owner = chosen // count
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    g1 = np.add.reduceat(y, starts, axis=0, dtype=np.float64)
    g2 = None
    if squares:  # for the stopping rule only: float32 sums (1e-5 relative) at half the cost
        np.multiply(y, y, out=y)
        g2 = np.add.reduceat(y, starts, axis=0).astype(np.float64)
    return owner[starts], g1, np.diff(np.r_[starts, len(owner)]), g2


def _mean_variance(s1: np.ndarray, s2: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Var(T̂_i) = π²/N · (Σg² − (Σg)²/N)/(N − 1), (t, k) float64 (0 where N ≤ 1)."""
    n = rays.astype(np.float64)[:, None]
    spread = np.maximum(s2 - s1 * s1 / np.maximum(n, 1.0), 0.0)
    return np.where(n > 1, (np.pi ** 2) * spread / (np.maximum(n - 1.0, 1.0) * n), 0.0)


def _band_noise(s1: np.ndarray, hits: np.ndarray, rays: np.ndarray, bands: int) -> np.ndarray:
    """(t, B) ν_l = Σ_m Var(T̂_lm), with Σ_m Σ_s g_lm² = hits·(2l+1)/(4π) (addition theorem)."""
    n = rays.astype(np.float64)[:, None]
    l = np.arange(bands)
    squares = hits.astype(np.float64)[:, None] * ((2 * l + 1) / (4.0 * np.pi))
    spread = np.maximum(squares - np.add.reduceat(s1 * s1, l ** 2, axis=1) / np.maximum(n, 1.0), 0.0)
    return np.where(n > 1, (np.pi ** 2) * spread / (np.maximum(n - 1.0, 1.0) * n), 0.0)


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


def stage_uv(stage, mesh: Mesh):
    """``(schema UV info, (C, 2) float32 values)`` of the packed prtusd UVs the stage gives
    ``mesh`` (one finite st per corner), or None."""
    prim = stage.GetPrimAtPath(mesh.path)
    info = schema.read_uv(prim) if prim else None
    if info is None or info.primvar not in mesh.primvars:
        return None
    values = np.asarray(mesh.primvars[info.primvar], dtype=np.float32)
    if values.shape != (len(mesh.face_vertex_indices), 2) or not np.isfinite(values).all():
        return None
    return info, values


def _existing_uv(stage, mesh: Mesh, resolution: int) -> MeshUV | None:
    """The mesh's prtusd UVs from the stage, if packed well enough for ``resolution``.

    UVs packed for N with p texels of padding keep p·R/N texels at R; they are
    reused when that is at least the padding a fresh packing for R would get.
    """

    found = stage_uv(stage, mesh)
    if found is None:
        return None
    info, values = found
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
