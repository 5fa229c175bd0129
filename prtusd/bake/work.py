"""The plan's data: the work tiles, one mesh's share of the work, and :class:`BakePlan` itself.

:func:`prtusd.bake.plan.build_plan` fills a :class:`BakePlan`; the modules that
help it (:mod:`prtusd.bake.sizing`, :mod:`prtusd.bake.uvs`) and those that
run it (:mod:`prtusd.bake.decisions`, :mod:`prtusd.bake.executor`,
:mod:`prtusd.bake.pipeline`, :mod:`prtusd.bake.shard`) read and update it.
Every backend builds the same plan from the same inputs, so they agree on
every decision and every tile.

Decisions per texture are :data:`BAKE` (trace it), :data:`KEEP` (OUT holds it
and it is fresh, or the prim is not selected) and :data:`NONE` (no texture of
that kind). A :class:`Tile` is a run of :data:`prtusd.bake.settings.TILE_TEXELS`
covered texels of one mesh, in row-major order; its cost is ``texels ×
samples``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from prtusd.bake import normalmap, transfer
from prtusd.bake.settings import TILE_TEXELS, BakeSettings
from prtusd.core.progress import Reporter
from prtusd.geometry import gbuffer
from prtusd.store import provenance, record
from prtusd.store.record import KINDS, RECORD_FORMAT, BakeRecord, PrimRecord
from prtusd.usd.mesh import Mesh

#: Decisions.
BAKE, KEEP, NONE = "bake", "keep", "none"


@dataclass
class MeshUV:
    """The transfer UVs a mesh gets: per corner, whether the bake generated them, what they were packed for."""

    uv: np.ndarray          # (C, 2) float32 per corner
    generated: bool         # True: new, to be authored in the overlay
    resolution: int         # what it was packed for
    padding: int


@dataclass(frozen=True)
class Tile:
    """A run of covered texels of one mesh: ``flat[start:start + count]`` of its G-buffer."""

    kind: str
    mesh: int
    start: int
    count: int
    cost: float


@dataclass
class MeshWork:
    """One mesh of the scene and what the plan does with it."""

    g: int
    mesh: Mesh
    selected: bool
    prev: PrimRecord | None
    uv: MeshUV | None = None
    uv_inputs: str | None = None
    t0_hash: str | None = None
    t0: str = NONE
    t0_reasons: list[str] = field(default_factory=list)
    t1_hash: str | None = None
    t1: str = NONE
    t1_reasons: list[str] = field(default_factory=list)
    resolution: int = 0
    decisions: dict = field(default_factory=dict)

    @property
    def path(self) -> str:
        return self.mesh.path

    def t0_out_hash(self) -> str | None:
        """The T0 hash of the texture OUT will hold for this mesh (None: no T0)."""
        if self.t0 == BAKE or (self.t0 == KEEP and self.selected):
            return self.t0_hash
        if self.t0 == KEEP:
            return self.prev.record["input_hash"]
        return None

    def kept_analytic(self) -> bool:
        """OUT holds this prim's T0 as analytic (no texture) and keeps it."""
        return self.t0 == KEEP and self.prev is not None and self.prev.record.get("mode") == "analytic"


class BakePlan:
    """Decisions and tiles of one bake (module docs); built by :func:`build_plan`."""

    def __init__(self, stage_path: str, out: Path, settings: BakeSettings, force: bool,
                 prims: list[str] | None, resume: bool) -> None:
        self.stage_path = os.path.abspath(stage_path)
        self.out = Path(os.path.abspath(out))
        self.folder = record.texture_folder(self.out)
        self.settings = settings
        self.hashed = settings.hashed()
        self.force = force
        self.prims = sorted(set(prims)) if prims else None
        self.resume = resume
        self.stage = None
        self.scene = None
        self.index: provenance.OcclusionIndex | None = None
        self.previous: BakeRecord | None = None
        self.behind: set[str] = set()           # prims whose record entry is not what OUT's layer holds
        self.work: list[MeshWork] = []
        self.light_hash: str | None = None
        self.materials_hash: str | None = None
        self.timings: dict[str, float] = {}
        self.gbuffers: dict[int, gbuffer.GBuffer] = {}
        self._texels: dict[int, np.ndarray] = {}
        self.min_size: dict[int, int] = {}     # mesh → smallest size its charts were found to fit
        self.old_uvs: dict[str, np.ndarray] = {}  # generated UVs OUT's layer holds (read once)
        self.sizes_kept = False                  # sizes taken from OUT's record (nothing changed)
        self._two_sided: dict[int, bool] = {}
        self._tables: dict = {}                 # the scene's material table, once (bake/normalmap.py)
        self.report: Reporter | None = None
        self.light: dict | None = None           # the bake-time light of the decisions (pipeline.bake_light)

    # -- files
    def texture_path(self, path: str, kind: str) -> Path:
        """The staging name a texture's temporary is written beside (its content name comes at commit)."""
        return self.folder / record.texture_name(path, kind)

    def kept_file(self, w: "MeshWork", kind: str) -> Path | None:
        """The file OUT's bake record names for ``w``'s texture of ``kind`` (None: it names none)."""
        info = w.prev.files.get(kind) if w.prev is not None else None
        return self.out.parent / info["path"] if info else None

    # -- settings of one prim
    def prim_hashed(self, w: MeshWork) -> dict:
        """The hashed settings of ``w``'s textures: the bake's, with the prim's own resolution."""
        hashed = {**self.hashed, "resolution": int(w.resolution)}
        if self.two_sided(w):
            hashed["backFaces"] = True
        return hashed

    def two_sided(self, w: MeshWork) -> bool:
        """Whether ``w`` gets a back-face T0 (:func:`prtusd.bake.transfer.two_sided`, computed once)."""
        if w.g not in self._two_sided:
            self._two_sided[w.g] = transfer.two_sided(w.mesh)
        return self._two_sided[w.g]

    # -- G-buffers
    def gbuffer(self, g: int) -> gbuffer.GBuffer:
        if g not in self.gbuffers:
            w = self.work[g]
            self.gbuffers[g] = gbuffer.rasterize(w.mesh, w.uv.uv, w.resolution,
                                               report=self.report)
            normalmap.bend_normals(self.scene, w.mesh, self.gbuffers[g], self._tables)
        return self.gbuffers[g]

    def covered(self, g: int) -> np.ndarray:
        """(n,) int64 row-major indices of mesh g's covered texels."""
        if g not in self._texels:
            self._texels[g] = np.flatnonzero(self.gbuffer(g).mask.ravel()).astype(np.int64)
        return self._texels[g]

    # -- work
    def baking(self, kind: str) -> list[MeshWork]:
        return [w for w in self.work if (w.t0 if kind == "transfer" else w.t1) == BAKE]

    def tiles(self, kind: str) -> list[Tile]:
        """Every tile of a phase, in mesh then offset order (module docs)."""
        out = []
        for w in self.baking(kind):
            n = len(self.covered(w.g))
            for start in range(0, n, TILE_TEXELS):
                count = min(TILE_TEXELS, n - start)
                out.append(Tile(kind, w.g, start, count, float(count * self.settings.samples)))
        return out

    def first_phase(self) -> str | None:
        """The phase a shard runs now: T0 while any T0 is due, then T1; None when nothing is."""
        for kind in KINDS:
            if self.baking(kind):
                return kind
        return None

    def plan_hash(self, kind: str | None) -> str:
        """Identifies the work of a phase: shards and their merge must agree on it."""
        items = [(w.path, w.t0_hash if kind == "transfer" else w.t1_hash, int(w.resolution),
                  int(len(self.covered(w.g))))
                 for w in (self.baking(kind) if kind else [])]
        return provenance.digest("plan", RECORD_FORMAT, kind, TILE_TEXELS, json.dumps(self.hashed, sort_keys=True),
                          self.settings.bounces, self.prims, [w.t0 + w.t1 for w in self.work], items)

    def fingerprint(self) -> str:
        """Digest of the scene's meshes (paths and geometry), for workers to check what they read."""
        return self.index.fingerprint

    # -- reporting
    def decisions(self) -> tuple[list[dict], list[dict]]:
        """(re-baked, kept): one entry per texture, for the result and ``--json``."""
        rebaked, kept = [], []
        for w in self.work:
            for kind, action, reasons in (("transfer", w.t0, w.t0_reasons), ("interreflection", w.t1, w.t1_reasons)):
                if action == BAKE:
                    rebaked.append({"prim": w.path, "texture": kind, "reasons": list(reasons)})
                elif action == KEEP:
                    kept.append({"prim": w.path, "texture": kind,
                                 "state": "fresh" if w.selected else "not selected"})
        return rebaked, kept
