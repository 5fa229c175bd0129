"""Texture sizes of a bake's prims: forced, kept, or chosen from area and density under the budget.

:func:`assign_resolutions` sets every prim's ``resolution`` (docs/conventions.md,
"Per-prim decisions"): a prim that is not selected keeps the size OUT
holds; a selected prim gets ``--resolution`` when it is forced, else, of
world area A with charts covering a fraction f of the UV square,
``R = nice(d·√(A/f))`` (:func:`prtusd.bake.choices.choose_resolutions`), d the
texel density (default 1024 texels across the scene's diagonal) scaled down
until the selected prims fit ``budget_mb`` at :func:`bytes_per_texel` (every
coefficient the bake may keep, T1 included) after the kept prims' bytes.
When nothing the sizes depend on changed since OUT's bake
(:func:`same_as_before`) the previous sizes are kept as they are.

f comes from the UVs the prim has (:func:`uv_fractions`: its own, the
stage's, the previous bake's), else :data:`DEFAULT_UV_FRACTION` until xatlas
has packed it. :func:`refine_resolutions` then chooses again with the
coverage the packed charts really have (a fixed padding in texels makes
small atlases cover less) for up to :data:`REFINE_ROUNDS` rounds, re-packing
the prims whose size changed; a prim that alternates between two sizes is
settled (:func:`settle`) on the smallest size giving
:data:`SETTLE_SHARE` of the density asked. Each choice is recorded with its
figures and reason in the prim's ``resolution`` decision; the UVs
themselves are :mod:`prtusd.bake.uvs`'.
"""

from __future__ import annotations

import json

import numpy as np

from prtusd.bake import choices, uvs
from prtusd.bake.settings import BakeSettings
from prtusd.bake.uvs import uv_for
from prtusd.bake.work import BakePlan, MeshWork
from prtusd.core.progress import Reporter
from prtusd.store import provenance

#: UV-space fraction a mesh's charts are assumed to cover before its UVs exist.
DEFAULT_UV_FRACTION = 0.6


def bytes_per_texel(settings: BakeSettings) -> int:
    """Budgeted bytes per texel: every coefficient the bake may keep (T1 too with bounces)."""
    per = 4 if settings.precision == "float" else 2
    return settings.trace_bands() ** 2 * per * (1 + 3 * int(settings.bounces))


def uv_fractions(plan: BakePlan, todo: list[MeshWork], old: dict) -> list[tuple[float, str]]:
    """(UV area fraction, where it comes from) per prim of ``todo``."""
    out = []
    for w in todo:
        uv = w.uv.uv if w.uv is not None else None
        source = "its UVs"
        if uv is None:
            packed = uvs.stage_uv(plan.stage, w.mesh)
            if packed is not None:
                uv, source = packed[1], "the stage's UVs"
            elif w.path in old and np.shape(old[w.path]) == (len(w.mesh.face_vertex_indices), 2):
                uv, source = old[w.path], "the previous bake's UVs"
        if uv is None:
            out.append((DEFAULT_UV_FRACTION, "assumed until its UVs exist"))
            continue
        frac = float(choices.uv_area_fraction(w.mesh, uv))
        out.append((frac if frac > 0 else DEFAULT_UV_FRACTION, source))
    return out


def assign_resolutions(plan: BakePlan, first: bool = False) -> None:
    """``w.resolution`` of every prim: forced, kept, or from area and texel density under the budget."""
    s = plan.settings
    for w in plan.work:
        if not w.selected and w.prev is not None:
            w.resolution = int(w.prev.uv_resolution)
    todo = [w for w in plan.work if w.selected]
    if s.resolution is not None:
        for w in todo:
            w.resolution = int(s.resolution)
            w.decisions["resolution"] = {"value": int(s.resolution), "reason": f"forced (--resolution {s.resolution})"}
        return
    if not todo:
        return
    if first and same_as_before(plan):
        # Nothing the sizes depend on changed: the previous bake's sizes (the search below is not
        # guaranteed to land on the same size twice from a different start, so do not start it).
        plan.sizes_kept = True
        for w in todo:
            w.resolution = int(w.prev.uv_resolution)
            try:
                before = json.loads(w.prev.record.get("decisions") or "{}").get("resolution")
            except ValueError:
                before = None
            w.decisions["resolution"] = before or {"value": w.resolution, "reason": "as the previous bake chose"}
        return
    old = plan.old_uvs
    per_texel = bytes_per_texel(s)
    kept = sum(int(w.resolution) ** 2 * per_texel for w in plan.work if not w.selected and w.prev is not None)
    budget = max(0.0, s.budget_mb * 1e6 - kept)
    density = s.texel_density if s.texel_density else choices.default_texel_density(plan.scene)
    areas = [float(choices.mesh_world_area(w.mesh)) for w in todo]
    fracs = uv_fractions(plan, todo, old)
    chosen = choices.choose_resolutions(areas, [f for f, _ in fracs], density, budget_bytes=budget,
                                        bytes_per_texel=per_texel)
    origin = f"{density:.4g} texels per unit" + ("" if s.texel_density else " (derived from the scene's size)")
    for w, area, (frac, source), ch in zip(todo, areas, fracs, chosen):
        w.resolution = max(int(ch.resolution), plan.min_size.get(w.g, 0))
        w.decisions["resolution"] = {"value": int(w.resolution), "density": float(ch.density),
                                     "requested": float(density), "area": area, "uvFraction": frac,
                                     "reason": f"{ch.reason}; area {area:.4g}, UV coverage {frac:.0%} ({source}), "
                                               f"asked {origin}, budget {s.budget_mb:g} MB"}


#: Rounds of choosing a size again with the UV coverage measured at the last one.
REFINE_ROUNDS = 4


def refine_resolutions(plan: BakePlan, report: Reporter) -> None:
    """Choose again with the UV coverage the charts really have; re-pack the prims whose size changed.

    Charts keep a fixed padding in texels, so a small atlas covers less of its
    square than a large one: the coverage measured at a first guess is
    biased at small sizes. A few rounds settle it (a prim that still
    alternates between two sizes keeps the larger, which gives at least the
    asked density); the last round's sizes are final and its UVs packed for
    them.
    """
    if plan.sizes_kept:
        return
    old = plan.old_uvs
    seen: dict[int, set] = {w.g: {w.resolution} for w in plan.work if w.selected}
    for _ in range(REFINE_ROUNDS):
        before = {w.g: w.resolution for w in plan.work if w.selected}
        assign_resolutions(plan)
        changed = [w for w in plan.work if w.selected and w.resolution != before[w.g]]
        if not changed:
            return
        for w in changed:
            if w.resolution in seen[w.g]:           # back to a size it had: search between the two
                settle(plan, w, min(w.resolution, before[w.g]), max(w.resolution, before[w.g]), old, report)
                continue
            seen[w.g].add(w.resolution)
            uv_for(plan, w, old, report)


#: Share of the asked density a settled size must give: the nearest nice size (log scale,
#: neighbours 4:3 or 3:2 apart) is at most √1.5 ≈ 1.22 off, so 0.8 accepts what rounding gives.
SETTLE_SHARE = 0.8


def settle(plan: BakePlan, w: MeshWork, lo: int, hi: int, old: dict, report: Reporter) -> None:
    """The smallest nice size in [lo, hi] whose packed charts give :data:`SETTLE_SHARE` of the density asked.

    For a prim whose size alternates between lo and hi: its coverage at lo
    asks for hi, its coverage at hi for lo. ``hi`` fitted the budget, so every
    size tried does.
    """
    entry = w.decisions["resolution"]
    want, area = float(entry["density"]), float(entry["area"])
    sizes = [int(r) for r in choices.nice_sizes(lo, hi) if lo <= r <= hi]
    for r in sizes:
        w.resolution = r
        uv_for(plan, w, old, report)
        frac = float(choices.uv_area_fraction(w.mesh, w.uv.uv)) if w.uv is not None else 0.0
        got = r * np.sqrt(frac / area) if area > 0 else float("inf")
        if got >= SETTLE_SHARE * want or r == sizes[-1]:
            entry.update(value=r, uvFraction=frac)
            entry["reason"] += (f"; settled on {r}x{r} ({got:.4g} texels per unit with its charts' coverage "
                                f"{frac:.0%} at that size: coverage grows with size, the padding being fixed)")
            return


def same_as_before(plan: BakePlan) -> bool:
    """OUT's record holds every prim of the scene, with the same geometry and settings (sizes aside)."""
    prev = plan.previous
    if prev is None or plan.prims or set(prev.prims) != {w.path for w in plan.work}:
        return False
    now = {k: v for k, v in plan.hashed.items() if k != "resolution"}
    for w in plan.work:
        rec = prev.prims[w.path]
        if rec.geometry != provenance.mesh_geometry_hash(w.mesh):
            return False
        try:
            then = json.loads(rec.record.get("settings") or "{}")
        except ValueError:
            return False
        if {k: v for k, v in then.items() if k != "resolution"} != now:
            return False
    return True
