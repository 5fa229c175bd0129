"""Texture sizes of a bake's prims: forced, kept, or chosen from area and density under the budget.

:func:`assign_resolutions` sets every prim's ``resolution`` (docs/conventions.md,
"Per-prim decisions"): a prim that is not selected keeps the size OUT
holds; a selected prim gets ``--resolution`` when it is forced, else, of
world area A with charts covering a fraction f of the UV square,
``R = nice(d·√(A/f))`` (:func:`prtusd.bake.choices.choose_resolutions`), d the
texel density (``--texel-density``; else the one OUT's previous bake
derived, :func:`recorded_texel_density`; else 1024 texels across the
scene's diagonal) scaled down until the selected prims fit ``budget_mb`` at
:func:`bytes_per_texel` (every coefficient the bake may keep, T1 included)
after the kept prims' bytes. A prim none of whose own size inputs changed
since OUT's bake (:func:`size_unchanged`: other prims do not enter) keeps
the size OUT's record holds (:func:`recorded_size`), unless the budget
cannot hold the other prims beside the kept sizes: then every selected prim
is sized again together, and the reason says so.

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


def recorded_size(prev) -> int:
    """The size ``prev``'s textures were baked at: its hashed settings' ``resolution``.

    Not its UVs' ``uv_resolution``: stage UVs packed for 4096 serve a
    1536² texture, and their packing size is not the texture's.
    """
    try:
        size = json.loads(prev.record.get("settings") or "{}").get("resolution")
    except (ValueError, AttributeError):
        size = None
    return int(size) if size else int(prev.uv_resolution)


def _settings_of(prev) -> dict | None:
    try:
        then = json.loads(prev.record.get("settings") or "{}")
    except ValueError:
        return None
    return then if isinstance(then, dict) else None


def _decision_of(prev) -> dict | None:
    try:
        entry = json.loads(prev.record.get("decisions") or "{}").get("resolution")
    except (ValueError, AttributeError):
        return None
    return entry if isinstance(entry, dict) else None


def recorded_texel_density(plan: BakePlan) -> float | None:
    """The density OUT's previous bake derived (no ``--texel-density``), or None.

    Each prim's ``resolution`` decision holds the density it was asked
    (``requested``, before the budget's scale); the prims whose settings
    name no ``texelDensity`` were asked the derived one. The value most of
    them share (the larger on a tie) is taken.
    """
    prev = plan.previous
    if prev is None:
        return None
    seen: dict[float, int] = {}
    for rec in prev.prims.values():
        then, entry = _settings_of(rec), _decision_of(rec)
        if then is None or entry is None or then.get("texelDensity") is not None:
            continue
        d = entry.get("requested")
        if isinstance(d, (int, float)) and np.isfinite(d) and d > 0:
            seen[float(d)] = seen.get(float(d), 0) + 1
    if not seen:
        return None
    return max(seen, key=lambda d: (seen[d], d))


def size_unchanged(plan: BakePlan, w: MeshWork) -> bool:
    """Nothing ``w``'s size depends on changed since OUT's bake: its geometry hash (own frame,
    scale included), its UVs (the stage's, by hash, or generated by the bake both times) and the
    hashed settings but the resolution. Other prims, near or far, do not enter."""
    rec = w.prev
    if rec is None or w.path in plan.behind or rec.geometry != provenance.mesh_geometry_hash(w.mesh):
        return False
    entry = _decision_of(rec)
    if entry is None or "requested" not in entry:
        return False                     # a size --resolution forced is not a size the density chose
    then = _settings_of(rec)
    now = {k: v for k, v in plan.hashed.items() if k != "resolution"}
    if then is None or {k: v for k, v in then.items() if k != "resolution"} != now:
        return False
    packed = uvs.stage_uv(plan.stage, w.mesh)
    if rec.uv_generated:
        return packed is None
    return packed is not None and provenance.uv_hash(packed[1]) == rec.uv_hash


def assign_resolutions(plan: BakePlan, first: bool = False) -> None:
    """``w.resolution`` of every prim: forced, kept, or from area and texel density under the budget."""
    s = plan.settings
    for w in plan.work:
        if not w.selected and w.prev is not None:
            w.resolution = recorded_size(w.prev)
    todo = [w for w in plan.work if w.selected]
    if s.resolution is not None:
        for w in todo:
            w.resolution = int(s.resolution)
            w.decisions["resolution"] = {"value": int(s.resolution), "reason": f"forced (--resolution {s.resolution})"}
        return
    if not todo:
        return
    per_texel = bytes_per_texel(s)
    recalled = None if s.texel_density else recorded_texel_density(plan)
    density = s.texel_density or recalled or choices.default_texel_density(plan.scene)
    if first:
        for w in todo:
            if size_unchanged(plan, w):
                # The previous size as it is (the search below is not guaranteed to land on the same
                # size twice from a different start, so do not start it for this prim).
                w.resolution = recorded_size(w.prev)
                w.decisions["resolution"] = {**(_decision_of(w.prev) or {"value": w.resolution,
                                                                         "reason": "as the previous bake chose"}),
                                             "kept": True}
            else:
                w.decisions.pop("resolution", None)
    kept_here = [w for w in todo if (w.decisions.get("resolution") or {}).get("kept")]
    kept_g = {w.g for w in kept_here}
    rest = [w for w in todo if w.g not in kept_g]
    kept = sum(int(w.resolution) ** 2 * per_texel for w in plan.work
               if (not w.selected and w.prev is not None) or w.g in kept_g)
    if first and kept_here and kept > s.budget_mb * 1e6:
        # The kept sizes alone no longer fit (more bytes per texel: --bounces 1, float): size them again.
        for w in kept_here:
            w.decisions.pop("resolution", None)
        kept -= sum(int(w.resolution) ** 2 * per_texel for w in kept_here)
        note = (f"; re-sized: the {len(kept_here)} size(s) the previous bake chose need more than the budget "
                f"of {s.budget_mb:g} MB at {per_texel} bytes per texel")
        kept_here, rest = [], todo
    elif first and rest and kept_here:
        chosen = _choose(plan, rest, density, max(0.0, s.budget_mb * 1e6 - kept), per_texel)
        if any(ch.density < density * (1 - 1e-9) for _, _, ch in chosen):
            # The budget cannot hold the other prims at the density beside the kept sizes: a real
            # reason to re-size, and every selected prim is sized again together.
            for w in kept_here:
                w.decisions.pop("resolution", None)
            kept -= sum(int(w.resolution) ** 2 * per_texel for w in kept_here)
            note = (f"; re-sized with {len(kept_here)} prim(s) whose size could be kept: the budget of "
                    f"{s.budget_mb:g} MB cannot hold {len(rest)} new or changed prim(s) at "
                    f"{density:.4g} texels per unit beside them")
            kept_here, rest = [], todo
        else:
            note = ""
    else:
        note = ""
    plan.sizes_kept = not rest
    if not rest:
        return
    budget = max(0.0, s.budget_mb * 1e6 - kept)
    origin = f"{density:.4g} texels per unit" + ("" if s.texel_density else " (as OUT's previous bake derived it)"
                                                   if recalled else " (derived from the scene's size)")
    for w, (area, frac, source), ch in _choose(plan, rest, density, budget, per_texel):
        w.resolution = max(int(ch.resolution), plan.min_size.get(w.g, 0))
        why = note if first else (w.decisions.get("resolution") or {}).get("budgetNote", "")
        w.decisions["resolution"] = {"value": int(w.resolution), "density": float(ch.density),
                                     "requested": float(density), "area": area, "uvFraction": frac,
                                     "reason": f"{ch.reason}; area {area:.4g}, UV coverage {frac:.0%} ({source}), "
                                               f"asked {origin}, budget {s.budget_mb:g} MB{why}"}
        if why:
            w.decisions["resolution"]["budgetNote"] = why


def _choose(plan: BakePlan, todo: list[MeshWork], density: float, budget: float, per_texel: int) -> list:
    """``(w, (area, UV fraction, its source), ResolutionChoice)`` per prim of ``todo``."""
    areas = [float(choices.mesh_world_area(w.mesh)) for w in todo]
    fracs = uv_fractions(plan, todo, plan.old_uvs)
    chosen = choices.choose_resolutions(areas, [f for f, _ in fracs], density, budget_bytes=budget,
                                        bytes_per_texel=per_texel)
    return [(w, (a, f, src), ch) for w, a, (f, src), ch in zip(todo, areas, fracs, chosen)]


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
