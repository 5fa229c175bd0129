"""UV-space G-buffer (prtusd.geometry.gbuffer): conservative coverage, surface points, dilation.

References are independent of the code under test: coverage against a
per-texel separating-axis test written out here, surface points against the
closed form of a plane whose UVs are its xy, dilation against a per-texel
loop. Tolerances: ``EXACT`` (1e-12) for float64 arithmetic on unit-sized
values; ``F32`` (2e-6) where the result is stored as float32.
"""

from __future__ import annotations

import numpy as np
import pytest

from prtusd.core.errors import PrtError
from prtusd.geometry import gbuffer as gb
from prtusd.usd.mesh import Mesh

EXACT = 1e-12
F32 = 2e-6


def make_mesh(points, uv, triangles, normals=None) -> tuple[Mesh, np.ndarray]:
    """A triangle mesh whose corners are 3·T (one per triangle slot)."""
    points = np.asarray(points, float)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    T = len(triangles)
    fvi = triangles.ravel().astype(np.int32)
    corners = np.arange(3 * T, dtype=np.int32).reshape(-1, 3)
    if normals is None:
        p = points[triangles]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        normals = np.repeat(n, 3, axis=0)
    mesh = Mesh("/test", points, np.full(T, 3, np.int32), fvi, corners, np.arange(T, dtype=np.int32),
                np.asarray(normals, np.float32), np.zeros(T, np.int32))
    uv = np.asarray(uv, float)
    uv = uv[fvi] if len(uv) == len(points) else uv
    return mesh, uv


def quad_mesh(scale=1.0):
    """Unit square in z = 0, uv = xy (two CCW triangles), world scaled by ``scale``."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    return make_mesh(pts * scale, pts[:, :2], [[0, 1, 2], [0, 2, 3]])


def sat_overlap(tri_xy: np.ndarray, r: int, c: int) -> bool:
    """Closed texel square [c, c+1] × [r, r+1] meets the closed triangle (separating axes)."""
    square = np.array([[c, r], [c + 1, r], [c + 1, r + 1], [c, r + 1]], float)
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    for i in range(3):
        e = tri_xy[(i + 1) % 3] - tri_xy[i]
        axes.append(np.array([-e[1], e[0]]))
    for a in axes:
        p, q = tri_xy @ a, square @ a
        if p.max() < q.min() or q.max() < p.min():
            return False
    return True


# -- coverage ----------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_single_triangle_coverage_is_exactly_the_overlapping_texels(seed):
    rng = np.random.default_rng(seed)
    R = 20
    # random triangles, some reaching outside the image, one a thin sliver
    uv = rng.uniform(-0.2, 1.2, (3, 2))
    if seed == 5:
        uv = np.array([[0.05, 0.1], [0.93, 0.8], [0.5, 0.45 + 1e-3]])
    mesh, uvc = make_mesh(np.c_[uv, np.zeros(3)], uv, [[0, 1, 2]])
    g = gb.rasterize(mesh, uvc, R)
    xy = np.c_[uv[:, 0] * R, (1 - uv[:, 1]) * R]
    expect = np.array([[sat_overlap(xy, r, c) for c in range(R)] for r in range(R)])
    assert expect.any()
    np.testing.assert_array_equal(g.mask, expect)
    assert g.covered == expect.sum()
    assert (g.triangle[g.mask] == 0).all() and (g.triangle[~g.mask] == -1).all()


def test_progress_counts_every_triangle(recorder):
    mesh, uv = quad_mesh()
    gb.rasterize(mesh, uv, 16, report=recorder)
    assert recorder.tasks == [("gbuffer", 2)] and recorder.done["gbuffer"] == 2


def test_surface_points_lie_on_their_triangle():
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(12, 3))
    tris = rng.permutation(12).reshape(4, 3)
    uv = rng.uniform(0.05, 0.95, (12, 2))
    mesh, uvc = make_mesh(pts, uv, tris)
    g = gb.rasterize(mesh, uvc, 32)
    b = g.bary[g.mask].astype(float)
    assert (b >= 0).all()
    np.testing.assert_allclose(b.sum(1), 1.0, atol=F32)
    t = g.triangle[g.mask]
    corner_pts = mesh.points[mesh.face_vertex_indices][mesh.triangles[t]]
    np.testing.assert_allclose(g.position[g.mask], np.einsum("nk,nkd->nd", b, corner_pts), atol=1e-5)
    # texels whose centre is outside every triangle get a point just inside an edge: EDGE_INSET of the
    # mesh's size in, never more than INSET_CAP of the way to the centroid
    R = 32
    rr, cc = np.nonzero(g.mask)
    centre = np.c_[cc + 0.5, rr + 0.5]
    xy = gb.texel_coords(uvc, R)[mesh.triangles[t]]
    _, dist = gb.closest_barycentrics(xy, np.arange(len(t)), centre)
    on_edge = dist > 0
    assert on_edge.any()
    size = 2 * np.linalg.norm(mesh.points - mesh.points.mean(0), axis=1).max()
    here = g.position[g.mask][on_edge]
    tri_pts = corner_pts[on_edge]
    edge_dist = np.min([np.linalg.norm(np.cross(here - tri_pts[:, i], tri_pts[:, (i + 1) % 3] - tri_pts[:, i]), axis=1)
                        / np.linalg.norm(tri_pts[:, (i + 1) % 3] - tri_pts[:, i], axis=1) for i in range(3)], axis=0)
    assert (edge_dist > 0).all() and (edge_dist < 2 * gb.EDGE_INSET * size).all()
    assert (b[on_edge].min(1) > 0).all()


def test_quad_with_uv_equal_xy_maps_texel_centres_to_world_exactly():
    R = 64
    mesh, uv = quad_mesh()
    g = gb.rasterize(mesh, uv, R)
    assert g.mask.all() and g.covered == R * R
    r, c = np.mgrid[0:R, 0:R]
    expect = np.stack([(c + 0.5) / R, 1 - (r + 0.5) / R, np.zeros((R, R))], -1)
    np.testing.assert_allclose(g.position, expect, atol=EXACT)
    np.testing.assert_allclose(g.geo_normal, np.broadcast_to([0, 0, 1], (R, R, 3)), atol=F32)
    np.testing.assert_allclose(g.normal, g.geo_normal, atol=F32)
    # world area per texel: the square has area 1, spread over R² texels
    np.testing.assert_allclose(g.texel_area, 1.0 / R**2, rtol=F32)


def test_world_scale_and_winding_reach_texel_area_and_face_normal():
    R = 16
    mesh, uv = quad_mesh(scale=2.0)
    mesh.triangles = mesh.triangles[:, [0, 2, 1]].copy()   # clockwise: front is −z
    g = gb.rasterize(mesh, uv, R)
    np.testing.assert_allclose(g.texel_area[g.mask], 4.0 / R**2, rtol=F32)
    np.testing.assert_allclose(gb.texel_world_size(g)[g.mask], 2.0 / R, rtol=F32)
    np.testing.assert_allclose(g.geo_normal[g.mask], np.broadcast_to([0, 0, -1], (R * R, 3)), atol=F32)


def test_normals_are_interpolated_and_unit():
    R = 32
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    nrm = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1]], float)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    mesh, uv = make_mesh(pts, pts[:, :2], [[0, 1, 2]], normals=nrm)
    g = gb.rasterize(mesh, uv, R)
    n = g.normal[g.mask].astype(float)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=F32)
    b = g.bary[g.mask].astype(float)
    expect = b @ nrm
    expect /= np.linalg.norm(expect, axis=1, keepdims=True)
    np.testing.assert_allclose(n, expect, atol=1e-5)
    # at the interior texel centres bary are the uv themselves (uv = xy)
    p = g.position[g.mask]
    inside = b.min(1) > 0
    np.testing.assert_allclose(b[inside, 1:], p[inside, :2], atol=1e-6)
    assert np.ptp(n[:, 0]) > 0.5                    # the normals really vary


def test_centre_containing_triangle_wins_then_nearest_then_lowest_index():
    R = 8                                           # texel (0, 0) is u ∈ [0, 1/8], v ∈ [7/8, 1]
    uv = np.array([[0.125, 0.875], [0.3, 0.875], [0.125, 0.7],     # t0: touches texel (0,0) at a corner
                   [0.01, 0.99], [0.12, 0.99], [0.01, 0.88],       # t1: holds its centre (1/16, 15/16)
                   [0.01, 0.99], [0.12, 0.99], [0.01, 0.88],       # t2: duplicate of t1
                   [0.24, 0.95], [0.4, 0.95], [0.4, 0.99],         # t3: pokes into texel (0, 1)
                   [0.24, 0.95], [0.4, 0.95], [0.4, 0.99]])        # t4: duplicate of t3
    mesh, uvc = make_mesh(np.c_[uv, np.zeros(15)], uv, np.arange(15).reshape(5, 3))
    g = gb.rasterize(mesh, uvc, R)
    assert g.triangle[0, 0] == 1          # holds the centre; t0 only touches; t2 loses the tie
    assert g.triangle[1, 1] == 0          # only t0
    # texel (0, 1), centre (0.1875, 0.9375): t0 is 0.0625 away (its top edge), t3 0.054
    assert g.triangle[0, 1] == 3
    size = 2 * np.linalg.norm(mesh.points - mesh.points.mean(0), axis=1).max()       # its corner (0.24, 0.95), moved just inside
    np.testing.assert_allclose(g.position[0, 1, :2], [0.24, 0.95], atol=1.01 * gb.EDGE_INSET * size)
    assert (g.bary[0, 1] > 0).all()
    np.testing.assert_allclose(g.bary[0, 1], [1, 0, 0], atol=1e-3)


def test_zero_uv_area_triangles_are_skipped_without_nan():
    R = 16
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], float)
    # triangle 2 is collinear in UV (and 3 collapses to a point) but has world area
    mesh, uvc = make_mesh(pts, uv, [[0, 1, 2], [0, 2, 3], [0, 4, 2], [4, 4, 4]])
    g = gb.rasterize(mesh, uvc, R)
    assert g.mask.all()
    assert set(np.unique(g.triangle)) <= {0, 1}
    for a in (g.position, g.normal, g.geo_normal, g.bary, g.texel_area):
        assert np.isfinite(a).all()


def test_bad_uv_input_is_a_prt_error():
    mesh, uv = quad_mesh()
    with pytest.raises(PrtError):
        gb.rasterize(mesh, uv[:-1], 8)
    bad = uv.copy()
    bad[0, 0] = np.nan
    with pytest.raises(PrtError):
        gb.rasterize(mesh, bad, 8)


def test_large_triangles_are_chunked_consistently():
    """The same coverage whatever the chunk size (chunks split a triangle's rows)."""
    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 1, (30, 2))
    tris = np.arange(30).reshape(10, 3)
    mesh, uvc = make_mesh(np.c_[uv, np.zeros(30)], uv, tris)
    xy = gb.texel_coords(uvc, 48)[mesh.triangles]
    whole = np.concatenate([np.c_[t, p] for t, p in gb.coverage_pairs(xy, 48, chunk=1 << 30)])
    small = np.concatenate([np.c_[t, p] for t, p in gb.coverage_pairs(xy, 48, chunk=37)])
    np.testing.assert_array_equal(whole, small)
    assert (np.diff(small[:, 0]) >= 0).all()


# -- dilation ----------------------------------------------------------------


def reference_dilate(values, mask, rings):
    values = values.astype(float).copy()
    mask = mask.copy()
    R0, R1 = mask.shape
    for _ in range(rings):
        new = {}
        for r in range(R0):
            for c in range(R1):
                if mask[r, c]:
                    continue
                nb = [values[rr, cc] for rr in range(r - 1, r + 2) for cc in range(c - 1, c + 2)
                      if 0 <= rr < R0 and 0 <= cc < R1 and (rr, cc) != (r, c) and mask[rr, cc]]
                if nb:
                    new[r, c] = np.mean(nb, axis=0)
        for (r, c), v in new.items():
            values[r, c] = v
            mask[r, c] = True
    return values, mask


def test_dilation_matches_a_per_texel_reference_and_keeps_covered_texels():
    rng = np.random.default_rng(11)
    R = 24
    mask = np.zeros((R, R), bool)
    mask[5:9, 4:12] = True
    mask[15, 18] = True
    mask[0, 0] = True
    values = rng.normal(size=(R, R, 4)).astype(np.float32)
    values[~mask] = np.nan                          # empty input texels are ignored
    out, grown = gb.dilate(values, mask, texels=3)
    ref_v, ref_m = reference_dilate(np.nan_to_num(values), mask, 3)
    np.testing.assert_array_equal(grown, ref_m)
    np.testing.assert_allclose(out[grown], ref_v[grown], atol=F32)   # float32 rounding of each ring
    np.testing.assert_array_equal(out[mask], values[mask])  # bit for bit
    assert np.isnan(out[~grown]).all()              # beyond 3 rings: untouched
    assert out.dtype == values.dtype


def test_dilation_fills_exactly_three_chebyshev_rings():
    R = 32
    mask = np.zeros((R, R), bool)
    mask[16, 16] = True
    out, grown = gb.dilate(np.full((R, R), 2.0), mask, texels=3)
    r, c = np.mgrid[0:R, 0:R]
    np.testing.assert_array_equal(grown, np.maximum(abs(r - 16), abs(c - 16)) <= 3)
    assert (out[grown] == 2.0).all()
    _, grown1 = gb.dilate(np.zeros((R, R)), mask, texels=1)
    assert grown1.sum() == 9


def test_dilating_a_rasterized_plane_border():
    """Chart-edge texels are covered; dilation then adds whole rings around the footprint."""
    R = 32
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    uv = 0.25 + 0.5 * pts[:, :2]                    # the square [0.25, 0.75]²: texels 8…23
    mesh, uvc = make_mesh(pts, uv, [[0, 1, 2], [0, 2, 3]])
    g = gb.rasterize(mesh, uvc, R)
    r, c = np.mgrid[0:R, 0:R]
    # edges at texel boundaries 8 and 24 touch texels 7 and 24 too (closed squares)
    box = (r >= 7) & (r <= 24) & (c >= 7) & (c <= 24)
    np.testing.assert_array_equal(g.mask, box)
    assert (g.bary[g.mask] >= 0).all()
    pos, grown = gb.dilate(g.position, g.mask, texels=3)
    np.testing.assert_array_equal(grown, (r >= 4) & (r <= 27) & (c >= 4) & (c <= 27))
    assert np.isfinite(pos[grown]).all()
