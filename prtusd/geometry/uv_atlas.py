"""Lightmap UVs with xatlas: one ``st`` value per face-vertex corner, packed for R × R.

:func:`generate_uvs` charts a mesh with xatlas, makes every source polygon
coherent (its triangles agree on their shared corners), and packs the charts
into one R × R atlas with enough padding for the bake's dilation.
:func:`prtusd.geometry.uv_verify.uv_overlap_fraction` and
:func:`prtusd.geometry.uv_verify.chart_separation` verify a result; the
fix-up of split polygons is :mod:`prtusd.geometry.uv_coherence`'s.

Conventions
-----------
- ``uv`` is (C, 2) float32, one value per corner of ``mesh.face_vertex_indices``,
  in [0, 1]², USD ``st``: (0, 0) is the lower-left of the image as viewed.
  A packed point (x, y) of xatlas's R × R texel grid becomes
  ``st = (x / R, 1 − y / R)``, so xatlas's texel (x, y) is texel
  (row y, column x) of :mod:`prtusd.geometry.gbuffer`: the packer pads in the very
  texels the bake rasterizes.
- **Padding** ``p`` is the minimum number of *empty* texels between the
  conservative footprints (every texel a triangle touches) of two charts.
  The default, :func:`default_padding`, is ``2 · DILATE_TEXELS`` = 6 at every
  resolution: dilation is counted in texels of the texture being baked, so
  the rule is a constant in texels. With 6 empty texels the 3 dilation rings
  grown from each side fill the gap without ever averaging texels of two
  charts, so every bilinear tap of a point inside a chart (it reads its
  texel and the 8-neighbours, i.e. ring 1) — and of any point up to 2.5
  texels outside the chart's footprint — reads that chart's texels only.
  UVs packed for N with padding p keep ``p·R/N`` texels at R.
- **Charting** runs on point-connected triangles (xatlas sees the mesh's
  points, so charts span polygons) in world space, normalized to the unit
  box for float32. xatlas's chart growth is quadratic in chart size, so the
  mesh is cut into spatially compact clusters of whole polygons
  (:data:`CLUSTER_TRIANGLES`) and the chart area is capped
  (:data:`CHART_TRIANGLES`); charts never cross a cluster boundary.
- **Coherent polygons**: xatlas takes triangles and may cut a polygon
  between charts (non-planar quads often are). Such a polygon moves whole
  into the chart of its largest triangle, which keeps its UVs; corners whose
  points that chart already holds keep those UVs; every other corner is
  *unfolded* across a shared edge: a triangle with two placed corners gets
  its third from its own 3D shape, on the side that keeps the chart's UV
  orientation (exact for planar polygons, isometric per triangle otherwise,
  never flipped). Corners no edge reaches get the largest triangle's affine
  map. A moved triangle that still flips, or that overlaps another polygon
  of its new chart at a shared point (separating-axis test), makes its
  polygon a chart of its own (a projection on its Newell plane). The charts
  are then re-packed together (``Atlas.add_uv_mesh``, one "material" per
  chart so none merge) and the result is verified: padding measured on the
  conservative footprints (re-packed with more xatlas padding if short),
  overlap as :func:`prtusd.geometry.uv_verify.uv_overlap_fraction` measures
  it (a warning if not 0).
- Degenerate triangles (zero area: xatlas leaves them out) take their UVs
  from their polygon, or collapse onto a UV their points already have;
  corners of faces with no triangles do likewise. No NaN is produced.
- Deterministic: the same mesh gives the same UVs (xatlas is deterministic
  for the same input and the clustering is a stable sort).
- **xatlas runs in a child process** (:mod:`prtusd.geometry.xatlas_client`):
  destroying an ``xatlas.Atlas`` can deadlock joining its worker threads,
  with the GIL held. The child never destroys one and ends with
  ``os._exit``; this process never loads xatlas. The results are the
  in-process ones bit for bit; a job that hangs or a child that dies raises
  RuntimeError instead of wedging the bake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry import gbuffer, xatlas_client
from prtusd.geometry.uv_coherence import fix_split_polygons, split_faces
from prtusd.geometry.uv_verify import (
    label_image,
    separation_of,
    triangle_areas,
    uv_keys,
)

DILATE_TEXELS = gbuffer.DILATE_TEXELS

CLUSTER_TRIANGLES = 4096
"""Most triangles per xatlas mesh: xatlas's chart growth and merging are
superlinear (a 100 k-triangle noisy sphere takes 35 s as one mesh and 3 s in
clusters of this size)."""

CHART_TRIANGLES = 256
"""Chart area cap, in average triangles (``max_chart_area = area · this / T``)."""

PASS1_TEXELS = 512 * 512
"""Size of the throw-away first packing (only its chart shapes are kept)."""

FILL_GUESS = 0.55
"""First guess of the fraction of the atlas the padded charts fill (xatlas's
packer reached 0.55–0.65 on the spheres and noisy meshes measured)."""

PACK_STEP = 1.15
"""Scale step of the packing search before the fit is bracketed."""

PACK_CONVERGED = 1.04
"""The scale search stops when the bracket (fits, does not fit) is this tight."""

PACK_TRIES = 6
"""Most packings tried while searching the largest scale that fits one atlas."""

MAX_SHRINKS = 20
"""Extra halvings of the scale tried while nothing fits (many tiny charts)."""

PADDING_RETRIES = 3
"""Extra xatlas padding steps tried when a packing misses the padding."""


def default_padding(resolution: int) -> int:
    """Empty texels between charts for an R × R bake: ``2 · DILATE_TEXELS`` (module docs)."""
    return 2 * DILATE_TEXELS


@dataclass
class UVResult:
    """Lightmap UVs of one mesh.

    Attributes
    ----------
    uv : (C, 2) float32
        One ``st`` per face-vertex corner, in [0, 1]².
    resolution : int
        R the charts are packed for.
    padding : int
        Empty texels guaranteed between charts at R (the request).
    charts : int
        Number of charts in the packed atlas.
    chart : (T,) int32
        Chart of each triangle (−1 for degenerate triangles left out).
    utilization : float
        Fraction of the R × R texels the charts cover (conservatively).
    split_polygons : int
        Polygons xatlas cut between charts, made coherent here.
    isolated_polygons : int
        Of those, the ones that became charts of their own.
    separation : int
        Measured minimum empty texels between charts (≥ ``padding``; capped
        at ``padding + 1``).
    overlap : float
        :func:`prtusd.geometry.uv_verify.uv_overlap_fraction` of the result
        (0 for a valid atlas).
    incoherent_polygons : int
        Polygons whose triangles still disagree on a corner's UV or chart
        after packing (0 for a valid atlas; the verification of the fix).
    """

    uv: np.ndarray
    resolution: int
    padding: int
    charts: int
    chart: np.ndarray
    utilization: float
    split_polygons: int
    isolated_polygons: int = 0
    separation: int = 0
    overlap: float = 0.0
    incoherent_polygons: int = 0


# --------------------------------------------------------------------------
# charting


def _clusters(centroid: np.ndarray, weight: np.ndarray, limit: int) -> list[np.ndarray]:
    """Split items (faces) into spatially compact groups of at most ``limit`` weight.

    Median splits along the longest axis (a k-d tree over face centroids,
    stable sorts: deterministic).
    """
    out = []
    stack = [np.arange(len(centroid))]
    while stack:
        ids = stack.pop()
        total = int(weight[ids].sum())
        if total <= limit or len(ids) <= 1:
            out.append(ids)
            continue
        c = centroid[ids]
        axis = int(np.argmax(c.max(0) - c.min(0)))
        ids = ids[np.argsort(c[:, axis], kind="stable")]
        half = int(np.searchsorted(np.cumsum(weight[ids]), total / 2.0))
        half = min(max(half, 1), len(ids) - 1)
        stack.append(ids[half:])
        stack.append(ids[:half])
    return out




def _chart_pass(points: np.ndarray, pt_tris: np.ndarray, tri_face: np.ndarray,
                face_count: int) -> tuple[np.ndarray, np.ndarray]:
    """xatlas charting in clusters → per-slot UVs (T, 3, 2) float64 and chart (T,) int64."""
    T = len(pt_tris)
    corners = points[pt_tris]
    area = triangle_areas(corners)
    total = float(area.sum())
    centroid = np.zeros((face_count, 3))
    weight = np.bincount(tri_face, minlength=face_count)
    np.add.at(centroid, tri_face, corners.mean(1))
    centroid /= np.maximum(weight, 1)[:, None]
    groups = _clusters(centroid, weight, CLUSTER_TRIANGLES)
    face_group = np.empty(face_count, dtype=np.int64)
    for g, faces in enumerate(groups):
        face_group[faces] = g
    tri_group = face_group[tri_face]
    order = np.argsort(tri_group, kind="stable")
    bounds = np.searchsorted(tri_group[order], np.arange(len(groups) + 1))

    meshes, members = [], []
    for g in range(len(groups)):
        ids = order[bounds[g]:bounds[g + 1]]
        if ids.size == 0:
            continue
        used, local = np.unique(pt_tris[ids], return_inverse=True)
        meshes.append(("mesh", points[used].astype(np.float32), local.reshape(-1, 3).astype(np.uint32)))
        members.append(ids)
    copts = {"max_chart_area": total * min(1.0, CHART_TRIANGLES / max(T, 1)) if total > 0 else 0.0}
    popts = {"texels_per_unit": float(np.sqrt(PASS1_TEXELS / total)) if total > 0 else 1.0,
             "padding": 1,
             "rotate_charts_to_axis": False}   # it shears charts (measured)
    atlas = xatlas_client.generate(meshes, copts, popts)

    uv = np.zeros((T, 3, 2))
    chart = np.full(T, -1, dtype=np.int64)
    offset = 0
    scale = np.array([atlas.width, atlas.height], dtype=np.float64)
    for ids, (ind, uvs, ch, mesh_charts) in zip(members, atlas.meshes):
        ind = ind.astype(np.int64)
        uv[ids] = uvs.astype(np.float64)[ind] * scale
        c = ch[ind[:, 0]].astype(np.int64)
        ok = c != 0xFFFFFFFF
        chart[ids[ok]] = c[ok] + offset
        offset += mesh_charts                  # unique whether ids are per mesh or global
    return uv, chart


# --------------------------------------------------------------------------
# packing


def _pack(slot_uv: np.ndarray, chart: np.ndarray, resolution: int, scale: float, xpad: int):
    """One xatlas packing of the given charts; None when they need several atlases."""
    vid = uv_keys(np.concatenate([slot_uv.reshape(-1, 2), np.repeat(chart, 3)[:, None]], 1))
    nv = int(vid.max()) + 1
    verts = np.zeros((nv, 2), dtype=np.float32)
    verts[vid] = slot_uv.reshape(-1, 2)
    mesh = ("uv", verts, vid.reshape(-1, 3).astype(np.uint32), chart.astype(np.uint32).reshape(-1, 1))
    popts = {"resolution": int(resolution), "texels_per_unit": float(scale), "padding": int(xpad),
             "bilinear": True, "rotate_charts": True, "rotate_charts_to_axis": False}
    atlas = xatlas_client.generate([mesh], pack=popts, fit=int(resolution))
    if atlas.meshes is None:
        return None
    ind, uvs, ch, _ = atlas.meshes[0]
    ind = ind.astype(np.int64)
    out = uvs.astype(np.float64)[ind] * float(resolution)
    return out, ch[ind[:, 0]].astype(np.int64), int(atlas.chart_count)


def _initial_scale(slot_uv: np.ndarray, chart: np.ndarray, resolution: int, gap: int) -> float:
    """Scale at which the charts, each grown by ``gap`` texels, fill FILL_GUESS of R².

    Chart c of area A_c (input units²) takes about ``(√A_c·s + gap)²``
    texels at scale s; the positive root of the quadratic in s.
    """
    area = 0.5 * np.abs((slot_uv[:, 1, 0] - slot_uv[:, 0, 0]) * (slot_uv[:, 2, 1] - slot_uv[:, 0, 1])
                        - (slot_uv[:, 2, 0] - slot_uv[:, 0, 0]) * (slot_uv[:, 1, 1] - slot_uv[:, 0, 1]))
    per_chart = np.bincount(chart, weights=area)
    per_chart = per_chart[per_chart > 0]
    qa = per_chart.sum()
    if not qa > 0:
        return 1.0
    qb = 2.0 * gap * np.sqrt(per_chart).sum()
    qc = len(per_chart) * gap * gap - FILL_GUESS * resolution * resolution
    disc = qb * qb - 4.0 * qa * qc
    if qc >= 0 or not disc > 0:                    # the gaps alone overfill: start small
        return float(np.sqrt(FILL_GUESS * resolution * resolution / qa) * 0.25)
    return float((-qb + np.sqrt(disc)) / (2.0 * qa))


def _search_pack(slot_uv, chart, resolution, xpad, report):
    """Largest scale whose packing fits one R × R atlas.

    Steps of PACK_STEP from the estimate until the fit changes, then
    geometric bisection until the bracket is within PACK_CONVERGED; at most
    PACK_TRIES packings (more only while nothing fits yet).
    """
    R = int(resolution)
    scale = _initial_scale(slot_uv, chart, R, 2 * xpad + 1)
    lo = hi = None
    best = None
    report.begin("uv packing", PACK_TRIES, "packings")
    tries = 0
    while True:
        got = _pack(slot_uv, chart, R, scale, xpad)
        tries += 1
        report.advance(1)
        if got is not None:
            lo, best = scale, got
        else:
            hi = scale
        if best is None and tries >= PACK_TRIES + MAX_SHRINKS:
            break
        if best is not None and (tries >= PACK_TRIES or (hi is not None and hi / lo < PACK_CONVERGED)):
            break
        if hi is None:
            scale *= PACK_STEP
        elif lo is None:
            scale /= PACK_STEP if tries < PACK_TRIES else 2.0
        else:
            scale = float(np.sqrt(lo * hi))
    report.end()
    return best


def _check_mesh(mesh) -> None:
    pts = np.asarray(mesh.points, dtype=np.float64)
    if pts.size and not np.isfinite(pts).all():
        raise PrtError(f"mesh {mesh.path} has NaN or Inf points")
    fvi = np.asarray(mesh.face_vertex_indices)
    if fvi.size and (fvi.min() < 0 or fvi.max() >= len(pts)):
        raise PrtError(f"mesh {mesh.path} has face-vertex indices out of range")
    tris = np.asarray(mesh.triangles).reshape(-1, 3)
    if tris.size and (tris.min() < 0 or tris.max() >= len(fvi)):
        raise PrtError(f"mesh {mesh.path} has triangle corners out of range")


def generate_uvs(mesh, resolution: int, padding: int | None = None,
                 report: Reporter | None = None) -> UVResult:
    """Lightmap UVs for ``mesh``, one per corner, packed into one R × R atlas.

    Parameters
    ----------
    mesh : prtusd.usd.mesh.Mesh
        Uses ``points``, ``face_vertex_counts``, ``face_vertex_indices``,
        ``triangles`` and ``tri_face``.
    resolution : int
        R the charts are packed for.
    padding : int, optional
        Empty texels between charts at R; default :func:`default_padding`.
    report : Reporter, optional
        Progress (``uv charts``, ``uv packing``) and warnings.

    Returns
    -------
    UVResult

    Raises
    ------
    PrtError
        Bad mesh data, a bad resolution or padding, or charts that do not
        fit one atlas at R.
    """
    report = ensure(report)
    R = int(resolution)
    if R < 4:
        raise PrtError(f"UV resolution must be at least 4, got {resolution}")
    pad = default_padding(R) if padding is None else int(padding)
    if pad < 0:
        raise PrtError(f"UV padding must be ≥ 0, got {padding}")
    _check_mesh(mesh)
    fvi = np.asarray(mesh.face_vertex_indices, dtype=np.int64)
    tris = np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3)
    tri_face = np.asarray(mesh.tri_face, dtype=np.int64)
    C, T = len(fvi), len(tris)
    F = len(mesh.face_vertex_counts)
    if T == 0:
        return UVResult(np.zeros((C, 2), np.float32), R, pad, 0, np.zeros(0, np.int32), 0.0, 0)

    pts = np.asarray(mesh.points, dtype=np.float64)
    lo, hi = pts.min(0), pts.max(0)
    size = float(np.linalg.norm(hi - lo)) or 1.0
    unit = (pts - 0.5 * (lo + hi)) / size            # float32-friendly for xatlas

    report.begin("uv charts", T, "triangles")
    slot_uv, chart = _chart_pass(unit, fvi[tris], tri_face, F)
    report.advance(T)
    report.end()
    # the first packing's scale (texels per normalized unit), for re-projected polygons
    area_world = triangle_areas(unit[fvi[tris]])
    area_uv = 0.5 * np.abs((slot_uv[:, 1, 0] - slot_uv[:, 0, 0]) * (slot_uv[:, 2, 1] - slot_uv[:, 0, 1])
                           - (slot_uv[:, 2, 0] - slot_uv[:, 0, 0]) * (slot_uv[:, 1, 1] - slot_uv[:, 0, 1]))
    charted = chart >= 0
    tpu = float(np.sqrt(area_uv[charted].sum() / area_world[charted].sum())) if charted.any() else 1.0
    slot_uv, chart, split, isolated = fix_split_polygons(unit, fvi, tris, tri_face, F, slot_uv, chart, tpu)

    keep = np.flatnonzero(chart >= 0)
    final_chart = np.full(T, -1, dtype=np.int64)
    final_slot = np.zeros((T, 3, 2))
    charts = 0
    separation = 0
    if keep.size:
        _, dense = np.unique(chart[keep], return_inverse=True)
        xpad = (pad + 1) // 2                          # xatlas leaves ≈ 2·xpad (measured)
        for attempt in range(PADDING_RETRIES + 1):
            packed = _search_pack(slot_uv[keep], dense.ravel(), R, xpad, report)
            if packed is None:
                raise PrtError(f"the UV charts of {mesh.path} do not fit one {R}×{R} atlas with "
                               f"{pad} texels of padding; raise the resolution")
            puv, pch, charts = packed
            final_slot[keep], final_chart[keep] = puv, pch
            st = _to_st(final_slot, final_chart, tris, fvi, C, R)
            label, fold = label_image(st, tris, R, final_chart)
            separation = separation_of(label, pad + 1)
            if separation >= pad:
                break
            xpad += 1
        else:
            report.warn(f"UV charts of {mesh.path} are {separation} texels apart, "
                        f"less than the {pad} requested")
        covered = int((label != -1).sum())
        overlap = float(((label == -2) | fold).sum()) / max(covered, 1)
        utilization = covered / float(R * R)
    else:
        st = _to_st(final_slot, final_chart, tris, fvi, C, R)
        overlap, utilization = 0.0, 0.0
    if overlap > 0:
        report.warn(f"UV charts of {mesh.path} overlap on {overlap:.3%} of their texels")
    # verify: every polygon in one chart, its triangles agreeing on every corner
    incoherent = int(split_faces(tris, tri_face, final_slot, final_chart, F).sum())
    if incoherent:
        report.warn(f"{incoherent} polygon(s) of {mesh.path} have corners whose UVs disagree "
                    f"between their triangles")
    return UVResult(uv=st, resolution=R, padding=pad, charts=int(charts),
                    chart=final_chart.astype(np.int32), utilization=float(utilization),
                    split_polygons=split, isolated_polygons=isolated, separation=int(separation),
                    overlap=overlap, incoherent_polygons=incoherent)


def _to_st(slot_xy: np.ndarray, chart: np.ndarray, tris: np.ndarray, fvi: np.ndarray, C: int,
           R: int) -> np.ndarray:
    """Per-slot texel coordinates → (C, 2) float32 ``st`` per corner.

    Corners of charted triangles take their slot's value (they all agree);
    the rest take a UV their point has elsewhere, else (0, 0).
    """
    st_slot = np.empty_like(slot_xy)
    st_slot[..., 0] = slot_xy[..., 0] / R
    st_slot[..., 1] = 1.0 - slot_xy[..., 1] / R
    uv = np.zeros((C, 2))
    done = np.zeros(C, dtype=bool)
    charted = chart >= 0
    c = tris[charted].ravel()
    uv[c] = st_slot[charted].reshape(-1, 2)
    done[c] = True
    if not done.all():
        npts = int(fvi.max()) + 1 if fvi.size else 1
        point_uv = np.zeros((npts, 2))
        point_has = np.zeros(npts, dtype=bool)
        src = np.flatnonzero(done)[::-1]              # lowest corner wins (written last)
        point_uv[fvi[src]] = uv[src]
        point_has[fvi[src]] = True
        rest = np.flatnonzero(~done)
        uv[rest] = np.where(point_has[fvi[rest]][:, None], point_uv[fvi[rest]], 0.0)
    return np.clip(uv, 0.0, 1.0).astype(np.float32)
