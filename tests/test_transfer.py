"""The T0 estimator against closed forms: an open plane and a spherical cap.

Meshes are built directly as scene data (no USD), so these test the estimator
and the ray offsets alone.
"""

import numpy as np
import pytest

from prtusd.bake import transfer
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import sampling, sh
from prtusd.shmath import zonal as zonal_m
from prtusd.usd.light import DomeLight
from prtusd.usd.material import Material
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene


def make_mesh(path, points, triangles, normals=None):
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int32)
    fvi = triangles.reshape(-1).astype(np.int32)
    corners = np.arange(len(fvi), dtype=np.int32).reshape(-1, 3)
    if normals is None:
        p = points[triangles]
        fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        fn /= np.linalg.norm(fn, axis=1, keepdims=True)
        normals = np.repeat(fn, 3, axis=0)
    else:
        normals = np.asarray(normals, dtype=np.float64)[fvi]
    return Mesh(path=path, points=points, face_vertex_counts=np.full(len(triangles), 3, np.int32),
                face_vertex_indices=fvi, triangles=corners, tri_face=np.arange(len(triangles), dtype=np.int32),
                normals=normals.astype(np.float32), face_material=np.zeros(len(triangles), np.int32))


def plane(half, height=0.0):
    pts = [[-half, height, -half], [half, height, -half], [half, height, half], [-half, height, half]]
    # Wound so that the face normal is +Y.
    return make_mesh("/Floor", pts, [[0, 2, 1], [0, 3, 2]])


def sphere(center, radius, n_theta=48, n_phi=96):
    th = np.linspace(0, np.pi, n_theta + 1)
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    dirs = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    pts = np.asarray(center) + radius * dirs
    tris = []
    for i in range(n_theta):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            c, d = a + n_phi, b + n_phi
            tris += [[a, b, d], [a, d, c]]
    tris = np.array(tris)
    p3 = pts[tris]
    area = np.linalg.norm(np.cross(p3[:, 1] - p3[:, 0], p3[:, 2] - p3[:, 0]), axis=1)
    tris = tris[area > 1e-12]
    # Outward winding check: flip where the face normal points inward.
    p3 = pts[tris]
    fn = np.cross(p3[:, 1] - p3[:, 0], p3[:, 2] - p3[:, 0])
    inward = np.einsum("ij,ij->i", fn, p3.mean(1) - center) < 0
    tris[inward] = tris[inward][:, [0, 2, 1]]
    return make_mesh("/Sphere", pts, tris, normals=dirs)


def make_scene(*meshes):
    return Scene(stage_path="<memory>", meshes=list(meshes), materials=[Material(path=None)],
                 dome=DomeLight(path=None, image=None, scale=np.ones(3)), cameras=[])


def bake_points(scene, points, normals, samples, bands, seed=0):
    tracer = Tracer(scene)
    normals = np.asarray(normals, dtype=np.float64)
    return transfer.transfer_tile(tracer, np.asarray(points, np.float64), normals, normals,
                              np.arange(len(points), dtype=np.int64), samples, bands, seed,
                              sampling.string_key("/Floor"),
                              zonal_m.clamped_cosine_zonal(bands))[:, :bands * bands].astype(np.float64)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_open_plane_is_the_clamped_cosine_at_every_scale(scale):
    """Nothing occludes an open plane: T equals c(n) exactly (control variate).

    Zonal values for l = 0..4: sqrt(pi)/2, sqrt(pi/3), sqrt(5 pi)/8, 0, -sqrt(pi)/16,
    rotated to n = +Y by f_lm = sqrt(4 pi/(2l+1)) z_l y_lm(n).
    """
    bands = 5
    scene = make_scene(plane(scale))
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-0.9, 0.9, 200), np.zeros(200), rng.uniform(-0.9, 0.9, 200)] * scale
    normals = np.tile([0.0, 1.0, 0.0], (200, 1))
    t = bake_points(scene, pts, normals, 64, bands)
    zonal = np.array([np.sqrt(np.pi) / 2, np.sqrt(np.pi / 3), np.sqrt(5 * np.pi) / 8, 0.0, -np.sqrt(np.pi) / 16])
    expected = zonal_m.rotate_zonal(zonal, normals[:1])[0]
    # float32 storage of the coefficients is the only error left.
    assert np.allclose(t, expected[None, :], atol=2e-6 * np.abs(expected).max())


def cap_transfer(p, n, center, radius, bands, order=96):
    """SH coefficients of 1_cap(w) max(0, n.w) and their per-ray variances.

    Gauss-Legendre over cos(theta') in [cos(alpha), 1] around the cap axis and
    a uniform rule over phi': the integrand is smooth there, so this is exact
    to float64 rounding for these orders.
    """
    d = center - p
    dist = np.linalg.norm(d)
    axis = d / dist
    cos_a = np.sqrt(1 - (radius / dist) ** 2)
    x, w = np.polynomial.legendre.leggauss(order)
    ct = cos_a + (1 - cos_a) * (x + 1) / 2
    wt = w * (1 - cos_a) / 2
    phi = np.linspace(0, 2 * np.pi, 2 * order, endpoint=False)
    ct, phi = np.meshgrid(ct, phi, indexing="ij")
    weights = (np.broadcast_to(wt[:, None], ct.shape) * (2 * np.pi / phi.shape[1])).ravel()
    st = np.sqrt(1 - ct ** 2)
    t, s = sampling.orthonormal_frames(axis[None])
    dirs = (st * np.cos(phi))[..., None] * t[0] + (st * np.sin(phi))[..., None] * s[0] + ct[..., None] * axis
    dirs = dirs.reshape(-1, 3)
    cos_n = np.maximum(0, dirs @ n)
    y = sh.eval_basis(dirs, bands)
    mean = (weights * cos_n) @ y
    # Estimator X = pi * occluded * y_i with w ~ cos/pi: E[X^2] = pi * integral_cap y_i^2 cos.
    second = np.pi * (weights * cos_n) @ (y ** 2)
    return mean, second - mean ** 2


def test_floor_under_a_sphere_matches_cap_quadrature():
    """A floor point under a floating sphere: T = c(n) - SH(1_cap cos).

    Tolerance per coefficient: 5 standard errors of the iid estimator at N rays
    (the stratified pattern is at least as good), plus float32 storage.
    """
    bands, samples = 5, 256
    center, radius = np.array([0.0, 1.5, 0.0]), 1.0
    scene = make_scene(plane(6.0), sphere(center, radius))
    pts = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, -0.3], [1.2, 0.0, 0.5], [-2.0, 0.0, 1.0]])
    n = np.array([0.0, 1.0, 0.0])
    t = bake_points(scene, pts, np.tile(n, (len(pts), 1)), samples, bands)
    c = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n[None])[0]
    for p, got in zip(pts, t):
        occ, var = cap_transfer(p, n, center, radius, bands)
        expected = c - occ
        tol = 5 * np.sqrt(var / samples) + 1e-5
        assert np.all(np.abs(got - expected) <= tol), (p, got - expected, tol)
        # Band norms (what the issue states): within a few percent.
        for l in range(bands):
            sl = slice(l * l, (l + 1) ** 2)
            ref = np.linalg.norm(expected[sl])
            if ref > 0.05:
                assert abs(np.linalg.norm(got[sl]) - ref) <= 0.03 * ref + np.linalg.norm(tol[sl])


def test_error_shrinks_with_samples():
    """The cap error falls roughly as 1/sqrt(N) (at least 2x from 16 to 256)."""
    bands = 3
    center, radius = np.array([0.0, 1.5, 0.0]), 1.0
    scene = make_scene(plane(6.0), sphere(center, radius))
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-1, 1, 64), np.zeros(64), rng.uniform(-1, 1, 64)]
    n = np.tile([0.0, 1.0, 0.0], (64, 1))
    c = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n[:1])[0]
    ref = np.stack([c - cap_transfer(p, n[0], center, radius, bands)[0] for p in pts])
    err = {s: np.sqrt(np.mean((bake_points(scene, pts, n, s, bands) - ref) ** 2)) for s in (16, 256)}
    assert err[256] < err[16] / 2


def test_results_do_not_depend_on_tiling():
    bands = 3
    scene = make_scene(plane(3.0), sphere(np.array([0.0, 1.5, 0.0]), 1.0))
    tracer = Tracer(scene)
    rng = np.random.default_rng(5)
    pts = np.c_[rng.uniform(-1, 1, 40), np.zeros(40), rng.uniform(-1, 1, 40)]
    n = np.tile([0.0, 1.0, 0.0], (40, 1))
    texels = np.arange(100, 140, dtype=np.int64)
    z = zonal_m.clamped_cosine_zonal(bands)
    whole = transfer.transfer_tile(tracer, pts, n, n, texels, 32, bands, 9, 77, z)
    parts = np.concatenate([transfer.transfer_tile(tracer, pts[s], n[s], n[s], texels[s], 32, bands, 9, 77, z)
                            for s in (slice(0, 13), slice(13, 40))])
    assert np.array_equal(whole, parts)
