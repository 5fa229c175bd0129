"""Frames of a sequence: which T0 judgements one frame can carry over from the previous one.

A render of ``--frames`` judges every baked prim at every frame's time
code. Between two frames only the time-varying prims move, so
:class:`prtusd.store.provenance.StageInputs` built with the previous
frame's inputs and the set of meshes whose geometry changed (``changed``:
points, transform, normals, primvars or per-face materials differ) re-judges only what those
can affect, and keeps the previous frame's :class:`Freshness` for the rest
(with the new time in it). What a judgement depended on is remembered as
:func:`dependencies`:

- an asset-scope record (judged in its asset alone, not kept by a
  stage-scope bake): the asset and the prim's UVs in the set. It is carried
  while those UVs are the same arrays' values (the asset stage is read at
  the frame's time; an asset whose own prims vary over time is re-judged);
- any other record: the meshes within its reach. It is carried when its own
  mesh did not change, no mesh in that reach changed, and none of the
  changed meshes is within its reach now (:func:`reaches_any`, the same
  half-space rule on just those meshes, :class:`prtusd.store.framereach.FrameReach`).

So a static prim whose reach no moving prim enters is hashed once for the
whole sequence; a prim whose reach a moving prim is in is judged afresh on
that frame, exactly as without carrying. Texture files are assumed not to
change between the frames of one sequence (any authored edit, noticed by
the renderer, starts without carrying).
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from prtusd.store.assetinputs import asset_is_static, baked_of, is_asset_scope, kept_by_stage
from prtusd.store.framereach import FrameReach

#: :func:`dependencies` of an asset-scope record: its asset (and the prim's UVs, kept beside it).
ASSET = "asset"


def same_geometry(a, b) -> bool:
    """Whether two reads of one mesh give the same geometry, frame, primvars and per-face materials (what T0
    reads: the materials decide which faces are cut)."""
    if a is b:
        return True
    arrays = ("points", "local_to_world", "face_vertex_indices", "triangles", "normals", "face_material")
    if any(not np.array_equal(getattr(a, n), getattr(b, n)) for n in arrays):
        return False
    return a.primvars.keys() == b.primvars.keys() and all(np.array_equal(a.primvars[k], b.primvars[k])
                                                          for k in a.primvars)


def reaches_any(mesh, others) -> bool:
    """Whether ``mesh``'s rays can reach any of the meshes ``others`` (the half-space rule in its frame)."""
    others = [o for o in others if o is not None and o.path != mesh.path]
    return bool(others) and bool(FrameReach(SimpleNamespace(meshes=[mesh, *others])).reach(mesh))


def dependencies(inputs, path: str, record, time) -> tuple | None:
    """What ``path``'s T0 judgement at ``time`` depended on (module docs); None: carry nothing."""
    mesh = inputs.mesh(path, time)
    if mesh is None:
        return None
    found = baked_of(inputs, path) if is_asset_scope(record) else None
    if found is not None and not kept_by_stage(found):
        uv = mesh.primvars.get(record.uv_primvar)
        return (ASSET, uv) if uv is not None and asset_is_static(found[1]) else None
    return (frozenset(inputs.index(time).reach(mesh)), None)


def carried_freshness(previous_inputs, inputs, path: str, record, time, changed: set[str]):
    """The previous frame's T0 judgement of ``path`` (``previous_inputs``' remembered one) when it holds at
    ``time`` (:func:`carried`), with the new time in it; None: judge afresh."""
    last = previous_inputs._carry.get((path, record)) if previous_inputs is not None else None
    if last is None or last[1] is None or not carried(last[1], inputs, path, record, time, changed):
        return None
    inputs._carry[path, record] = last
    return replace(last[0], when="the default time" if time is None else f"time {time:g}")


def carried(previous, inputs, path: str, record, time, changed: set[str]) -> bool:
    """Whether the judgement ``previous`` remembered (:func:`dependencies`) holds at ``time`` too."""
    deps, uv = previous
    mesh = inputs.mesh(path, time)
    if mesh is None:
        return False
    if deps == ASSET:
        now = mesh.primvars.get(record.uv_primvar)
        return now is not None and np.array_equal(now, uv)
    if mesh.path in changed or path in changed or deps & changed:
        return False
    return not reaches_any(mesh, [inputs.mesh(p, time) for p in changed])

