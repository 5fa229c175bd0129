"""Which transfer UVs each prim gets: packed UVs reused, else xatlas.

A prim's UVs (:class:`MeshUV`: one ``st`` per corner, whether this run
generated them, the resolution and padding they were packed for) come, in
order, from:

- the stage: prtusd UVs it already has (``prt:uvPrimvar`` of
  ``PrtTransferAPI``, :func:`stage_uv`), reused when packed well enough for
  the resolution asked (:func:`existing_uv`: UVs packed for N with p texels
  of padding keep p·R/N texels at R, at least what a fresh packing for R
  gets, :func:`prtusd.geometry.uv_atlas.default_padding`);
- the previous bake: UVs OUT's layer generated, reused when xatlas's inputs
  (points in the prim's own frame, topology, resolution:
  :func:`prtusd.store.provenance.uv_inputs_hash`) are unchanged, since
  xatlas is deterministic; xatlas runs on the prim-frame points, so moving
  or rotating a prim keeps its UVs;
- xatlas (:func:`prtusd.geometry.uv_atlas.generate_uvs`); a chosen (not
  forced) size too small for the charts grows to the next nice size until
  they fit (:func:`pack_uvs`).

A prim the bake does not select keeps the UVs OUT holds for it (its
generated ones from OUT's layer, :func:`kept_stage_uv` otherwise).
:func:`choose_uvs` and :func:`uv_for` do this for a plan;
:func:`author_uv` authors one prim's UVs as the faceVarying primvar
:data:`prtusd.bake.settings.UV_PRIMVAR` in an overlay; ``prtusd uv`` writes
the plan's UVs alone (:mod:`prtusd.bake.uvlayer`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from prtusd.bake import choices
from prtusd.bake.settings import UV_PRIMVAR
from prtusd.bake.work import BakePlan, MeshUV, MeshWork
from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter
from prtusd.geometry.uv_atlas import default_padding, generate_uvs
from prtusd.store import provenance
from prtusd.usd import schema
from prtusd.usd.mesh import Mesh
from prtusd.usd.overlay import author_uv_primvar

@dataclass
class UVLayerResult:
    """What ``prtusd uv`` wrote.

    Attributes
    ----------
    layer_path : str
    meshes : int
        Meshes that got new UVs (``len(generated)``).
    resolution : int
        Texels per side asked for every mesh; 0: per mesh, as a bake sizes it.
    generated, kept : list of str
        Mesh paths given new UVs, and those whose prtusd UVs on the stage
        were kept (packed well enough).
    opened_instances : list of str
        Instance prims the layer turned ``instanceable`` off on.
    resolutions : dict of str to int
        Per mesh (generated and kept), the texels per side its UVs are packed for.
    """

    layer_path: str
    meshes: int
    resolution: int = 0
    generated: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    opened_instances: list[str] = field(default_factory=list)
    resolutions: dict[str, int] = field(default_factory=dict)

    def summary(self) -> dict:
        """The ``--json`` document (``prtusd.uv/1``)."""
        return {"format": "prtusd.uv/1", "layer": self.layer_path, "resolution": self.resolution or None,
                "generated": list(self.generated), "kept": list(self.kept),
                "resolutions": dict(self.resolutions), "openedInstances": list(self.opened_instances)}

    def describe(self) -> str:
        """One line for the terminal."""
        kept = f", {len(self.kept)} kept their UVs" if self.kept else ""
        sizes = sorted({self.resolutions[p] for p in self.generated if p in self.resolutions})
        if self.resolution or len(sizes) == 1:
            size = self.resolution or sizes[0]
            at = f" at {size}x{size}"
        else:
            at = f" at {sizes[0]}..{sizes[-1]} texels per side" if sizes else ""
        return f"wrote {self.layer_path}: lightmap UVs for {len(self.generated)} mesh(es){at}{kept}"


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


def existing_uv(stage, mesh: Mesh, resolution: int) -> MeshUV | None:
    """The mesh's prtusd UVs from the stage, if packed well enough for ``resolution``.

    UVs packed for N with p texels of padding keep p·R/N texels at R; they are
    reused when that is at least the padding a fresh packing for R would get.
    """
    found = stage_uv(stage, mesh)
    if found is None:
        return None
    info, values = found
    if info.padding * resolution / max(info.resolution, 1) < default_padding(resolution):
        return None
    return MeshUV(values, False, info.resolution, info.padding)


def author_uv(overlay, mesh: Mesh, muv: MeshUV) -> None:
    """Author ``muv`` on ``mesh`` as :data:`prtusd.bake.settings.UV_PRIMVAR` (instances above it are opened)."""
    author_uv_primvar(overlay, mesh.path, UV_PRIMVAR, muv.uv, resolution=muv.resolution, padding=muv.padding)


def choose_uvs(plan: BakePlan, report: Reporter) -> None:
    """Stage UVs, else the previous bake's generated UVs where xatlas's inputs match, else xatlas."""
    todo = [w for w in plan.work if w.selected or w.prev is not None]
    report.begin("uv", len(todo), "meshes")
    for w in todo:
        uv_for(plan, w, plan.old_uvs, report)
        report.advance(1)
    report.end()


def uv_for(plan: BakePlan, w: MeshWork, old: dict, report: Reporter) -> None:
    """``w.uv`` for ``w.resolution`` (:func:`choose_uvs`)."""
    res = w.resolution
    corners = len(w.mesh.face_vertex_indices)
    reuse = old.get(w.path)
    usable = reuse is not None and reuse.shape == (corners, 2) and w.prev is not None and w.prev.uv_generated
    if not w.selected:
        # Kept as OUT holds it: its generated UVs from OUT's layer, or the stage's.
        if w.prev.uv_generated:
            w.uv = MeshUV(reuse, True, w.prev.uv_resolution, w.prev.uv_padding) if usable else None
            if w.uv is None:
                report.warn(f"{w.path}: its UVs in {plan.out.name} no longer fit the mesh; it is dropped "
                            "from the layer (bake it with --prim)")
        else:
            w.uv = kept_stage_uv(plan, w)
        return
    w.uv = existing_uv(plan.stage, w.mesh, res)
    if w.uv is None:
        w.uv_inputs = provenance.uv_inputs_hash(w.mesh, res)
        if (usable and w.prev.uv_inputs == w.uv_inputs and w.prev.uv_resolution == res
                and provenance.uv_hash(reuse) == w.prev.uv_hash):
            w.uv = MeshUV(reuse, True, w.prev.uv_resolution, w.prev.uv_padding)
        else:
            made = pack_uvs(plan, w, report)
            w.uv = MeshUV(made.uv, True, made.resolution, made.padding)


def pack_uvs(plan: BakePlan, w: MeshWork, report: Reporter):
    """xatlas at ``w.resolution``; a chosen (not forced) size too small for the charts grows until they fit."""
    local = replace(w.mesh, points=provenance.prim_points(w.mesh))    # its own frame: the UVs move with it
    while True:
        try:
            return generate_uvs(local, w.resolution, report=report)
        except PrtError:
            if plan.settings.resolution is not None or w.resolution >= 4096:
                raise
            bigger = next(int(r) for r in choices.nice_sizes(16, 4096) if r > w.resolution)
            if w.g not in plan.min_size:
                report.warn(f"{w.path}: its UV charts do not fit {w.resolution}x{w.resolution}; using "
                            f"{bigger}x{bigger} or more")
            plan.min_size[w.g] = bigger
            w.resolution = bigger
            w.uv_inputs = provenance.uv_inputs_hash(w.mesh, bigger)
            entry = w.decisions.get("resolution")
            if entry is not None:
                entry["value"] = bigger
                entry["reason"] += f"; grown to {bigger}x{bigger}: its charts do not fit a smaller atlas"


def kept_stage_uv(plan: BakePlan, w: MeshWork) -> MeshUV | None:
    """The UV primvar a kept prim's record names, as the stage has it now."""
    name = w.prev.record.get("uv_primvar")
    values = w.mesh.primvars.get(name) if name else None
    if values is None or values.shape != (len(w.mesh.face_vertex_indices), 2):
        return None
    return MeshUV(np.asarray(values, np.float32), False, w.prev.uv_resolution, w.prev.uv_padding)
