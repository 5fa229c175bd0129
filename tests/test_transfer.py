"""The T0 estimator against closed forms: an open plane and a spherical cap.

Meshes are built directly as scene data (no USD, :mod:`prtusd.testing.scenes`),
so these test the estimator and the ray offsets alone.
"""

import numpy as np
import pytest

from prtusd.bake import transfer
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import sampling
from prtusd.shmath import zonal as zonal_m
from prtusd.testing.scenes import cap_transfer, make_scene, plane, sphere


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
        # (The issue states band norms "within a few percent"; the coefficients within tol imply each
        # band's norm within ‖tol_band‖ of the exact one, so a band-norm check adds nothing.)


def test_error_shrinks_with_samples():
    """The cap error falls at least as fast as 1/sqrt(N): from 16 to 256 rays by at least 4, less the
    uncertainty of the measured ratio.

    The rotated Hammersley set is stratified, so it converges at least as fast as iid sampling's
    1/sqrt(N) (for a shadow edge about N^-3/4: measured 8.8 here, and 8.2–9.4 over other seeds and
    texel sets). The bound is one-sided: ratio ≥ 4·(1 − tol). Each RMS is estimated from M texels,
    each rotated independently: with Gaussian errors the mean of M squared errors has relative
    standard error sqrt(2/M), so the RMS has 1/sqrt(2M), and the ratio of two independent ones
    sqrt(1/(2M) + 1/(2M)) = 1/sqrt(M). Texels differ in how much they see of the cap, so M is
    Kish's effective count (Σe²)²/Σe⁴ of the per-texel squared errors (= M when all are alike;
    measured ≈ 170 and 140 of M = 256). tol = 3 of those standard errors (≈ 0.24: the bound ≈ 3.0).
    """
    bands, texels, k_sigma = 3, 256, 3.0
    center, radius = np.array([0.0, 1.5, 0.0]), 1.0
    scene = make_scene(plane(6.0), sphere(center, radius))
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-1, 1, texels), np.zeros(texels), rng.uniform(-1, 1, texels)]
    n = np.tile([0.0, 1.0, 0.0], (texels, 1))
    c = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n[:1])[0]
    ref = np.stack([c - cap_transfer(p, n[0], center, radius, bands)[0] for p in pts])
    sq = {s: ((bake_points(scene, pts, n, s, bands) - ref) ** 2).sum(axis=1) for s in (16, 256)}
    rms = {s: np.sqrt(e.mean()) for s, e in sq.items()}
    m_eff = {s: e.sum() ** 2 / (e ** 2).sum() for s, e in sq.items()}
    assert all(texels / 4 < m <= texels for m in m_eff.values()), m_eff
    tol = k_sigma * np.sqrt(sum(1 / (2 * m) for m in m_eff.values()))
    assert tol < 0.5                                    # the bound says something: ≥ 2
    ratio = rms[16] / rms[256]
    assert ratio >= 4 * (1 - tol), (ratio, 4 * (1 - tol), m_eff)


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
