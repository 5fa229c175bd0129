"""Coherent polygons: xatlas's charts fixed so every source polygon has one UV per corner.

xatlas charts triangles and may cut a polygon between charts (non-planar
quads often are), or give one corner different UVs in two of its triangles.
:func:`split_faces` finds those polygons (triangles in different charts, or
corner UVs that disagree by more than :data:`COHERENCE_TOL` texels);
:func:`fix_split_polygons` repairs them, as :mod:`prtusd.geometry.uv_atlas`
documents ("Coherent polygons"): the polygon moves whole into the chart of
its largest triangle, which keeps its UVs; corners whose points that chart
already holds keep those UVs; every other corner is unfolded across a
shared edge from the triangle's own 3D shape, on the side that keeps the
chart's orientation; what no edge reaches takes the reference triangle's
affine map. A polygon whose moved triangles still flip, or overlap another
polygon of the new chart at a shared point (a separating-axis test with
:data:`OVERLAP_EPS`), becomes a chart of its own, projected on its Newell
plane. Arrays follow :mod:`prtusd.geometry.uv_atlas`: ``slot_uv`` (T, 3, 2)
per triangle corner in texels, ``chart`` (T,) with −1 for none; the result
is deterministic (stable sorts, lowest index on ties).
"""

from __future__ import annotations

import numpy as np

from prtusd.geometry.uv_verify import triangle_areas
from prtusd.shmath.vec import unit

COHERENCE_TOL = 1e-4
"""Texels: two UVs of one corner closer than this agree."""

OVERLAP_EPS = 1e-6
"""Relative depth below which two UV triangles only touch (the fixer's local check)."""


def split_faces(tris: np.ndarray, tri_face: np.ndarray, slot_uv: np.ndarray, chart: np.ndarray,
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
            n = unit(np.stack([-e[:, 1], e[:, 0]], 1))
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
    if len(tris) == 0:
        return slot_uv, chart, 0, 0
    bad = split_faces(tris, tri_face, slot_uv, chart, face_count)
    bad_faces = np.flatnonzero(bad)
    if bad_faces.size == 0:
        return slot_uv, chart, 0, 0
    P = np.asarray(points, dtype=np.float64)
    corner_pts = P[fvi]
    area = triangle_areas(corner_pts[tris])
    ref_of_face = _reference_triangles(bad, tri_face, chart, area, face_count)
    table = _ChartPoints(tris, fvi, slot_uv, chart, max(len(P), 1))

    # corners of bad faces, their reference triangle and target chart
    bad_tris = np.flatnonzero(bad[tri_face])
    corner_list = np.unique(tris[bad_tris].ravel())
    cface = np.empty(len(fvi), dtype=np.int64)
    cface[tris.ravel()] = np.repeat(tri_face, 3)
    target = chart[ref_of_face[cface[corner_list]]]
    corner_uv = np.zeros((len(fvi), 2))
    placed = np.zeros(len(fvi), dtype=bool)
    # 1. corners whose point the target chart already holds keep that UV
    known, uv = table.lookup(target, fvi[corner_list])
    corner_uv[corner_list[known]] = uv
    placed[corner_list[known]] = True
    # 2. the reference triangle keeps its own UVs exactly
    refs = ref_of_face[bad_faces]
    corner_uv[tris[refs]] = slot_uv[refs]
    placed[tris[refs]] = True
    # 3. unfold across shared edges; 4. the reference's affine map for the rest
    sigma_face = np.ones(face_count)
    sigma_face[bad_faces] = np.where(_signed(slot_uv[refs]) < 0, -1.0, 1.0)
    _unfold(bad_tris, tris, corner_pts, corner_uv, placed, sigma_face, cface)
    rest = corner_list[~placed[corner_list]]
    if rest.size:
        corner_uv[rest] = _affine_extension(corner_pts, tris, slot_uv, ref_of_face[cface[rest]], rest)

    corner_chart = np.full(len(fvi), -1, dtype=np.int64)
    corner_chart[corner_list] = target
    slot_uv[bad_tris] = corner_uv[tris[bad_tris]]
    chart[bad_tris] = corner_chart[tris[bad_tris, 0]]

    # a flipped triangle (an existing corner or the affine map disagreed with
    # the unfolding): the polygon becomes a chart of its own
    s = _signed(slot_uv[bad_tris])
    sref = _signed(slot_uv[ref_of_face[tri_face[bad_tris]]])
    flipped = (s * sref <= 0) & (area[bad_tris] > 0)
    # ... or a moved triangle that overlaps a triangle of its new chart near it
    moved = bad_tris[~flipped & ~np.isin(bad_tris, refs)]
    clash = _local_overlaps(moved, tris, fvi, tri_face, slot_uv, chart)
    isolate = np.unique(np.concatenate([tri_face[bad_tris[flipped]], tri_face[clash]]))
    if isolate.size:
        _own_charts(isolate, tris, tri_face, corner_pts, slot_uv, chart, texels_per_unit)
    return slot_uv, chart, int(bad_faces.size), int(isolate.size)


def _signed(u: np.ndarray) -> np.ndarray:
    """(n, 3, 2) UV triangles → (n,) twice their signed areas."""
    return (u[:, 1, 0] - u[:, 0, 0]) * (u[:, 2, 1] - u[:, 0, 1]) - \
           (u[:, 2, 0] - u[:, 0, 0]) * (u[:, 1, 1] - u[:, 0, 1])


def _reference_triangles(bad: np.ndarray, tri_face: np.ndarray, chart: np.ndarray, area: np.ndarray,
                         face_count: int) -> np.ndarray:
    """(F,) the reference triangle of each bad face: its largest charted one, lowest index on ties (−1: none)."""
    cand = np.flatnonzero(bad[tri_face] & (chart >= 0))
    order = cand[np.lexsort((cand, -area[cand], tri_face[cand]))]
    fo = tri_face[order]
    head = np.r_[True, fo[1:] != fo[:-1]]
    ref_of_face = np.full(face_count, -1, dtype=np.int64)
    ref_of_face[fo[head]] = order[head]
    return ref_of_face


class _ChartPoints:
    """(chart, point) → UV of every charted triangle corner; keys whose UVs disagree inside a chart are
    not trusted."""

    def __init__(self, tris, fvi, slot_uv, chart, npts: int) -> None:
        self.npts = npts
        slot_pt = fvi[tris.ravel()]
        slot_chart = np.repeat(chart, 3)
        have = slot_chart >= 0
        keys = slot_chart[have] * npts + slot_pt[have]
        kuv = slot_uv.reshape(-1, 2)[have]
        korder = np.argsort(keys, kind="stable")
        ks = keys[korder]
        khead = np.r_[True, ks[1:] != ks[:-1]]
        grp = np.cumsum(khead) - 1
        self.keys = ks[khead]
        self.uv = kuv[korder][khead]
        dev = np.abs(kuv[korder] - self.uv[grp]).max(1) > COHERENCE_TOL
        self.trusted = np.ones(len(self.keys), dtype=bool)
        self.trusted[grp[dev]] = False

    def lookup(self, chart: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(found mask, UVs of the found) for (chart, point) pairs."""
        q = chart * self.npts + point
        pos = np.minimum(np.searchsorted(self.keys, q), len(self.keys) - 1)
        found = (self.keys[pos] == q) & self.trusted[pos]
        return found, self.uv[pos[found]]


def _unfold(pending: np.ndarray, tris, corner_pts, corner_uv, placed, sigma_face, cface) -> None:
    """Place corners across shared edges, wave by wave (in place).

    A triangle with two placed corners gets its third from its own 3D shape,
    on the side that keeps the reference triangle's UV orientation
    (``sigma_face``: ±1 per face; ``cface``: the face of each corner): no
    flip, exact when planar.
    """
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


def _affine_extension(corner_pts, tris, slot_uv, rref: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """UVs of corners ``rest`` from the affine map of their reference triangles ``rref``, extended."""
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
    return np.where((det > 0)[:, None], ext, ru[:, 0])


def _own_charts(isolate: np.ndarray, tris, tri_face, corner_pts, slot_uv, chart, texels_per_unit: float) -> None:
    """Give each polygon of ``isolate`` a chart of its own: its Newell-plane projection (in place)."""
    next_chart = int(chart.max()) + 1
    by_face = np.argsort(tri_face, kind="stable")
    start = np.searchsorted(tri_face[by_face], isolate, side="left")
    stop = np.searchsorted(tri_face[by_face], isolate, side="right")
    for f, i0, i1 in zip(isolate, start, stop):
        ft = by_face[i0:i1]
        cs = np.unique(tris[ft].ravel())
        local = _newell_uv(corner_pts[cs]) * texels_per_unit
        lookup = np.searchsorted(cs, tris[ft])
        u = local[lookup]
        if _signed(u).sum() < 0:
            u[..., 0] = -u[..., 0]
        slot_uv[ft] = u
        chart[ft] = next_chart
        next_chart += 1
