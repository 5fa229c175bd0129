"""Sample patterns: determinism, frames, and the cosine-weighted distribution."""

import numpy as np
import pytest

from prtusd.shmath import sampling


def test_hash_is_a_pure_function_of_its_key():
    texels = np.arange(1000, dtype=np.int64)
    a = sampling.hash_key(7, 123, texels)
    b = sampling.hash_key(7, 123, texels[::-1])[::-1]
    assert np.array_equal(a, b)                      # order of evaluation does not matter
    assert len(np.unique(a)) == len(a)                # no collisions among 1000 keys
    assert not np.array_equal(a, sampling.hash_key(8, 123, texels))
    assert not np.array_equal(a, sampling.hash_key(7, 124, texels))


def test_uniforms_are_uniform():
    u = sampling.to_unit(sampling.hash_key(1, 2, np.arange(100_000)))
    assert u.min() >= 0.0 and u.max() < 1.0
    # Mean of n iid U(0,1): std 1/sqrt(12 n); 5 sigma.
    assert abs(u.mean() - 0.5) < 5.0 / np.sqrt(12 * len(u))
    counts = np.histogram(u, bins=20, range=(0, 1))[0]
    expected = len(u) / 20
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 43.8                               # chi-square 19 dof, p = 0.001


def test_hammersley_is_stratified():
    pts = sampling.hammersley(256)
    # One point in every 16x16 cell row band and column band (a (0,8,2)-net's
    # elementary intervals of shape 1/16 x 1/16 hold exactly one point).
    cells = (np.floor(pts[:, 0] * 16) * 16 + np.floor(pts[:, 1] * 16)).astype(int)
    assert len(np.unique(cells)) == 256


@pytest.mark.parametrize("normal", [(0, 0, 1), (0, 0, -1), (1, 0, 0), (0.3, -0.4, 0.866)])
def test_frames_are_orthonormal(normal):
    n = np.array([normal], dtype=np.float64)
    n /= np.linalg.norm(n)
    t, s = sampling.orthonormal_frames(n)
    m = np.stack([t[0], s[0], n[0]])
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(m), 1.0)


def test_cosine_directions_follow_cos_over_pi():
    n_samples = 4096
    normal = np.array([[0.48, 0.6, 0.64]])
    normal /= np.linalg.norm(normal)
    pts = sampling.texel_points(n_samples, 3, 5, np.array([11]))
    d = sampling.cosine_directions(pts, normal)[0].astype(np.float64)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-6)
    cos = d @ normal[0]
    assert cos.min() >= -1e-6
    # Under pdf cos/pi: E[cos] = 2/3, Var = 1/2 - 4/9 = 1/18. The iid 5-sigma
    # bound holds a fortiori for the stratified set.
    assert abs(cos.mean() - 2.0 / 3.0) < 5.0 * np.sqrt(1.0 / 18.0 / n_samples)
    # P(theta < 60 deg) = sin^2(60 deg) = 3/4 under cos/pi.
    frac = np.mean(cos > 0.5)
    assert abs(frac - 0.75) < 5.0 * np.sqrt(0.75 * 0.25 / n_samples)
    # Azimuth symmetric: the mean direction is along the normal.
    tangential = d - np.outer(cos, normal[0])
    assert np.linalg.norm(tangential.mean(0)) < 5.0 / np.sqrt(n_samples)


def test_texel_points_depend_only_on_texel():
    texels = np.array([3, 9, 27, 81])
    a = sampling.texel_points(64, 1, 2, texels)
    b = sampling.texel_points(64, 1, 2, texels[[2, 0]])
    assert np.array_equal(a[[2, 0]], b)
    assert not np.allclose(a[0], a[1])


def test_fast_directions_equal_the_reference_mapping():
    rng = np.random.default_rng(4)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[0] = [0, 0, -1]
    texels = np.arange(1000, 1050)
    slow = sampling.cosine_directions(sampling.texel_points(128, 2, 9, texels), n)
    fast = sampling.texel_directions(128, 2, 9, texels, n)
    # Both are float32 evaluations of one formula: a few float32 ulps apart.
    assert fast.shape == slow.shape and fast.dtype == np.float32
    assert np.abs(fast - slow).max() < 1e-5
