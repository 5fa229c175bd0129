"""Lightmap UVs (prtusd.geometry.uv_atlas): coherent polygons, no overlap, padding, determinism.

Meshes are built here as plain :class:`prtusd.usd.mesh.Mesh` objects (fan
triangulated over corners, as the reader does). The checks are independent
of the packer: overlap by rasterizing (:func:`prtusd.geometry.uv_verify.uv_overlap_fraction`,
itself tested on hand-made layouts), padding by dilating each chart's texel
mask with scipy and intersecting it with the other charts, polygon coherence
by the affine map of each planar polygon. Tolerances: ``AFFINE`` (1e-4 of
the atlas) for float32 UVs of planar polygons.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from prtusd.core.errors import PrtError
from prtusd.core.progress import RecordingReporter
from prtusd.geometry import gbuffer as gb
from prtusd.geometry import uv_atlas as U
from prtusd.geometry import uv_coherence, uv_verify
from prtusd.usd.mesh import Mesh

AFFINE = 1e-4      # float32 UVs (2^-24 relative) of an atlas of size 1, with margin
R = 256


# -- meshes ------------------------------------------------------------------


def polygon_mesh(points, counts, fvi) -> Mesh:
    points = np.asarray(points, float)
    counts = np.asarray(counts, np.int32)
    fvi = np.asarray(fvi, np.int32)
    tris, tface = [], []
    start = 0
    for f, n in enumerate(counts):
        for k in range(1, n - 1):
            tris.append([start, start + k, start + k + 1])
            tface.append(f)
        start += n
    tris = np.array(tris, np.int32).reshape(-1, 3)
    p = points[fvi][tris]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    normals = np.zeros((len(fvi), 3))
    normals[tris.ravel()] = np.repeat(n, 3, axis=0)
    return Mesh("/test", points, counts, fvi, tris, np.array(tface, np.int32),
                normals.astype(np.float32), np.zeros(len(counts), np.int32))


def quad_grid(n=4, m=3, jitter=0.0, seed=0) -> Mesh:
    x, y = np.meshgrid(np.arange(n + 1, dtype=float), np.arange(m + 1, dtype=float))
    pts = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)] / max(n, m)
    pts[:, 2] += np.random.default_rng(seed).normal(0, jitter, len(pts))
    i = (np.arange(m)[:, None] * (n + 1) + np.arange(n)[None]).ravel()
    quads = np.stack([i, i + 1, i + n + 2, i + n + 1], 1)
    return polygon_mesh(pts, np.full(len(quads), 4), quads.ravel())


def cube() -> Mesh:
    pts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * 0.5
    faces = [[4, 6, 7, 5], [0, 1, 3, 2], [2, 3, 7, 6], [0, 4, 5, 1], [1, 5, 7, 3], [0, 2, 6, 4]]
    return polygon_mesh(pts, np.full(6, 4), np.ravel(faces))


def uv_sphere(segments=24, rings=12, jitter=0.0, seed=0) -> Mesh:
    th = np.pi * np.arange(1, rings) / rings
    ph = 2 * np.pi * np.arange(segments) / segments
    ring_pts = np.stack([np.sin(th)[:, None] * np.cos(ph), np.sin(th)[:, None] * np.sin(ph),
                         np.repeat(np.cos(th)[:, None], segments, 1)], -1).reshape(-1, 3)
    pts = np.concatenate([[[0, 0, 1]], ring_pts, [[0, 0, -1]]])
    pts = pts + np.random.default_rng(seed).normal(0, jitter, pts.shape)
    bottom = len(pts) - 1

    def ring(r, j):
        return 1 + r * segments + j % segments

    counts, fvi = [], []
    for j in range(segments):
        counts.append(3)
        fvi += [0, ring(0, j), ring(0, j + 1)]
    for r in range(rings - 2):
        for j in range(segments):
            counts.append(4)
            fvi += [ring(r, j), ring(r + 1, j), ring(r + 1, j + 1), ring(r, j + 1)]
    for j in range(segments):
        counts.append(3)
        fvi += [bottom, ring(rings - 2, j + 1), ring(rings - 2, j)]
    return polygon_mesh(pts, counts, fvi)


# -- checks ------------------------------------------------------------------


def face_corners(mesh: Mesh) -> list[np.ndarray]:
    starts = np.r_[0, np.cumsum(mesh.face_vertex_counts)[:-1]]
    return [np.arange(s, s + n) for s, n in zip(starts, mesh.face_vertex_counts)]


def signed_areas(uv, tris):
    u = np.asarray(uv, float)[tris]
    return (u[:, 1, 0] - u[:, 0, 0]) * (u[:, 2, 1] - u[:, 0, 1]) - \
        (u[:, 2, 0] - u[:, 0, 0]) * (u[:, 1, 1] - u[:, 0, 1])


def assert_valid_atlas(mesh: Mesh, res: U.UVResult, planar: bool):
    uv = res.uv
    assert uv.dtype == np.float32 and uv.shape == (len(mesh.face_vertex_indices), 2)
    assert np.isfinite(uv).all() and uv.min() >= 0 and uv.max() <= 1
    assert res.charts >= 1 and res.resolution == R
    # every polygon's triangles lie in one chart, with one orientation
    chart = res.chart.astype(np.int64)
    assert (chart >= 0).all()
    per_face = [np.unique(chart[mesh.tri_face == f]) for f in range(len(mesh.face_vertex_counts))]
    assert all(len(c) == 1 for c in per_face)
    s = signed_areas(uv, mesh.triangles)
    assert (s != 0).all()
    for f in range(len(mesh.face_vertex_counts)):
        sf = s[mesh.tri_face == f]
        assert (sf > 0).all() or (sf < 0).all()
    # planar polygons: the UV map is affine over the whole polygon
    if planar:
        for f, corners in enumerate(face_corners(mesh)):
            t = mesh.triangles[np.flatnonzero(mesh.tri_face == f)[0]]
            p = mesh.points[mesh.face_vertex_indices[t]]
            e1, e2 = p[1] - p[0], p[2] - p[0]
            G = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
            d = mesh.points[mesh.face_vertex_indices[corners]] - p[0]
            ab = np.linalg.solve(G, np.stack([d @ e1, d @ e2]))
            u = uv[t].astype(float)
            pred = u[0] + ab[0][:, None] * (u[1] - u[0]) + ab[1][:, None] * (u[2] - u[0])
            np.testing.assert_allclose(uv[corners], pred, atol=AFFINE)
    # no overlap, by the checker, with the packer's charts and with charts from UV alone
    assert uv_verify.uv_overlap_fraction(uv, mesh.triangles, R, chart=chart) == 0.0
    assert uv_verify.uv_overlap_fraction(uv, mesh.triangles, R) == 0.0
    assert res.overlap == 0.0 and res.incoherent_polygons == 0


def chart_masks(mesh: Mesh, uv, chart, res=R):
    xy = gb.texel_coords(uv, res)[mesh.triangles]
    masks = np.zeros((int(chart.max()) + 1, res * res), bool)
    for tri, pix in gb.coverage_pairs(xy, res):
        masks[chart[tri], pix] = True
    return masks.reshape(-1, res, res)


def assert_padding(mesh: Mesh, res: U.UVResult):
    """Each chart's footprint grown by ``padding`` rings meets no other chart."""
    masks = chart_masks(mesh, res.uv, res.chart)
    owner = np.full((R, R), -1)
    for k, m in enumerate(masks):
        assert not (owner[m] >= 0).any()          # footprints are disjoint
        owner[m] = k
    ring = np.ones((3, 3), bool)
    for k, m in enumerate(masks):
        grown = ndimage.binary_dilation(m, ring, iterations=res.padding)
        assert not ((owner >= 0) & (owner != k) & grown).any(), f"chart {k} closer than {res.padding}"


# -- generate_uvs ------------------------------------------------------------


@pytest.mark.parametrize("make, planar", [(quad_grid, True), (cube, True), (uv_sphere, False)],
                         ids=["quad_grid", "cube", "uv_sphere"])
def test_uvs_are_one_per_corner_coherent_and_overlap_free(make, planar):
    mesh = make()
    res = U.generate_uvs(mesh, R)
    assert_valid_atlas(mesh, res, planar)
    assert_padding(mesh, res)
    assert res.padding == U.default_padding(R)
    assert res.separation >= res.padding
    assert 0 < res.utilization < 1


def test_planar_grid_is_one_chart_mapped_by_a_similarity():
    mesh = quad_grid(6, 4)
    res = U.generate_uvs(mesh, R)
    assert res.charts == 1 and res.split_polygons == 0
    # uv = s·Q·xy + t with Q orthogonal: every edge keeps its length ratio
    fvi = mesh.face_vertex_indices
    e_uv = np.diff(res.uv[mesh.triangles].astype(float), axis=1)
    e_xy = np.diff(mesh.points[fvi][mesh.triangles][..., :2], axis=1)
    ratio = np.linalg.norm(e_uv, axis=-1) / np.linalg.norm(e_xy, axis=-1)
    np.testing.assert_allclose(ratio, ratio.mean(), rtol=1e-3)
    # the atlas is used: the chart spans most of the texture along its long side
    assert np.ptp(res.uv, axis=0).max() > 0.8


def test_polygons_that_xatlas_splits_are_made_coherent(recorder):
    """A noisy sphere: its non-planar quads get cut between charts by xatlas."""
    mesh = uv_sphere(32, 16, jitter=0.01)
    res = U.generate_uvs(mesh, R, report=recorder)
    assert res.split_polygons > 0, "xatlas no longer splits this mesh: find another case"
    assert res.incoherent_polygons == 0 and not recorder.warnings
    assert_valid_atlas(mesh, res, planar=False)
    assert_padding(mesh, res)


def test_uvs_are_deterministic():
    mesh = uv_sphere(32, 16, jitter=0.01)
    a = U.generate_uvs(mesh, R)
    b = U.generate_uvs(mesh, R)
    assert a.uv.tobytes() == b.uv.tobytes()
    np.testing.assert_array_equal(a.chart, b.chart)


def test_padding_argument_is_honoured_and_dilation_never_mixes_charts():
    mesh = cube()
    res = U.generate_uvs(mesh, R, padding=10)
    assert res.padding == 10
    assert_padding(mesh, res)
    # with the default padding, 3 rings of dilation of a one-hot chart image stay one-hot
    res = U.generate_uvs(mesh, R)
    masks = chart_masks(mesh, res.uv, res.chart)
    onehot = np.moveaxis(masks, 0, -1).astype(np.float32)
    covered = masks.any(0)
    out, grown = gb.dilate(onehot, covered, texels=gb.DILATE_TEXELS)
    filled = grown & ~covered
    assert filled.any()
    assert ((out[filled] > 0).sum(-1) == 1).all()


def test_degenerate_triangles_and_duplicate_points_do_not_break_uvs():
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],     # a quad
                    [1, 0, 0],                                       # duplicate of point 1
                    [2, 0, 0], [2, 1, 0],                            # quad sharing the duplicate
                    [3, 0, 0], [3, 1e-7, 0], [4, 0, 0],              # sliver
                    [5, 0, 0], [6, 0, 0], [7, 0, 0]], float)         # collinear (zero area)
    counts = [4, 4, 3, 3, 4]
    fvi = [0, 1, 2, 3, 4, 5, 6, 2, 7, 9, 8, 10, 11, 12, 0, 1, 1, 3]   # last quad repeats a point
    mesh = polygon_mesh(pts, counts, fvi)
    res = U.generate_uvs(mesh, 64)
    assert res.uv.shape == (len(fvi), 2)
    assert np.isfinite(res.uv).all() and res.uv.min() >= 0 and res.uv.max() <= 1
    assert res.charts >= 1
    # the two real quads are valid and disjoint
    good = np.isin(mesh.tri_face, [0, 1])
    s = signed_areas(res.uv, mesh.triangles[good])
    assert (np.abs(s) > 0).all()


def test_no_triangles_gives_zero_uvs():
    mesh = polygon_mesh(np.zeros((3, 3)), [3], [0, 1, 2])
    mesh.triangles = np.zeros((0, 3), np.int32)
    mesh.tri_face = np.zeros(0, np.int32)
    res = U.generate_uvs(mesh, 64)
    assert res.uv.shape == (3, 2) and not res.uv.any() and res.charts == 0


def test_bad_input_is_a_prt_error():
    mesh = cube()
    mesh.points = mesh.points.copy()
    mesh.points[0, 0] = np.nan
    with pytest.raises(PrtError, match="NaN"):
        U.generate_uvs(mesh, R)
    with pytest.raises(PrtError):
        U.generate_uvs(cube(), 2)
    with pytest.raises(PrtError):
        U.generate_uvs(cube(), R, padding=-1)


def test_progress_is_reported(recorder: RecordingReporter):
    U.generate_uvs(cube(), 64, report=recorder)
    names = [t for t, _ in recorder.tasks]
    assert "uv charts" in names and "uv packing" in names


# -- fixer, directly ---------------------------------------------------------


def test_fixer_joins_a_quad_split_between_two_charts():
    """Synthetic split: triangle 1 of quad 0 sits in another chart, far away."""
    mesh = quad_grid(2, 1)                     # quads 0 and 1, unit-ish squares in z = 0
    fvi = mesh.face_vertex_indices
    xy = mesh.points[fvi][mesh.triangles][..., :2] * 10.0      # charts made from xy (scale 10)
    slot_uv = xy.copy()
    chart = np.zeros(len(mesh.triangles), np.int64)
    slot_uv[1] += [50.0, 0.0]                                  # quad 0's second triangle: chart 1
    chart[1] = 1
    fixed, new_chart, split, isolated = uv_coherence.fix_split_polygons(
        mesh.points, fvi, mesh.triangles, mesh.tri_face, len(mesh.face_vertex_counts), slot_uv, chart, 10.0)
    assert split == 1 and isolated == 0
    assert new_chart[0] == new_chart[1] == 0
    # one UV per corner across the triangles of each polygon
    for c in np.unique(mesh.triangles):
        slots = np.argwhere(mesh.triangles == c)
        vals = fixed[slots[:, 0], slots[:, 1]]
        np.testing.assert_allclose(vals, vals[:1].repeat(len(vals), 0), atol=1e-12)
    # planar: the joined quad is exactly the xy layout again
    np.testing.assert_allclose(fixed, xy, atol=1e-9)


def test_fixer_unfolds_a_folded_quad_without_flipping():
    """A quad folded 120° about its diagonal: the affine map would flip one triangle."""
    a = np.deg2rad(120)
    pts = np.array([[0, 0, 0], [1.2, 0, 0], [1, 1, 0], [0, 1, 0]], float)   # triangle 0 is the larger
    d = np.array([1, 1, 0]) / np.sqrt(2)                  # fold point 3 about the diagonal 0–2
    along = (pts[3] @ d) * d
    perp = pts[3] - along
    pts[3] = along + np.cos(a) * perp + np.sin(a) * np.cross(d, perp)
    mesh = polygon_mesh(pts, [4], [0, 1, 2, 3])
    fvi = mesh.face_vertex_indices
    slot_uv = np.zeros((2, 3, 2))
    slot_uv[0] = [[0, 0], [1.2, 0], [1, 1]]                  # triangle 0 in chart 0 (its own xy)
    slot_uv[1] = [[5, 5], [6, 6], [5, 6]]                    # triangle 1 elsewhere, chart 1
    fixed, chart, split, isolated = uv_coherence.fix_split_polygons(
        mesh.points, fvi, mesh.triangles, mesh.tri_face, 1, slot_uv, np.array([0, 1]), 1.0)
    assert split == 1 and isolated == 0 and (chart == 0).all()
    s = signed_areas(fixed.reshape(-1, 2), np.arange(6).reshape(2, 3))
    assert (s > 0).all()
    np.testing.assert_allclose(fixed[1], [[0, 0], [1, 1], [0, 1]], atol=1e-12)
    # the unfolded triangle keeps its 3D edge lengths
    p = mesh.points[fvi][mesh.triangles[1]]
    np.testing.assert_allclose(np.linalg.norm(fixed[1] - np.roll(fixed[1], 1, 0), axis=1),
                               np.linalg.norm(p - np.roll(p, 1, 0), axis=1), atol=1e-12)


# -- checkers ----------------------------------------------------------------


def square(x0, y0, size):
    """Two triangles of an axis-aligned square in st, as (uv (4, 2), triangles (2, 3))."""
    uv = np.array([[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size]], float)
    return uv, np.array([[0, 1, 2], [0, 2, 3]])


def layout(*squares):
    uvs, tris = [], []
    for i, (uv, t) in enumerate(squares):
        tris.append(t + 4 * i)
        uvs.append(uv)
    return np.concatenate(uvs), np.concatenate(tris)


def test_overlap_checker_sees_chart_overlaps_and_folds():
    res = 32
    uv, tris = layout(square(0.1, 0.1, 0.3), square(0.6, 0.6, 0.3))
    assert uv_verify.uv_overlap_fraction(uv, tris, res) == 0.0
    uv, tris = layout(square(0.1, 0.1, 0.3), square(0.3, 0.3, 0.3))
    frac = uv_verify.uv_overlap_fraction(uv, tris, res)
    # conservative footprints: texels 3…12 and 9…19 share 4×4 texels (rows and columns 9…12)
    n1, n2, shared = 10 * 10, 11 * 11, 4 * 4
    assert frac == pytest.approx(shared / (n1 + n2 - shared))
    # a fold inside one chart: the second triangle flipped back over the first
    fold_uv = np.array([[0.1, 0.1], [0.6, 0.1], [0.6, 0.6], [0.5, 0.2]], float)
    assert uv_verify.uv_overlap_fraction(fold_uv, np.array([[0, 1, 2], [0, 2, 3]]), res) > 0
    assert uv_verify.uv_charts(fold_uv, np.array([[0, 1, 2], [0, 2, 3]])).tolist() == [0, 0]


def test_chart_separation_counts_empty_texels():
    res = 32
    # squares covering texel columns 2…7 and 12…17 exactly (edges at texel boundaries 2/8 …)
    for gap in (0, 1, 4, 6):
        a = square(2 / res + 1e-4, 2 / res + 1e-4, 6 / res - 2e-4)
        b = square((8 + gap) / res + 1e-4, 2 / res + 1e-4, 6 / res - 2e-4)
        uv, tris = layout(a, b)
        assert uv_verify.chart_separation(uv, tris, res) == gap
    uv, tris = layout(square(0.1, 0.1, 0.3), square(0.3, 0.3, 0.3))
    assert uv_verify.chart_separation(uv, tris, res) == -1
