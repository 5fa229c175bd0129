"""Verifying lightmap UVs: charts, overlap and the empty texels between charts.

A *chart* is a set of triangles connected through shared UV values
(bitwise equal ``st``, :func:`uv_charts`, by :func:`components` over
:func:`uv_keys`). Footprints are conservative, as the bake rasterizes them:
a triangle claims every texel its closed UV footprint touches, on the texel
grid of :mod:`prtusd.geometry.gbuffer` (row 0 at the top, v ≈ 1);
degenerate UV triangles claim nothing. :func:`label_image` gives the chart
owning each texel (−1 empty, −2 claimed by several) and the texels whose
centre lies strictly inside two triangles (folds).
:func:`uv_overlap_fraction` is the share of covered texels that overlap or
fold (0 for a valid atlas); :func:`chart_separation` (:func:`separation_of`
on the label image) the smallest number of empty texels between two charts,
−1 when two share a texel. :mod:`prtusd.geometry.uv_atlas` checks its
packing's padding and overlap with these, and the tests hold atlases to
them. :func:`triangle_areas` is shared with
:mod:`prtusd.geometry.uv_coherence`.
"""

from __future__ import annotations

import numpy as np

from prtusd.geometry import gbuffer

FOLD_EPS = 1e-9
"""Barycentric margin for 'strictly inside' in the fold test of :func:`label_image`."""


def triangle_areas(p: np.ndarray) -> np.ndarray:
    """(T, 3, 3) → (T,) triangle areas."""
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


# --------------------------------------------------------------------------
# helpers


def components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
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


def uv_keys(values: np.ndarray) -> np.ndarray:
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
    vid = uv_keys(np.asarray(uv, dtype=np.float64)[tris.ravel()])
    owner = np.repeat(np.arange(T), 3)
    root = components(T + vid.max() + 1, owner, T + vid)[:T]
    _, first, inv = np.unique(root, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inv.ravel()]


def label_image(uv: np.ndarray, triangles: np.ndarray, resolution: int, chart: np.ndarray):
    """Chart owning each texel (−1 empty, −2 claimed by several) and the fold texels."""
    R = int(resolution)
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    txy = gbuffer.texel_coords(uv, R)[tris]
    valid = gbuffer.nondegenerate(txy) & (np.asarray(chart) >= 0)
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
    label, fold = label_image(uv, tris, resolution, chart)
    covered = int((label != -1).sum())
    if covered == 0:
        return 0.0
    return float(((label == -2) | fold).sum()) / covered


def separation_of(label: np.ndarray, limit: int) -> int:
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
    label, _ = label_image(uv, tris, resolution, chart)
    return separation_of(label, limit)
