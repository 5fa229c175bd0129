"""UV-space G-buffer: the surface point behind every texel (the paper's Alg. 1, line 2).

:func:`rasterize` finds, for every texel of an R×R transfer texture, the
surface point it stands for: world position, shading normal, face normal,
triangle and barycentrics. :func:`dilate` grows texture values outward from
the covered texels so filtering near chart edges never reads empty texels.
Everything is vectorized numpy over (triangle, texel) pairs in chunks; there
is no Python loop per triangle.

Conventions
-----------
- **Image rows**: every array is (R, R, ...) in image row order. Row 0 is the
  *top* of the image, i.e. v near 1 (USD ``st``: (0, 0) is the lower-left of
  the image as viewed). Texel (r, c) is the square
  ``u ∈ [c/R, (c+1)/R], v ∈ [1 − (r+1)/R, 1 − r/R]`` with centre
  ``uv = ((c + 0.5)/R, 1 − (r + 0.5)/R)``. Textures are written with these
  rows as they are.
- **Texel coordinates**: internally ``x = u·R`` (column axis) and
  ``y = (1 − v)·R`` (row axis), so texel (r, c) is ``[c, c+1] × [r, r+1]``.
- **Conservative coverage**: a texel is covered when its closed square meets
  a triangle's closed UV footprint (grown by :data:`COVER_EPS` texels so
  that rounding never loses a touching texel). The coverage is exact: per
  (triangle, row) the x-extent of triangle ∩ row strip is computed, and a
  texel's square meets the triangle iff its column interval meets that
  extent.
- **Surface point**: the point of the triangle closest in UV to the texel
  centre (barycentrics clamped to the triangle), so chart-edge texels hold a
  valid point on the surface and none lands off it.
- **Off the edges**: a point on a chart's border (its texel centre lay
  outside every triangle and was clamped onto an edge, or lay exactly on a
  border edge; an edge two triangles share in UV is no border) is moved
  :data:`EDGE_INSET` of the mesh's diameter into the triangle (at most
  :data:`INSET_CAP` of the way to its centroid). An edge point belongs to the neighbouring face too: at
  a right-angled concave crease (a box's side on the floor, a 90° groove)
  the ray origin lifted along the normal would lie exactly on the other
  face's plane, and every ray would hit it at t = 0 (a black texel where
  half the hemisphere is open).
- **Which triangle**: among the triangles covering a texel, the one whose UV
  footprint is nearest the centre (distance 0 when it contains the centre);
  ties go to the lowest triangle index.
- **Degenerate UV triangles**: a triangle collinear in UV (twice its area
  below :data:`DEGENERATE_UV` times its longest edge squared) is skipped; its
  texels, if any, are covered by its neighbours. No NaN reaches the output.
- ``normal`` is the barycentric interpolation of the corner normals,
  renormalized (the face normal where they cancel); ``geo_normal`` is the
  unit face normal ``cross(p1 − p0, p2 − p0)`` of the chosen triangle, on the
  front side per the ``triangles`` winding (the interpolated normal where the
  triangle has no world area).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.shmath.vec import unit

COVER_EPS = 1e-6
"""Texels by which the closed texel square is grown in the coverage test:
a triangle that touches a texel up to rounding covers it (conservative)."""

DEGENERATE_UV = 1e-9
"""A UV triangle is collinear when ``2·area < DEGENERATE_UV · longest_edge²``
(a relative measure: small but well-shaped triangles are kept)."""

PAIR_CHUNK = 1 << 20
"""Upper bound on the (triangle, texel) pairs evaluated at once (memory)."""

DILATE_TEXELS = 3
"""Rings of dilation the paper uses (and the default of :func:`dilate`)."""


@dataclass
class GBuffer:
    """The surface point behind every texel, in image row order.

    Attributes
    ----------
    resolution : int
        R, the texture is R × R.
    mask : (R, R) bool
        Covered texels.
    position : (R, R, 3) float64
        World position of the texel's surface point (0 where empty).
    normal : (R, R, 3) float32
        Unit shading normal, interpolated from the corner normals.
    geo_normal : (R, R, 3) float32
        Unit face normal of the chosen triangle, front side.
    triangle : (R, R) int32
        Index into ``mesh.triangles``; −1 where empty.
    bary : (R, R, 3) float32
        Barycentrics of the surface point in the chosen triangle (≥ 0, sum 1).
    texel_area : (R, R) float32
        World area one texel stands for on the chosen triangle (world area /
        UV area in texels²); 0 where empty.
    """

    resolution: int
    mask: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    geo_normal: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    texel_area: np.ndarray

    @property
    def covered(self) -> int:
        """Number of covered texels."""
        return int(self.mask.sum())


# --------------------------------------------------------------------------
# coverage


#: How far a texel's surface point on a chart border is moved inside its triangle, relative to the mesh's
#: diameter about its centroid (ten times the ray offset's 1e-5: the origin stays clear of an adjacent
#: face's plane; a rotation does not change it).
EDGE_INSET = 1e-4
#: At most this share of the way to the triangle's centroid (small triangles of a large mesh stay put).
INSET_CAP = 0.05


def texel_coords(uv: np.ndarray, resolution: int) -> np.ndarray:
    """(C, 2) ``st`` → (C, 2) float64 texel coordinates ``(x, y) = (u·R, (1 − v)·R)``."""
    uv = np.asarray(uv, dtype=np.float64)
    out = np.empty_like(uv)
    out[:, 0] = uv[:, 0] * resolution
    out[:, 1] = (1.0 - uv[:, 1]) * resolution
    return out


def nondegenerate(txy: np.ndarray) -> np.ndarray:
    """(T, 3, 2) texel-space triangles → (T,) bool: not collinear in UV."""
    e1 = txy[:, 1] - txy[:, 0]
    e2 = txy[:, 2] - txy[:, 0]
    e3 = txy[:, 2] - txy[:, 1]
    area2 = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    longest2 = np.maximum(np.maximum((e1 * e1).sum(1), (e2 * e2).sum(1)), (e3 * e3).sum(1))
    return np.isfinite(area2) & (area2 > DEGENERATE_UV * longest2) & (longest2 > 0)


def _row_spans(txy: np.ndarray, tri: np.ndarray, row: np.ndarray, resolution: int):
    """Columns of row ``row`` whose closed squares meet triangle ``tri``.

    Parameters
    ----------
    txy : (T, 3, 2) float64 texel-space triangles
    tri, row : (N,) int (triangle, row) pairs

    Returns
    -------
    c0, c1 : (N,) int64
        First and last covered column (clipped to the image); ``c1 < c0`` when
        none.
    """
    y0 = row - COVER_EPS
    y1 = row + 1.0 + COVER_EPS
    v = txy[tri]                                  # (N, 3, 2)
    xs, ys = v[..., 0], v[..., 1]
    inside = (ys >= y0[:, None]) & (ys <= y1[:, None])
    lo = np.where(inside, xs, np.inf).min(1)
    hi = np.where(inside, xs, -np.inf).max(1)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        xa, ya, xb, yb = xs[:, a], ys[:, a], xs[:, b], ys[:, b]
        dy = yb - ya
        safe = np.where(dy == 0, 1.0, dy)
        for yl in (y0, y1):
            crosses = ((ya - yl) * (yb - yl) <= 0) & (dy != 0)
            x = xa + (yl - ya) / safe * (xb - xa)
            lo = np.where(crosses, np.minimum(lo, x), lo)
            hi = np.where(crosses, np.maximum(hi, x), hi)
    empty = ~(lo <= hi)
    lo = np.where(empty, 0.0, lo)
    hi = np.where(empty, -2.0, hi)
    c0 = np.ceil(lo - COVER_EPS - 1.0).astype(np.int64)
    c1 = np.floor(hi + COVER_EPS).astype(np.int64)
    c0 = np.maximum(c0, 0)
    c1 = np.minimum(c1, resolution - 1)
    c1 = np.where(empty, c0 - 1, c1)
    return c0, c1


def coverage_pairs(txy: np.ndarray, resolution: int, valid: np.ndarray | None = None,
                   chunk: int = PAIR_CHUNK) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Every (triangle, texel) pair of the conservative coverage, in chunks.

    Parameters
    ----------
    txy : (T, 3, 2) float64
        Triangles in texel coordinates (:func:`texel_coords`).
    resolution : int
        R.
    valid : (T,) bool, optional
        Triangles to rasterize (default: all).
    chunk : int
        Approximate number of pairs per yielded chunk.

    Yields
    ------
    tri : (N,) int64
        Triangle index, non-decreasing over the whole sequence.
    pix : (N,) int64
        Flat texel index ``row·R + col`` whose closed square meets the triangle.
    """
    R = int(resolution)
    T = txy.shape[0]
    ids = np.arange(T) if valid is None else np.flatnonzero(valid)
    if ids.size == 0:
        return
    ys = txy[ids, :, 1]
    r0 = np.maximum(np.ceil(ys.min(1) - COVER_EPS - 1.0), 0).astype(np.int64)
    r1 = np.minimum(np.floor(ys.max(1) + COVER_EPS), R - 1).astype(np.int64)
    nrows = np.maximum(r1 - r0 + 1, 0)
    keep = nrows > 0
    ids, r0, nrows = ids[keep], r0[keep], nrows[keep]
    # Estimated pairs per triangle (its bounding box) decide the chunks.
    xs = txy[ids, :, 0]
    width = np.clip(np.floor(xs.max(1)) - np.ceil(xs.min(1)) + 3, 1, R)
    cost = np.cumsum(nrows * width)
    start = 0
    while start < ids.size:
        base = cost[start - 1] if start else 0
        stop = int(np.searchsorted(cost, base + chunk, side="right"))
        stop = max(stop, start + 1)
        sl = slice(start, stop)
        start = stop
        # (triangle, row) pairs of this chunk
        n = nrows[sl]
        tri = np.repeat(ids[sl], n)
        first = np.repeat(np.cumsum(n) - n, n)
        row = np.repeat(r0[sl], n) + (np.arange(tri.size) - first)
        c0, c1 = _row_spans(txy, tri, row, R)
        m = np.maximum(c1 - c0 + 1, 0)
        tri_p = np.repeat(tri, m)
        firstp = np.repeat(np.cumsum(m) - m, m)
        col = np.repeat(c0, m) + (np.arange(tri_p.size) - firstp)
        yield tri_p, np.repeat(row, m) * R + col


# --------------------------------------------------------------------------
# closest point


def closest_barycentrics(txy: np.ndarray, tri: np.ndarray,
                         p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Barycentrics of the point of each triangle closest to ``p``, and the distance.

    Parameters
    ----------
    txy : (T, 3, 2) float64 texel-space triangles (non-degenerate)
    tri : (N,) int triangle per query
    p : (N, 2) float64 query points

    Returns
    -------
    bary : (N, 3) float64
        ≥ 0, summing to 1 (clamped to the triangle).
    dist : (N,) float64
        Distance in texels from ``p`` to the triangle; exactly 0 inside.
    """
    v = txy[tri]
    a, b, c = v[:, 0], v[:, 1], v[:, 2]

    def cross(u, w):
        return u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]

    area2 = cross(b - a, c - a)
    l0 = cross(b - p, c - p) / area2
    l1 = cross(c - p, a - p) / area2
    l2 = 1.0 - l0 - l1
    bary = np.stack([l0, l1, l2], 1)
    inside = (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
    dist = np.zeros(len(tri))
    out = np.flatnonzero(~inside)
    if out.size:
        po, vo = p[out], v[out]
        best_d = np.full(out.size, np.inf)
        best_b = np.zeros((out.size, 3))
        for i, j in ((0, 1), (1, 2), (2, 0)):
            s, e = vo[:, i], vo[:, j]
            d = e - s
            den = (d * d).sum(1)
            t = np.clip(((po - s) * d).sum(1) / np.where(den > 0, den, 1.0), 0.0, 1.0)
            q = s + t[:, None] * d
            dd = ((po - q) ** 2).sum(1)
            better = dd < best_d
            best_d = np.where(better, dd, best_d)
            bb = np.zeros((out.size, 3))
            bb[:, i] = 1.0 - t
            bb[:, j] = t
            best_b[better] = bb[better]
        bary[out] = best_b
        dist[out] = np.sqrt(best_d)
    return bary, dist


# --------------------------------------------------------------------------
# rasterize




def bary_coefficients(txy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, 3, 2) triangles → (T, 3, 3) ``coef`` with ``bary_i(x, y) = coef[i] · (x, y, 1)``.

    Zero for invalid (degenerate) triangles.
    """
    a, b, c = txy[:, 0], txy[:, 1], txy[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    inv = np.where(valid, 1.0 / np.where(valid, area2, 1.0), 0.0)
    coef = np.zeros((len(txy), 3, 3))
    for i, (p, q) in enumerate(((b, c), (c, a), (a, b))):
        # bary_i = cross(q − p, X − p) / area2 (the edge opposite vertex i)
        coef[:, i, 0] = -(q[:, 1] - p[:, 1]) * inv
        coef[:, i, 1] = (q[:, 0] - p[:, 0]) * inv
        coef[:, i, 2] = ((q[:, 1] - p[:, 1]) * p[:, 0] - (q[:, 0] - p[:, 0]) * p[:, 1]) * inv
    return coef


def _border_edges(txy: np.ndarray) -> np.ndarray:
    """(T, 3) bool: whether the UV edge opposite each corner is a chart border (no other triangle has it)."""
    key = np.round(np.asarray(txy, np.float64) * 2 ** 20).astype(np.int64)     # (T, 3, 2)
    ends = [(key[:, (i + 1) % 3], key[:, (i + 2) % 3]) for i in range(3)]
    # each edge as (lower end, higher end) in lexicographic order, so both windings give one key
    edges = [np.where((a[:, :1] < b[:, :1]) | ((a[:, :1] == b[:, :1]) & (a[:, 1:] <= b[:, 1:])),
                      np.concatenate([a, b], 1), np.concatenate([b, a], 1)) for a, b in ends]   # (T, 4) each
    flat = np.concatenate(edges)                                                 # (3T, 4)
    _, inverse, counts = np.unique(flat, axis=0, return_inverse=True, return_counts=True)
    return (counts[inverse.ravel()] == 1).reshape(3, -1).T


def _inset_edges(b: np.ndarray, clamped: np.ndarray, tri_pts: np.ndarray, all_pts: np.ndarray) -> np.ndarray:
    """Barycentrics of the ``clamped`` texels (centre outside their triangle, or on a chart border: the point
    on its edge) moved :data:`EDGE_INSET` of the mesh's size into the triangle (at most INSET_CAP of the way to its
    centroid; module docs, "Off the edges")."""
    on_edge = clamped & (b <= 0.0).any(axis=1)
    if not on_edge.any():
        return b
    # the mesh's diameter about its centroid: unlike a world box's diagonal it does not change with rotation
    size = 2.0 * float(np.linalg.norm(all_pts - all_pts.mean(axis=0), axis=1).max()) if len(all_pts) else 0.0
    pts = tri_pts[on_edge]                                                  # (E, 3, 3)
    here = np.einsum("ej,ejk->ek", b[on_edge], pts)
    away = np.linalg.norm(pts.mean(axis=1) - here, axis=1)
    # the share of the way to the centroid that moves the point EDGE_INSET · size (a scalar per texel)
    step = np.minimum(EDGE_INSET * size * np.reciprocal(np.maximum(away, 1e-300)), INSET_CAP)[:, None]
    out = b.copy()
    out[on_edge] = (1.0 - step) * b[on_edge] + step / 3.0
    return out


def rasterize(mesh, uv: np.ndarray, resolution: int, report: Reporter | None = None) -> GBuffer:
    """Rasterize ``mesh`` in UV space with conservative coverage.

    Parameters
    ----------
    mesh : prtusd.usd.mesh.Mesh
        Uses ``points``, ``face_vertex_indices``, ``triangles`` (corner
        indices) and ``normals`` (per corner).
    uv : (C, 2) float
        One ``st`` value per face-vertex corner.
    resolution : int
        R of the R × R texture.
    report : Reporter, optional
        Progress (``gbuffer`` task, in triangles).

    Returns
    -------
    GBuffer
        See the module docstring for the conventions.

    Raises
    ------
    PrtError
        ``uv`` of the wrong shape or holding NaN/Inf, or a bad resolution.
    """
    report = ensure(report)
    R = int(resolution)
    if R < 1:
        raise PrtError(f"texture resolution must be positive, got {resolution}")
    uv = np.asarray(uv, dtype=np.float64)
    corners = len(mesh.face_vertex_indices)
    if uv.shape != (corners, 2):
        raise PrtError(f"UVs of {mesh.path} must be ({corners}, 2), got {uv.shape}")
    if not np.isfinite(uv).all():
        raise PrtError(f"UVs of {mesh.path} hold NaN or Inf")
    tris = np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3)
    T = len(tris)
    txy = texel_coords(uv, R)[tris]                       # (T, 3, 2)
    valid = nondegenerate(txy)
    skipped = int(T - np.count_nonzero(valid))
    if skipped:
        ensure(report).warn(f"{skipped} triangle(s) of {mesh.path} have no UV area: they get no texels "
                            "of their own and show the texel their collapsed UVs land on")

    # barycentrics as affine functions of (x, y): bary = coef @ (x, y, 1)
    coef = bary_coefficients(txy, valid)
    best_d = np.full(R * R, np.inf)
    best_t = np.full(R * R, -1, dtype=np.int64)
    best_b = np.zeros((R * R, 3))
    held = np.zeros(R * R, dtype=bool)                  # scratch: a centre-holding pair seen
    report.begin("gbuffer", T, "triangles")
    done = 0
    for tri, pix in coverage_pairs(txy, R, valid):
        advanced = int(tri[-1]) + 1 - done
        if advanced > 0:
            report.advance(advanced)
            done += advanced
        cx = (pix % R + 0.5).astype(np.float64)
        cy = (pix // R + 0.5).astype(np.float64)
        c = coef[tri]
        bary = c[:, :, 0] * cx[:, None] + c[:, :, 1] * cy[:, None] + c[:, :, 2]
        inside = (bary[:, 0] >= 0) & (bary[:, 1] >= 0) & (bary[:, 2] >= 0)
        dist = np.zeros(len(tri))
        # outside pairs matter only where no pair (so far) holds the centre
        held[pix[inside]] = True
        need = np.flatnonzero(~inside & ~held[pix] & (best_d[pix] > 0))
        held[pix[inside]] = False
        if need.size:
            nb, nd = closest_barycentrics(txy, tri[need], np.stack([cx[need], cy[need]], 1))
            bary[need] = nb
            dist[need] = nd
        keep_mask = inside.copy()
        keep_mask[need] = True
        keep = np.flatnonzero(keep_mask)
        tri, pix, bary, dist = tri[keep], pix[keep], bary[keep], dist[keep]
        if tri.size == 0:
            continue
        # Best pair per texel inside this chunk: nearest, then lowest triangle.
        order = np.lexsort((tri, dist, pix))
        ps = pix[order]
        head = order[np.r_[True, ps[1:] != ps[:-1]]]
        hp = pix[head]
        # Chunks come in triangle order, so an equal distance keeps the earlier.
        win = dist[head] < best_d[hp]
        hp, head = hp[win], head[win]
        best_d[hp] = dist[head]
        best_t[hp] = tri[head]
        best_b[hp] = bary[head]
    if done < T:
        report.advance(T - done)
    report.end()

    mask = best_t >= 0
    idx = np.flatnonzero(mask)
    t = best_t[idx]
    b = best_b[idx]
    b = np.clip(b, 0.0, 1.0)
    b /= b.sum(1, keepdims=True)

    corner_pts = np.asarray(mesh.points, dtype=np.float64)[np.asarray(mesh.face_vertex_indices)]
    on_border = (b <= 0.0) & _border_edges(txy)[t]          # the zero's opposite edge is a chart border
    b = _inset_edges(b, (best_d[idx] > 0) | on_border.any(axis=1), corner_pts[tris[t]], corner_pts)
    corner_nrm = np.asarray(mesh.normals, dtype=np.float64)
    # per triangle (only those that won a texel): face normal and world area per texel
    used, t_local = np.unique(t, return_inverse=True)
    tp = corner_pts[tris[used]]                           # (U, 3, 3)
    face = np.cross(tp[:, 1] - tp[:, 0], tp[:, 2] - tp[:, 0])
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), face.shape)
    tri_geo = unit(face, unit(corner_nrm[tris[used]].sum(1), z))
    tv = txy[used]
    e1, e2 = tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])   # > 0: valid triangles only
    tri_texel_area = 0.5 * np.linalg.norm(face, axis=1) / uv_area
    # per texel: interpolation
    ct = tris[t]                                          # (N, 3) corners
    position = (b[:, 0:1] * corner_pts[ct[:, 0]] + b[:, 1:2] * corner_pts[ct[:, 1]]
                + b[:, 2:3] * corner_pts[ct[:, 2]])
    nrm_interp = (b[:, 0:1] * corner_nrm[ct[:, 0]] + b[:, 1:2] * corner_nrm[ct[:, 1]]
                  + b[:, 2:3] * corner_nrm[ct[:, 2]])
    geo = tri_geo[t_local.ravel()]
    shading = unit(nrm_interp, geo)

    def image(values, dtype, width):
        out = np.zeros((R * R, width) if width else R * R, dtype=dtype)
        out[idx] = values
        return out.reshape((R, R, width) if width else (R, R))

    return GBuffer(
        resolution=R,
        mask=mask.reshape(R, R),
        position=image(position, np.float64, 3),
        normal=image(shading, np.float32, 3),
        geo_normal=image(geo, np.float32, 3),
        triangle=image(t, np.int32, 0) - (~mask.reshape(R, R)).astype(np.int32),
        bary=image(b, np.float32, 3),
        texel_area=image(tri_texel_area[t_local.ravel()], np.float32, 0),
    )


def texel_world_size(gbuf: GBuffer) -> np.ndarray:
    """(R, R) float32 world length of a texel's side on its surface (√ ``texel_area``; 0 empty).

    The scale of one texel's footprint, for offsets relative to the sampling
    density (e.g. ray origins, dilation in world units).
    """
    return np.sqrt(gbuf.texel_area).astype(np.float32)


# --------------------------------------------------------------------------
# dilation

_NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def dilate(values: np.ndarray, mask: np.ndarray,
           texels: int = DILATE_TEXELS) -> tuple[np.ndarray, np.ndarray]:
    """Fill empty texels from covered neighbours, ring by ring.

    Ring k (k = 1…``texels``) is every texel outside the current mask with at
    least one covered 8-neighbour; each gets the plain average of those
    neighbours (covered at ring k − 1 or before), then joins the mask. The
    result depends only on the inputs (no ordering effects within a ring).

    Parameters
    ----------
    values : (R, R) or (R, R, ...) float
        Texture values; empty texels are ignored on input.
    mask : (R, R) bool
        Covered texels.
    texels : int
        Number of rings (the paper uses 3).

    Returns
    -------
    values : same shape and dtype as the input
        Covered texels unchanged, rings filled, the rest left as they were.
    grown_mask : (R, R) bool
        ``mask`` grown by ``texels`` rings (8-connected).
    """
    values = np.array(values, copy=True)
    if not np.issubdtype(values.dtype, np.floating):
        raise ValueError(f"dilate averages values: expected floats, got {values.dtype}")
    mask = np.asarray(mask, dtype=bool)
    R0, R1 = mask.shape
    if values.shape[:2] != mask.shape:
        raise ValueError(f"values {values.shape} and mask {mask.shape} differ in size")
    flat = values.reshape(R0 * R1, -1)
    grown = mask.copy()
    for _ in range(int(texels)):
        padded = np.pad(grown, 1)
        near = np.zeros_like(grown)
        for dr, dc in _NEIGHBOURS:
            near |= padded[1 + dr:1 + dr + R0, 1 + dc:1 + dc + R1]
        ring = np.flatnonzero((near & ~grown).ravel())
        if ring.size == 0:
            break
        rr, cc = ring // R1, ring % R1
        acc = np.zeros((ring.size, flat.shape[1]), dtype=np.float64)
        count = np.zeros(ring.size)
        for dr, dc in _NEIGHBOURS:
            nr, nc = rr + dr, cc + dc
            inb = (nr >= 0) & (nr < R0) & (nc >= 0) & (nc < R1)
            src = np.where(inb, nr * R1 + nc, 0)
            use = inb & grown.ravel()[src]
            acc += np.where(use[:, None], flat[src], 0.0)
            count += use
        flat[ring] = (acc / count[:, None]).astype(flat.dtype)
        grown.flat[ring] = True
    return flat.reshape(values.shape), grown
