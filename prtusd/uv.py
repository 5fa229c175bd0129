"""Lightmap UVs with xatlas: one ``st`` value per face-vertex corner, packed for R × R.

:func:`generate_uvs` charts a mesh with xatlas, makes every source polygon
coherent (its triangles agree on their shared corners), and packs the charts
into one R × R atlas with enough padding for the bake's dilation.
:func:`uv_overlap_fraction` and :func:`chart_separation` verify a result.

Conventions
-----------
- ``uv`` is (C, 2) float32, one value per corner of ``mesh.face_vertex_indices``,
  in [0, 1]², USD ``st``: (0, 0) is the lower-left of the image as viewed.
  A packed point (x, y) of xatlas's R × R texel grid becomes
  ``st = (x / R, 1 − y / R)``, so xatlas's texel (x, y) is texel
  (row y, column x) of :mod:`prtusd.gbuffer`: the packer pads in the very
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
  overlap by :func:`uv_overlap_fraction` (a warning if not 0).
- Degenerate triangles (zero area: xatlas leaves them out) take their UVs
  from their polygon, or collapse onto a UV their points already have;
  corners of faces with no triangles do likewise. No NaN is produced.
- Deterministic: the same mesh gives the same UVs (xatlas is deterministic
  for the same input and the clustering is a stable sort).
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass

import numpy as np
import xatlas

from . import gbuffer
from .errors import PrtError
from .progress import Reporter, ensure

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

COHERENCE_TOL = 1e-4
"""Texels: two UVs of one corner closer than this agree."""

OVERLAP_EPS = 1e-6
"""Relative depth below which two UV triangles only touch (the fixer's local check)."""

FOLD_EPS = 1e-9
"""Barycentric margin for 'strictly inside' in the fold test of the checker."""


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
        :func:`uv_overlap_fraction` of the result (0 for a valid atlas).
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
# helpers


def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected components of ``n`` nodes under edges (a, b): smallest node id per node."""
    parent = np.arange(n)
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    while True:
        pa, pb = parent[a], parent[b]
        lo, hi = np.minimum(pa, pb), np.maximum(pa, pb)
        moved = lo != hi
        if not moved.any():
            return parent
        np.minimum.at(parent, hi[moved], lo[moved])
        while True:                                   # pointer jumping to the roots
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt


def _uv_keys(values: np.ndarray) -> np.ndarray:
    """(N, k) float → (N,) ids equal exactly where the rows are bitwise equal."""
    v = np.ascontiguousarray(values, dtype=np.float64) + 0.0   # −0 → +0
    _, inv = np.unique(v.view(np.dtype((np.void, v.dtype.itemsize * v.shape[1]))).ravel(),
                       return_inverse=True)
    return inv.ravel()


def uv_charts(uv: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(T,) chart id per triangle: triangles sharing a UV vertex value are one chart.

    Parameters
    ----------
    uv : (C, 2) float
    triangles : (T, 3) int corner indices

    Returns
    -------
    (T,) int64 chart labels 0…K−1 in order of first appearance.
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    T = len(tris)
    if T == 0:
        return np.zeros(0, dtype=np.int64)
    vid = _uv_keys(np.asarray(uv, dtype=np.float64)[tris.ravel()])
    owner = np.repeat(np.arange(T), 3)
    root = _components(T + vid.max() + 1, owner, T + vid)[:T]
    _, first, inv = np.unique(root, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inv.ravel()]


def _label_image(uv: np.ndarray, triangles: np.ndarray, resolution: int, chart: np.ndarray):
    """Chart owning each texel (−1 empty, −2 claimed by several) and the fold texels."""
    R = int(resolution)
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    txy = gbuffer.texel_coords(uv, R)[tris]
    valid = gbuffer._nondegenerate(txy) & (np.asarray(chart) >= 0)
    coef = gbuffer.bary_coefficients(txy, valid)
    label = np.full(R * R, -1, dtype=np.int64)
    inside = np.zeros(R * R, dtype=np.int64)
    for tri, pix in gbuffer.coverage_pairs(txy, R, valid):
        ch = chart[tri]
        old = label[pix]
        label[pix] = np.where((old == -1) | (old == ch), ch, -2)
        # a texel whose pairs in this chunk disagree on the chart is shared
        order = np.lexsort((ch, pix))
        ps, cs = pix[order], ch[order]
        same_pix = ps[1:] == ps[:-1]
        clash = same_pix & (cs[1:] != cs[:-1])
        label[ps[1:][clash]] = -2
        c = coef[tri]
        cx, cy = (pix % R + 0.5)[:, None], (pix // R + 0.5)[:, None]
        bary = c[:, :, 0] * cx + c[:, :, 1] * cy + c[:, :, 2]
        strict = (bary[:, 0] > FOLD_EPS) & (bary[:, 1] > FOLD_EPS) & (bary[:, 2] > FOLD_EPS)
        inside += np.bincount(pix[strict], minlength=R * R)
    return label.reshape(R, R), (inside >= 2).reshape(R, R)


def uv_overlap_fraction(uv: np.ndarray, triangles: np.ndarray, resolution: int,
                        chart: np.ndarray | None = None) -> float:
    """Fraction of covered texels where charts overlap or a chart folds over itself.

    A texel counts when its square is claimed (conservatively) by triangles
    of more than one chart, or when its centre lies strictly inside two
    triangles (which catches folds within one chart). Degenerate UV triangles
    claim nothing.

    Parameters
    ----------
    uv : (C, 2) float
        ``st`` per corner.
    triangles : (T, 3) int
        Corner indices.
    resolution : int
        R of the texel grid.
    chart : (T,) int, optional
        Chart per triangle (−1: ignore); default :func:`uv_charts`.

    Returns
    -------
    float in [0, 1]; 0 when nothing is covered.
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    chart = uv_charts(uv, tris) if chart is None else np.asarray(chart, dtype=np.int64)
    label, fold = _label_image(uv, tris, resolution, chart)
    covered = int((label != -1).sum())
    if covered == 0:
        return 0.0
    return float(((label == -2) | fold).sum()) / covered


def _separation_of(label: np.ndarray, limit: int) -> int:
    """Empty texels between charts in a label image (−1 empty, −2 shared: result −1)."""
    if (label == -2).any():
        return -1
    occupied = label >= 0
    big = np.iinfo(np.int32).max
    lab = label.astype(np.int32)
    lo = np.where(occupied, lab, big).astype(np.int32)
    hi = np.where(occupied, lab, -1).astype(np.int32)
    R0, R1 = label.shape
    for k in range(1, limit + 1):
        # one more ring of Chebyshev min/max filtering (separable: rows, then columns)
        for axis in (0, 1):
            n = (R0, R1)[axis]
            lo_new, hi_new = lo.copy(), hi.copy()
            for step in (1, -1):
                dst = [slice(None), slice(None)]
                src = [slice(None), slice(None)]
                dst[axis] = slice(max(step, 0), n + min(step, 0))
                src[axis] = slice(max(-step, 0), n + min(-step, 0))
                np.minimum(lo_new[tuple(dst)], lo[tuple(src)], out=lo_new[tuple(dst)])
                np.maximum(hi_new[tuple(dst)], hi[tuple(src)], out=hi_new[tuple(dst)])
            lo, hi = lo_new, hi_new
        # another chart within k texels of a chart's texel
        if ((lo < lab) & occupied).any() or ((hi > lab) & occupied).any():
            return k - 1
    return limit


def chart_separation(uv: np.ndarray, triangles: np.ndarray, resolution: int,
                     chart: np.ndarray | None = None, limit: int = 16) -> int:
    """Minimum number of empty texels between the footprints of two charts.

    Footprints are conservative (every texel a triangle touches). Returns −1
    when two charts share a texel, ``limit`` when every pair is at least that
    far apart (or there is one chart).

    Parameters
    ----------
    uv : (C, 2) float
    triangles : (T, 3) int
    resolution : int
    chart : (T,) int, optional
        Default :func:`uv_charts`.
    limit : int
        Largest separation measured.
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    chart = uv_charts(uv, tris) if chart is None else np.asarray(chart, dtype=np.int64)
    label, _ = _label_image(uv, tris, resolution, chart)
    return _separation_of(label, limit)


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


def _areas(p: np.ndarray) -> np.ndarray:
    """(T, 3, 3) → (T,) triangle areas."""
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _chart_pass(points: np.ndarray, pt_tris: np.ndarray, tri_face: np.ndarray,
                face_count: int) -> tuple[np.ndarray, np.ndarray]:
    """xatlas charting in clusters → per-slot UVs (T, 3, 2) float64 and chart (T,) int64."""
    T = len(pt_tris)
    corners = points[pt_tris]
    area = _areas(corners)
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

    atlas = _new_atlas()
    members = []
    for g in range(len(groups)):
        ids = order[bounds[g]:bounds[g + 1]]
        if ids.size == 0:
            continue
        used, local = np.unique(pt_tris[ids], return_inverse=True)
        atlas.add_mesh(points[used].astype(np.float32), local.reshape(-1, 3).astype(np.uint32))
        members.append(ids)
    copts = xatlas.ChartOptions()
    copts.max_chart_area = total * min(1.0, CHART_TRIANGLES / max(T, 1)) if total > 0 else 0.0
    popts = xatlas.PackOptions()
    popts.texels_per_unit = float(np.sqrt(PASS1_TEXELS / total)) if total > 0 else 1.0
    popts.padding = 1
    popts.rotate_charts_to_axis = False        # it shears charts (measured)
    atlas.generate(copts, popts)

    uv = np.zeros((T, 3, 2))
    chart = np.full(T, -1, dtype=np.int64)
    offset = 0
    scale = np.array([atlas.width, atlas.height], dtype=np.float64)
    for m, ids in enumerate(members):
        _, ind, uvs = atlas[m]
        _, ch = atlas.get_mesh_vertex_assignment(m)
        ind = ind.astype(np.int64)
        uv[ids] = uvs.astype(np.float64)[ind] * scale
        c = ch[ind[:, 0]].astype(np.int64)
        ok = c != 0xFFFFFFFF
        chart[ids[ok]] = c[ok] + offset
        offset += atlas.get_mesh_chart_count(m)   # unique whether ids are per mesh or global
    return uv, chart


def _split_faces(tris: np.ndarray, tri_face: np.ndarray, slot_uv: np.ndarray, chart: np.ndarray,
                 face_count: int) -> np.ndarray:
    """(F,) bool: faces whose triangles lie in different charts or disagree on a corner."""
    big = np.iinfo(np.int64).max
    cmin = np.full(face_count, big)
    cmax = np.full(face_count, -2)
    np.minimum.at(cmin, tri_face, chart)
    np.maximum.at(cmax, tri_face, chart)
    bad = (cmin != cmax) & (cmax > -2)
    c = tris.ravel()
    u = slot_uv.reshape(-1, 2)
    order = np.argsort(c, kind="stable")
    cs = c[order]
    head = np.r_[True, cs[1:] != cs[:-1]]
    first = order[np.maximum.accumulate(np.where(head, np.arange(len(cs)), 0))]
    dev = np.abs(u[order] - u[first]).max(1) > COHERENCE_TOL
    bad_slots = order[dev]
    bad[tri_face[bad_slots // 3]] = True
    bad &= cmax >= 0                          # faces with no charted triangle: orphans
    return bad


def _newell_uv(pts: np.ndarray) -> np.ndarray:
    """(n, 3) polygon points → (n, 2) coordinates in the polygon's Newell plane."""
    nxt = np.roll(pts, -1, axis=0)
    n = np.array([((pts[:, 1] - nxt[:, 1]) * (pts[:, 2] + nxt[:, 2])).sum(),
                  ((pts[:, 2] - nxt[:, 2]) * (pts[:, 0] + nxt[:, 0])).sum(),
                  ((pts[:, 0] - nxt[:, 0]) * (pts[:, 1] + nxt[:, 1])).sum()])
    if not np.linalg.norm(n) > 0:
        n = np.array([0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(n, b1)
    d = pts - pts[0]
    return np.stack([d @ b1, d @ b2], 1)


def _triangles_overlap(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 3, 2) × (N, 3, 2) → (N,) bool: interiors overlap (separating-axis test).

    Touching along an edge or at a vertex is no overlap: an axis whose
    projections overlap by less than OVERLAP_EPS times the triangles' size
    separates.
    """
    size = np.maximum(np.abs(p - p.mean(1, keepdims=True)).max((1, 2)),
                      np.abs(q - q.mean(1, keepdims=True)).max((1, 2)))
    separated = np.zeros(len(p), dtype=bool)
    for tri in (p, q):
        for i in range(3):
            e = tri[:, (i + 1) % 3] - tri[:, i]
            n = np.stack([-e[:, 1], e[:, 0]], 1)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
            pp = np.einsum("nkd,nd->nk", p, n)
            qq = np.einsum("nkd,nd->nk", q, n)
            depth = np.minimum(pp.max(1), qq.max(1)) - np.maximum(pp.min(1), qq.min(1))
            separated |= depth <= OVERLAP_EPS * size
    return ~separated


def _local_overlaps(moved: np.ndarray, tris: np.ndarray, fvi: np.ndarray, tri_face: np.ndarray,
                    slot_uv: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """Moved triangles whose UVs overlap another face's triangle of the same chart at a shared point."""
    if moved.size == 0:
        return moved
    slot_pt = fvi[tris.ravel()]
    by_pt = np.argsort(slot_pt, kind="stable")
    sp = slot_pt[by_pt]
    pts = fvi[tris[moved]].ravel()                       # (3M,)
    owner = np.repeat(moved, 3)
    lo = np.searchsorted(sp, pts, side="left")
    hi = np.searchsorted(sp, pts, side="right")
    n = hi - lo
    a = np.repeat(owner, n)
    first = np.repeat(np.cumsum(n) - n, n)
    b = by_pt[np.repeat(lo, n) + (np.arange(a.size) - first)] // 3
    keep = (chart[a] == chart[b]) & (tri_face[a] != tri_face[b])
    pairs = np.unique(np.stack([a[keep], b[keep]], 1), axis=0)
    if pairs.size == 0:
        return pairs.reshape(0)
    hit = _triangles_overlap(slot_uv[pairs[:, 0]], slot_uv[pairs[:, 1]])
    return np.unique(pairs[hit, 0])


def fix_split_polygons(points: np.ndarray, face_vertex_indices: np.ndarray, triangles: np.ndarray,
                       tri_face: np.ndarray, face_count: int, slot_uv: np.ndarray, chart: np.ndarray,
                       texels_per_unit: float = 1.0):
    """Make every polygon's triangles one chart with one UV per corner.

    Parameters
    ----------
    points : (P, 3) float64
        Positions the charts were made from.
    face_vertex_indices : (C,) int
        Point of each corner.
    triangles : (T, 3) int
        Corner indices.
    tri_face : (T,) int
        Polygon of each triangle.
    face_count : int
        F.
    slot_uv : (T, 3, 2) float64
        UV of each triangle corner (charts may disagree on shared corners).
    chart : (T,) int
        Chart of each triangle, −1 for none (degenerate).
    texels_per_unit : float
        Scale of ``slot_uv`` against ``points`` (for polygons re-projected
        as charts of their own).

    Returns
    -------
    slot_uv : (T, 3, 2) float64
        Coherent: every corner has one UV across its triangles.
    chart : (T,) int64
        New chart per triangle (new ids above the old ones for isolated polygons).
    split : int
        Polygons that needed fixing.
    isolated : int
        Of those, the ones made charts of their own.
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    tri_face = np.asarray(tri_face, dtype=np.int64)
    fvi = np.asarray(face_vertex_indices, dtype=np.int64)
    slot_uv = np.array(slot_uv, dtype=np.float64, copy=True).reshape(-1, 3, 2)
    chart = np.array(chart, dtype=np.int64, copy=True)
    T = len(tris)
    if T == 0:
        return slot_uv, chart, 0, 0
    bad = _split_faces(tris, tri_face, slot_uv, chart, face_count)
    bad_faces = np.flatnonzero(bad)
    if bad_faces.size == 0:
        return slot_uv, chart, 0, 0
    P = np.asarray(points, dtype=np.float64)
    corner_pts = P[fvi]
    area = _areas(corner_pts[tris])
    # reference triangle per bad face: the largest charted one, lowest index on ties
    cand = np.flatnonzero(bad[tri_face] & (chart >= 0))
    order = cand[np.lexsort((cand, -area[cand], tri_face[cand]))]
    fo = tri_face[order]
    head = np.r_[True, fo[1:] != fo[:-1]]
    ref_of_face = np.full(face_count, -1, dtype=np.int64)
    ref_of_face[fo[head]] = order[head]

    # (chart, point) → UV for every charted triangle corner
    npts = max(len(P), 1)
    slot_pt = fvi[tris.ravel()]
    slot_chart = np.repeat(chart, 3)
    have = slot_chart >= 0
    keys = slot_chart[have] * npts + slot_pt[have]
    kuv = slot_uv.reshape(-1, 2)[have]
    korder = np.argsort(keys, kind="stable")
    ks = keys[korder]
    khead = np.r_[True, ks[1:] != ks[:-1]]
    grp = np.cumsum(khead) - 1
    table_keys = ks[khead]
    table_uv = kuv[korder][khead]
    # keys whose UVs disagree inside one chart are not trusted
    dev = np.abs(kuv[korder] - table_uv[grp]).max(1) > COHERENCE_TOL
    trusted = np.ones(len(table_keys), dtype=bool)
    trusted[grp[dev]] = False

    def signed(u):
        return (u[:, 1, 0] - u[:, 0, 0]) * (u[:, 2, 1] - u[:, 0, 1]) - \
               (u[:, 2, 0] - u[:, 0, 0]) * (u[:, 1, 1] - u[:, 0, 1])

    # corners of bad faces, their reference triangle and target chart
    bad_tris = np.flatnonzero(bad[tri_face])
    corner_list = np.unique(tris[bad_tris].ravel())
    cface = np.empty(len(fvi), dtype=np.int64)
    cface[tris.ravel()] = np.repeat(tri_face, 3)
    ref = ref_of_face[cface[corner_list]]
    target = chart[ref]
    corner_uv = np.zeros((len(fvi), 2))
    placed = np.zeros(len(fvi), dtype=bool)
    # 1. corners whose point the target chart already holds keep that UV
    q = target * npts + fvi[corner_list]
    pos = np.minimum(np.searchsorted(table_keys, q), len(table_keys) - 1)
    found = (table_keys[pos] == q) & trusted[pos]
    corner_uv[corner_list[found]] = table_uv[pos[found]]
    placed[corner_list[found]] = True
    # 2. the reference triangle keeps its own UVs exactly
    refs = ref_of_face[bad_faces]
    corner_uv[tris[refs]] = slot_uv[refs]
    placed[tris[refs]] = True
    # 3. unfold across shared edges, wave by wave: a triangle with two placed
    #    corners gets its third from its own 3D shape, on the side that keeps
    #    the reference triangle's UV orientation (no flip, exact when planar)
    sigma_face = np.ones(face_count)
    sigma_face[bad_faces] = np.where(signed(slot_uv[refs]) < 0, -1.0, 1.0)
    pending = bad_tris
    while pending.size:
        tp = tris[pending]
        pc = placed[tp]
        pending = pending[pc.sum(1) < 3]
        ready = pc.sum(1) == 2
        if not ready.any():
            break
        t = tp[ready]
        k = np.argmin(pc[ready], axis=1)            # the missing corner
        rows = np.arange(len(t))
        x, a, b = t[rows, k], t[rows, (k + 1) % 3], t[rows, (k + 2) % 3]
        x, first = np.unique(x, return_index=True)  # one placement per corner
        a, b = a[first], b[first]
        sig = sigma_face[cface[x]]
        A, B, X = corner_pts[a], corner_pts[b], corner_pts[x]
        ab, ax = B - A, X - A
        L2 = (ab * ab).sum(1)
        safe = np.where(L2 > 0, L2, 1.0)
        along = np.where(L2 > 0, (ax * ab).sum(1) / safe, 0.0)
        height = np.where(L2 > 0, np.linalg.norm(np.cross(ax, ab), axis=1) / safe, 0.0)
        e = corner_uv[b] - corner_uv[a]
        n = np.stack([-e[:, 1], e[:, 0]], 1)
        corner_uv[x] = corner_uv[a] + along[:, None] * e + (sig * height)[:, None] * n
        placed[x] = True
    # 4. anything not reached through an edge: the reference's affine map, extended
    rest = corner_list[~placed[corner_list]]
    if rest.size:
        rref = ref_of_face[cface[rest]]
        rp = corner_pts[tris[rref]]                               # (n, 3, 3)
        ru = slot_uv[rref]                                        # (n, 3, 2)
        e1, e2 = rp[:, 1] - rp[:, 0], rp[:, 2] - rp[:, 0]
        d = corner_pts[rest] - rp[:, 0]
        g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        det = g11 * g22 - g12 * g12
        r1, r2 = (e1 * d).sum(1), (e2 * d).sum(1)
        safe = np.where(det > 0, det, 1.0)
        a = (g22 * r1 - g12 * r2) / safe
        b = (g11 * r2 - g12 * r1) / safe
        ext = ru[:, 0] + a[:, None] * (ru[:, 1] - ru[:, 0]) + b[:, None] * (ru[:, 2] - ru[:, 0])
        corner_uv[rest] = np.where((det > 0)[:, None], ext, ru[:, 0])

    corner_chart = np.full(len(fvi), -1, dtype=np.int64)
    corner_chart[corner_list] = target
    slot_uv[bad_tris] = corner_uv[tris[bad_tris]]
    chart[bad_tris] = corner_chart[tris[bad_tris, 0]]

    # a flipped triangle (an existing corner or the affine map disagreed with
    # the unfolding): the polygon becomes a chart of its own
    s = signed(slot_uv[bad_tris])
    sref = signed(slot_uv[ref_of_face[tri_face[bad_tris]]])
    flipped = (s * sref <= 0) & (area[bad_tris] > 0)
    # ... or a moved triangle that overlaps a triangle of its new chart near it
    moved = bad_tris[~flipped & ~np.isin(bad_tris, refs)]
    clash = _local_overlaps(moved, tris, fvi, tri_face, slot_uv, chart)
    isolate = np.unique(np.concatenate([tri_face[bad_tris[flipped]], tri_face[clash]]))
    next_chart = int(chart.max()) + 1
    if isolate.size:
        by_face = np.argsort(tri_face, kind="stable")
        start = np.searchsorted(tri_face[by_face], isolate, side="left")
        stop = np.searchsorted(tri_face[by_face], isolate, side="right")
        for f, i0, i1 in zip(isolate, start, stop):
            ft = by_face[i0:i1]
            cs = np.unique(tris[ft].ravel())
            local = _newell_uv(corner_pts[cs]) * texels_per_unit
            lookup = np.searchsorted(cs, tris[ft])
            u = local[lookup]
            if signed(u).sum() < 0:
                u[..., 0] = -u[..., 0]
            slot_uv[ft] = u
            chart[ft] = next_chart
            next_chart += 1
    return slot_uv, chart, int(bad_faces.size), int(isolate.size)


# --------------------------------------------------------------------------
# packing


def _pack(slot_uv: np.ndarray, chart: np.ndarray, resolution: int, scale: float, xpad: int):
    """One xatlas packing of the given charts; None when they need several atlases."""
    vid = _uv_keys(np.concatenate([slot_uv.reshape(-1, 2), np.repeat(chart, 3)[:, None]], 1))
    nv = int(vid.max()) + 1
    verts = np.zeros((nv, 2), dtype=np.float32)
    verts[vid] = slot_uv.reshape(-1, 2)
    atlas = _new_atlas()
    atlas.add_uv_mesh(verts, vid.reshape(-1, 3).astype(np.uint32),
                      chart.astype(np.uint32).reshape(-1, 1))
    popts = xatlas.PackOptions()
    popts.resolution = int(resolution)
    popts.texels_per_unit = float(scale)
    popts.padding = int(xpad)
    popts.bilinear = True
    popts.rotate_charts = True
    popts.rotate_charts_to_axis = False
    atlas.generate(xatlas.ChartOptions(), popts)
    if atlas.atlas_count != 1 or atlas.width != resolution or atlas.height != resolution:
        return None
    _, ind, uvs = atlas[0]
    _, ch = atlas.get_mesh_vertex_assignment(0)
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


_KEPT_ALIVE = 0
#: Most xatlas worker threads parked by :func:`_new_atlas` in one process.
KEEP_ALIVE_THREADS = 4096


def _new_atlas() -> "xatlas.Atlas":
    """An ``xatlas.Atlas`` that is never destroyed (up to a thread budget).

    xatlas's TaskScheduler destructor wakes its workers without holding their
    lock, so destroying an Atlas can deadlock while joining a worker that went
    back to sleep (seen under gdb: the main thread stuck in the join, about 1
    run in 10 of a UV-heavy test file; the GIL is held, so the whole process
    hangs). An extra reference keeps each Atlas (and its parked workers,
    ``cores − 1`` threads) alive until the process exits, where nothing joins
    them. Past ``KEEP_ALIVE_THREADS`` parked threads, atlases are destroyed
    normally again.
    """
    global _KEPT_ALIVE
    atlas = xatlas.Atlas()
    workers = max(1, (os.cpu_count() or 2) - 1)
    if (_KEPT_ALIVE + 1) * workers <= KEEP_ALIVE_THREADS:
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(atlas))
        _KEPT_ALIVE += 1
    return atlas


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
    mesh : prtusd.scene.Mesh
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
    area_world = _areas(unit[fvi[tris]])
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
            label, fold = _label_image(st, tris, R, final_chart)
            separation = _separation_of(label, pad + 1)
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
    incoherent = int(_split_faces(tris, tri_face, final_slot, final_chart, F).sum())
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
