"""What a bake is asked for and what it did: :class:`BakeSettings`, :class:`BakeResult`, the fixed constants.

A bake is the paper's Alg. 1 for every mesh of a stage: lightmap UVs where
the stage has none packed for the resolution (:mod:`prtusd.bake.uvs`), a
UV-space G-buffer of world positions and normals
(:mod:`prtusd.geometry.gbuffer`), then for every covered texel ``samples``
cosine-weighted rays against every mesh of the scene
(:mod:`prtusd.geometry.raytrace`), the transfer ``T(ω) = V(ω)·max(0, n·ω)``
projected on real SH (:mod:`prtusd.bake.transfer` holds the estimator),
dilation, and one OpenEXR texture (:mod:`prtusd.store.textures`) referenced
from a new overlay layer (:mod:`prtusd.usd.overlay`, :mod:`prtusd.usd.schema`).
:func:`prtusd.bake.bake_stage` is the front door; :mod:`prtusd.bake.plan`
and :mod:`prtusd.bake.pipeline` run it.

This module holds the data those share:

- :class:`BakeSettings` — the options; :meth:`BakeSettings.hashed` is the
  part that changes a texture's bytes, which enters the input hashes
  (:mod:`prtusd.store.provenance` computes and checks every hash, including
  ``prt:bake:inputHash``); :meth:`BakeSettings.fixed` is the bake before
  per-prim decisions.
- :class:`BakeResult` and :class:`MeshBake` — what a bake, shard or merge
  did (re-baked, kept, removed, timings, rays, bytes, decisions);
  :meth:`BakeResult.summary` is the ``--json`` document (:data:`BAKE_FORMAT`,
  :data:`MERGE_FORMAT`) and
  :func:`describe_decisions` one line of a prim's decisions.
- :data:`TILE_TEXELS`, :data:`DILATE_TEXELS`, :data:`UV_PRIMVAR`.

Determinism: each texel's rays depend on ``(seed, prim content key, texel index)``
alone (:mod:`prtusd.shmath.sampling`); tiles are fixed runs of
:data:`TILE_TEXELS` covered texels; results do not depend on ``jobs``, shards
or workers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from prtusd.store.provenance import TRANSFER_ESTIMATOR

#: Covered texels per work item. Fixed: results never depend on it.
TILE_TEXELS = 256
#: Dilation rings around every chart (the paper uses 3).
DILATE_TEXELS = 3
#: Name of the UV primvar prtusd authors (without ``primvars:``).
UV_PRIMVAR = "prtUV"
#: ``format`` of the ``--json`` documents of ``bake`` (and ``bake --shard``) and of ``merge``.
BAKE_FORMAT = "prtusd.bake/1"
MERGE_FORMAT = "prtusd.merge/1"


@dataclass
class BakeSettings:
    """What a bake is asked for: fixed settings, or what to decide per prim (docs/conventions.md).

    ``None`` for ``resolution`` or ``bands`` means *decide per prim*
    (:mod:`prtusd.bake.choices`): the resolution from the prim's world-space area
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
    scope: str = "stage"           # "asset": :mod:`prtusd.bake.assetscope` (recorded, hashed only then)
    #: also author each baked prim's look as a preview-purpose material (:mod:`prtusd.bake.preview`);
    #: an output, not an input: not hashed
    preview: bool = False

    def hashed(self) -> dict:
        """The settings that change a texture's content (not ``jobs``)."""
        return {"resolution": self.resolution, "samples": self.samples, "bands": self.bands,
                "precision": self.precision, "seed": self.seed, "time": self.time,
                "estimator": TRANSFER_ESTIMATOR, "maxBands": self.max_bands, "texelDensity": self.texel_density,
                "budgetMB": self.budget_mb, "tolerance": self.tolerance, "bandError": self.band_error,
                "analytic": self.analytic, **({"scope": self.scope} if self.scope != "stage" else {})}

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

    def summary(self) -> dict:
        """This mesh in the ``--json`` document (camelCase keys)."""
        return {"path": self.path, "texture": self.texture, "texels": self.texels, "rays": self.rays,
                "seconds": self.seconds, "uvGenerated": self.uv_generated, "inputHash": self.input_hash}


@dataclass
class BakeResult:
    """What a bake, shard or merge did; :meth:`summary` is the ``--json`` document.

    ``rebaked`` and ``kept`` hold one entry per texture (``{"prim", "texture":
    "transfer" | "interreflection", "reasons" | "state"}``); ``timings`` are
    seconds per phase; ``bytes`` what was written (``textureBytes``, the
    in-memory measure of docs/conventions.md, and ``fileBytes`` on disk).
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
    #: instance prims whose ``instanceable`` the layer turned off (``openedInstances``)
    opened_instances: list[str] = field(default_factory=list)
    #: instance prims a stage-scope bake kept instanced (nothing else in reach; ``keptInstances``)
    kept_instances: list[str] = field(default_factory=list)

    @property
    def rays(self) -> int:
        return sum(m.rays for m in self.meshes)

    @property
    def texels(self) -> int:
        return sum(m.texels for m in self.meshes)

    def summary(self) -> dict:
        """The ``--json`` document of ``bake`` (:data:`BAKE_FORMAT`) or ``merge`` (:data:`MERGE_FORMAT`).

        Keys are camelCase; the keys of ``decisions`` are prim paths and those
        of ``timings`` phase names (data, not renamed).
        """
        doc = {"format": MERGE_FORMAT if self.backend == "merge" else BAKE_FORMAT,
               "layer": self.layer_path, "backend": self.backend,
               "seconds": self.seconds, "rays": self.rays, "texels": self.texels,
               "raysPerSecond": self.rays / self.seconds if self.seconds else 0.0,
               "meshes": [m.summary() for m in self.meshes], "rebaked": self.rebaked, "kept": self.kept,
               "removed": self.removed, "timings": self.timings, "bytes": self.bytes,
               "warnings": self.warnings, "decisions": self.decisions,
               "openedInstances": list(self.opened_instances), "keptInstances": list(self.kept_instances)}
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
