"""The bake: from a stage to transfer textures and the overlay layer that references them.

Modules, in the order a bake runs them:

- :mod:`.settings` — what a bake is asked for (:class:`BakeSettings`) and
  what it did (:class:`BakeResult`);
- :mod:`.work` — the plan's data (:class:`~prtusd.bake.work.BakePlan`, the
  per-mesh work, the tiles), which every module below reads;
- :mod:`.plan` — what OUT already holds, what to (re-)bake and why;
  :mod:`.sizing` (texture sizes under the budget) and :mod:`.uvs` (which
  UVs each prim gets) help it;
- :mod:`.transfer` and :mod:`.interreflection` — the kernels: T0 (SH of
  visibility × cosine per texel) and T1 (one bounce) for a tile of texels;
- :mod:`.choices` and :mod:`.decisions` — the per-prim policy (bands,
  analytic mode, precision, keeping T1) from the traced texels;
- :mod:`.executor`, :mod:`.distributed`, :mod:`.pipeline`, :mod:`.shard` —
  running the plan on threads, a Dask cluster or farm shards, assembling
  and committing the outputs;
- :mod:`.uvlayer` — ``prtusd uv``: the plan's UVs alone in an overlay.

It reads the stage through :mod:`prtusd.usd`, traces with
:mod:`prtusd.geometry`, and writes through :mod:`prtusd.store`.
"""

from __future__ import annotations

from prtusd.bake.assetscope import bake_stage_scope as bake_stage
from prtusd.bake.settings import BakeResult, BakeSettings, MeshBake
from prtusd.bake.uvlayer import uv_layer

__all__ = ["BakeResult", "BakeSettings", "MeshBake", "bake_stage", "uv_layer"]
