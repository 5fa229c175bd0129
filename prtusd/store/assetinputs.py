"""What an asset-scope record is judged against: its asset on its own, not the set around it.

A record whose ``prt:bake:settings`` say ``scope: asset`` was baked by
``prtusd bake --scope asset`` (:mod:`prtusd.bake.assetscope`) on the asset
alone. :func:`judged_inputs` gives
:func:`prtusd.store.provenance.transfer_freshness` the mesh at its path in
that asset stage (:func:`prtusd.usd.assetref.asset_layer`: the asset's
meshes in the asset's own frame, so its reach set is the asset itself) with
the UVs the set gives the prim (the generated UV primvar lives in the prt
layer), and that stage's occlusion index. Every other record, and a prim
that is in no asset any more, is judged in the stage as before.
"""

from __future__ import annotations

import dataclasses
import weakref

from pxr import Sdf, Usd

from prtusd.core.progress import SILENT
from prtusd.usd import schema
from prtusd.usd.assetref import KEPT_IN_STAGE, SCOPE_KEY, asset_layer, baked_asset
from prtusd.usd.stage import read_scene

#: scope value of an asset-scope record's settings.
ASSET_SCOPE = "asset"

# per StageInputs: (asset key, time) -> ({asset path: mesh}, occlusion index)
_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def is_asset_scope(record: schema.TransferRecord) -> bool:
    """True for a record of an asset-scope bake (``scope: asset`` in its settings)."""
    try:
        return record.settings_dict.get("scope") == ASSET_SCOPE
    except ValueError:
        return False


def _baked(inputs, prim: Usd.Prim):
    """:func:`prtusd.usd.assetref.baked_asset` of ``prim``, once per stage's inputs (a composition query per
    ancestor: both the judgement and the kept-instance watch ask it)."""
    cache = _CACHE.setdefault(inputs, {})
    key = ("baked", str(prim.GetPath()))
    if key not in cache:
        cache[key] = baked_asset(prim)
    return cache[key]


def baked_of(inputs, path: str):
    """(the prim an asset-scope record of ``path`` was baked in, its key), or None (:func:`_baked`)."""
    prim = inputs.stage.GetPrimAtPath(path)
    return _baked(inputs, prim) if prim else None


def kept_by_stage(found) -> bool:
    """Whether the asset prim of :func:`baked_of` is an instance a stage-scope bake kept (reach watched)."""
    return found is not None and found[0].GetCustomData().get(SCOPE_KEY) == KEPT_IN_STAGE


#: Transform ops that move an asset's root rigidly: time-varying, they change no frame-free hash inside it.
RIGID_OPS = ("xformOp:translate", "xformOp:rotate", "xformOp:orient")


def asset_is_static(key) -> bool:
    """Whether the asset ``key`` on its own has no attribute that may vary over time but its root's rigid
    transform ops (:data:`RIGID_OPS`), so judging a record in it gives the same answer at every time code."""
    stage = Usd.Stage.Open(asset_layer(key))
    root = stage.GetDefaultPrim()
    return not any(a.ValueMightBeTimeVarying() for p in stage.Traverse() for a in p.GetAttributes()
                   if not (p == root and a.GetName().startswith(RIGID_OPS)))


def judged_inputs(inputs, path: str, record: schema.TransferRecord, time: float | None, index_type) -> dict:
    """``mesh``, ``index`` (and ``uv`` for an asset-scope record) to judge ``path``'s record with.

    ``inputs`` is the :class:`prtusd.store.provenance.StageInputs` asking and
    ``index_type`` its :class:`~prtusd.store.provenance.OcclusionIndex` (passed in: this module is
    below provenance).
    """
    mesh = inputs.mesh(path, time)
    prim = inputs.stage.GetPrimAtPath(path) if is_asset_scope(record) else None
    found = _baked(inputs, prim) if prim else None
    if found is None:
        return {"mesh": mesh, "index": inputs.index(time)}
    top, key = found
    cache = _CACHE.setdefault(inputs, {})
    if (key, time) not in cache:
        scene = read_scene(Usd.Stage.Open(asset_layer(key)), time=time, report=SILENT)
        cache[key, time] = ({m.path: m for m in scene.meshes}, index_type(scene))
    meshes, index = cache[key, time]
    own = meshes.get(str(prim.GetPath().ReplacePrefix(top.GetPath(), Sdf.Path(key.own_root))))
    uv = mesh.primvars.get(record.uv_primvar) if mesh is not None else None
    return {"mesh": own, "index": index, "uv": uv}


def watch_kept_reach(inputs, path: str, record: schema.TransferRecord, time: float | None, judged):
    """``judged`` (a :class:`~prtusd.store.provenance.Freshness`), stale where ``path`` lies in an instance a
    stage-scope bake kept (``prt:scope = "stage"`` in the instance's customData) and a mesh outside the
    instance has come within reach of its rays since: that bake would open the instance now."""
    prim = inputs.stage.GetPrimAtPath(path) if is_asset_scope(record) and judged.state != "missing" else None
    found = _baked(inputs, prim) if prim else None
    if found is None or found[0].GetCustomData().get(SCOPE_KEY) != KEPT_IN_STAGE:
        return judged
    mesh = inputs.mesh(path, time)
    root = f"{found[0].GetPath()}/"
    seen = [p for p in inputs.index(time).reach(mesh) if not p.startswith(root)] if mesh is not None else []
    if not seen:
        return judged
    more = f" (and {len(seen) - 1} more)" if len(seen) > 1 else ""
    reason = (f"{seen[0]}{more} came within reach of instance {found[0].GetPath()}, which a stage-scope bake "
              "kept instanced (a re-bake opens it)")
    return dataclasses.replace(judged, state="stale", reasons=(*judged.reasons, reason), expected=None)
