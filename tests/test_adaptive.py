"""Adaptive sampling (bake.transfer_tile) and the per-prim decisions of prtusd.bake.choices.

Closed forms where they exist: an open plane's transfer is the rotated
clamped cosine; a cap-shaped occluder's is the cosine minus the cap's
projection, integrated by Gauss–Legendre quadrature (exact: the integrand is
a polynomial in cos θ on the cap). Monte Carlo tolerances come from the
estimator's own variance; random inputs are seeded.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from prtusd.bake import choices as ad
from prtusd.bake import decisions, transfer
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import ggx, lighting, sampling, sh
from prtusd.shmath import zonal as zonal_m
from prtusd.testing import meshes
from prtusd.testing.scenes import make_scene, plane, sphere
from prtusd.usd.light import DomeLight
from prtusd.usd.material import Material
from prtusd.usd.stage import Scene

UP = np.array([0.0, 1.0, 0.0])
CENTER, RADIUS = np.array([0.0, 1.5, 0.0]), 1.0


# ----------------------------------------------------------------- scene data (no USD)
# The in-memory meshes of the transfer tests: prtusd.testing.scenes.


@pytest.fixture(scope="module")
def tracer():
    return Tracer(make_scene(plane(6.0), sphere(CENTER, RADIUS, n_theta=32, n_phi=64)))


def floor_points(count, spread, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-spread, spread, count), np.zeros(count), rng.uniform(-spread, spread, count)]


def tile(tracer, pts, normals, samples, bands, seed=3, key=77, **kw):
    n = np.array(normals, dtype=np.float64)
    return transfer.transfer_tile(tracer, pts, n, n.copy(), np.arange(10, 10 + len(pts), dtype=np.int64), samples,
                              bands, seed, key, zonal_m.clamped_cosine_zonal(bands), **kw)


def legacy_transfer_tile(tracer, positions, geo_normals, normals, texels, samples, bands, seed, prim_key, zonal):
    """The fixed-count implementation adaptive sampling replaced, verbatim: golden baselines
    depend on the coefficients staying bit-identical to it."""
    n = np.asarray(normals, dtype=np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    coeffs = zonal_m.rotate_zonal(zonal, n)
    dirs = sampling.texel_directions(samples, seed, prim_key, texels, n).reshape(-1, 3)
    origins = np.repeat(tracer.offset(positions, geo_normals, n), samples, axis=0)
    occluded = tracer.occluded(origins, dirs).reshape(len(texels), samples)
    plain = occluded.sum(axis=1) > samples // 2
    coeffs[plain] = 0.0
    chosen = np.flatnonzero(np.where(plain[:, None], ~occluded, occluded))
    if chosen.size:
        y = sh.eval_basis(dirs[chosen], bands, dtype=np.float32)
        owner = chosen // samples
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        sums = np.add.reduceat(y, starts, axis=0, dtype=np.float64) * (np.pi / samples)
        texel = owner[starts]
        coeffs[texel] += np.where(plain[texel, None], sums, -sums)
    return coeffs.astype(np.float32)


def sphere_cap(p):
    """Axis and cos(half-angle) of the cap the sphere subtends from floor point p."""
    d = CENTER - p
    dist = np.linalg.norm(d)
    return d / dist, math.sqrt(1.0 - (RADIUS / dist) ** 2)


def cap_transfer(n, axis, cos_a, bands, order=64):
    """c(n) − SH(1_cap·(n·ω)) for a cap inside n's hemisphere, and the per-ray variance of
    the control-variate estimator π·1_cap·y_i (ω ~ cos/π): E[X²] = π∫_cap y_i² cos.

    Gauss–Legendre in cos θ' about the cap's axis (the integrand is a
    polynomial there) and a uniform rule in φ': exact to float64 rounding.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    ct = cos_a + (1 - cos_a) * (x + 1) / 2
    phi = (np.arange(2 * order) + 0.5) * np.pi / order
    ct, phi = np.meshgrid(ct, phi, indexing="ij")
    weights = np.broadcast_to((w * (1 - cos_a) / 2)[:, None] * (np.pi / order), ct.shape).ravel()
    st = np.sqrt(1 - ct ** 2)
    t, s = sampling.orthonormal_frames(axis[None])
    dirs = ((st * np.cos(phi))[..., None] * t[0] + (st * np.sin(phi))[..., None] * s[0]
            + ct[..., None] * axis).reshape(-1, 3)
    wc = weights * np.maximum(0.0, dirs @ n)
    y = sh.eval_basis(dirs, bands)
    occ = wc @ y
    c = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n[None])[0]
    return c - occ, np.pi * wc @ (y * y) - occ ** 2


# ----------------------------------------------------------------- transfer_tile: fixed

def test_fixed_coefficients_are_bit_identical_to_the_fixed_count_estimator(tracer):
    """tolerance None or 0: exactly the old bytes, texels open, in penumbra and under the sphere;
    the extra columns hold the band noise and the ray count."""
    bands, samples = 5, 64
    pts = np.r_[floor_points(90, 2.5), [[40.0, 0.0, 0.0], [0.0, 0.0, -60.0]]]      # + two open texels
    n = np.tile(UP, (len(pts), 1))
    texels = np.arange(10, 10 + len(pts), dtype=np.int64)
    old = legacy_transfer_tile(tracer, pts, n.copy(), n.copy(), texels, samples, bands, 3, 77,
                               zonal_m.clamped_cosine_zonal(bands))
    for tol in (None, 0.0):
        # the numpy oracle keeps the old bytes; the compiled kernels agree to rounding (tests/test_kernels.py)
        arr = tile(tracer, pts, n, samples, bands, tolerance=tol, kernels="numpy")
        assert arr.shape == (len(pts), 25 + 5 + 1) and arr.dtype == np.float32
        coeffs, noise, rays = transfer.split_tile(arr, bands)
        assert np.array_equal(coeffs.view(np.uint32), old.view(np.uint32))
        assert np.all(rays == samples)
        assert np.all(noise >= 0)
        shadowed = np.abs(coeffs - zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n)).max(axis=1) > 1e-6
        assert 0 < shadowed.sum() < len(pts)                        # the test sees both kinds
        assert np.all(noise[~shadowed] == 0) and np.all(noise[shadowed].sum(axis=1) > 0)


def test_fixed_noise_is_the_variance_of_the_mean_of_the_estimator_used(tracer):
    """ν_l = Σ_m π²·s²(g_lm)/N with g the chosen rays' basis values (sample variance, N − 1);
    recomputed here ray by ray in float64 (float32 basis values: 1e-4 relative)."""
    bands, samples = 4, 64
    pts = np.array([[0.0, 0.0, 0.0], [1.05, 0.0, 0.2], [0.6, 0.0, 0.7]])
    n = np.tile(UP, (3, 1))
    texels = np.arange(10, 13, dtype=np.int64)
    _, noise, _ = transfer.split_tile(tile(tracer, pts, n, samples, bands), bands)
    dirs = sampling.texel_directions(samples, 3, 77, texels, n).astype(np.float64)
    for t in range(3):
        occ = tracer.occluded(np.repeat(tracer.offset(pts[t:t + 1], n[t:t + 1], n[t:t + 1]), samples, 0),
                              dirs[t].astype(np.float32))
        chosen = ~occ if occ.sum() > samples // 2 else occ
        g = sh.eval_basis(dirs[t], bands) * chosen[:, None]
        var = np.pi ** 2 * g.var(axis=0, ddof=1) / samples
        expected = np.add.reduceat(var, np.arange(bands) ** 2)
        assert expected.sum() > 0
        assert np.allclose(noise[t], expected, rtol=1e-4, atol=1e-12)


def test_fixed_noise_bounds_the_error_against_the_cap_closed_form(tracer):
    """Σ_t ‖T̂_l − T_l‖² ≤ Σ_t ν_l (+ 4 standard deviations of a χ² sum): the i.i.d. variance
    bounds the stratified rays' error from above. Not by orders of magnitude: here (penumbra,
    64 rays) the squared error is about 1/12 of ν; a factor-N slip would put it under 1/40."""
    bands, samples = 3, 64
    pts = floor_points(48, 0.9, seed=4)
    n = np.tile(UP, (len(pts), 1))
    coeffs, noise, _ = transfer.split_tile(tile(tracer, pts, n, samples, bands), bands)
    exact = np.stack([cap_transfer(UP, *sphere_cap(p), bands)[0] for p in pts])
    err2 = np.add.reduceat((coeffs - exact) ** 2, np.arange(bands) ** 2, axis=1).sum(axis=0)
    nu = noise.sum(axis=0)
    dof = len(pts) * (2 * np.arange(bands) + 1)
    assert np.all(err2 <= nu * (1 + 4 * np.sqrt(2 / dof)))
    assert err2.sum() > nu.sum() / 40


# ----------------------------------------------------------------- transfer_tile: adaptive

def test_adaptive_stops_zero_variance_texels_after_round_0(tracer):
    """Open floor (control variate, no occluded ray) and the sphere's centre (plain estimator,
    every ray occluded): n0 rays, zero noise, exact values (c(n) and 0)."""
    bands = 4
    pts = np.array([[50.0, 0.0, 5.0], [-40.0, 0.0, 30.0], CENTER, CENTER + [0.1, 0.2, 0.0]])
    n = np.tile(UP, (4, 1))
    coeffs, noise, rays = transfer.split_tile(tile(tracer, pts, n, 256, bands, tolerance=1e-4, min_samples=24), bands)
    assert np.all(rays == 24) and np.all(noise == 0)
    c = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n[:2]).astype(np.float32)
    assert np.array_equal(coeffs[:2], c)
    assert np.all(coeffs[2:] == 0)


def test_adaptive_rounds_double_the_count_up_to_the_cap(tracer):
    """n0 = 16 (min_samples), then 32, 64 and the remainder to 100; a texel stops below the cap
    only once its largest standard error is under the tolerance."""
    bands, samples, tol = 3, 100, 0.004
    pts = floor_points(64, 2.0, seed=2)
    n = np.tile(UP, (len(pts), 1))
    arr = tile(tracer, pts, n, samples, bands, tolerance=tol, min_samples=16)
    _, noise, rays = transfer.split_tile(arr, bands)
    assert set(np.unique(rays)) <= {16, 32, 64, 100}
    assert {16, 100} <= set(np.unique(rays))
    # noise is per band (Σ_m); its max bounds every coefficient's variance from above.
    stopped = rays < samples
    assert np.all(noise[stopped].max(axis=1) < tol * tol * (2 * bands - 1))


def test_adaptive_round_0_alone_is_the_fixed_bake_with_n0_rays(tracer):
    """Round 0 is keyed by the prim key itself: with a tolerance nothing reaches, every texel
    stops there and matches the fixed bake of n0 samples bit for bit."""
    bands = 4
    pts = floor_points(40, 2.0, seed=5)
    n = np.tile(UP, (len(pts), 1))
    adaptive = tile(tracer, pts, n, 256, bands, tolerance=1e9, min_samples=32)
    fixed = tile(tracer, pts, n, 32, bands)
    assert np.array_equal(adaptive.view(np.uint32), fixed.view(np.uint32))


def test_adaptive_results_do_not_depend_on_tiling(tracer):
    bands = 3
    pts = floor_points(50, 2.0, seed=6)
    n = np.tile(UP, (len(pts), 1))
    texels = np.arange(100, 150, dtype=np.int64)
    z = zonal_m.clamped_cosine_zonal(bands)

    def run(s):
        return transfer.transfer_tile(tracer, pts[s], n[s], n[s].copy(), texels[s], 128, bands, 9, 77, z,
                                  tolerance=0.003)
    whole = run(slice(0, 50))
    parts = np.concatenate([run(slice(0, 17)), run(slice(17, 50))])
    assert np.array_equal(whole.view(np.uint32), parts.view(np.uint32))


def test_adaptive_estimate_is_within_its_noise_of_the_closed_form_and_saves_rays(tracer):
    """Floor points from the umbra out to where the sphere is a small cap, tolerance 0.01.

    Texels that saw occluded rays run on; their Σ_t ‖T̂_l − T_l‖² stays within the summed
    noise (+ 4 σ of a χ² sum). Texels whose n0 rays all escaped stop with zero noise: the cap
    they missed holds less than about one stratum (cos-weighted measure 1/n0), so their error
    is under π·max|y_i|/n0 — which is *above* the tolerance here: zero observed variance is
    not zero error (min_samples ≳ π·max|y_i|/tolerance closes that gap).
    """
    bands, samples, n0 = 3, 256, 32
    pts = floor_points(64, 5.5, seed=7)
    n = np.tile(UP, (len(pts), 1))
    coeffs, noise, rays = transfer.split_tile(tile(tracer, pts, n, samples, bands, tolerance=0.01, min_samples=n0),
                                        bands)
    exact = np.stack([cap_transfer(UP, *sphere_cap(p), bands)[0] for p in pts])
    ran = rays > n0
    assert 0 < ran.sum() < len(pts) and rays.mean() < 0.8 * samples
    err2 = np.add.reduceat((coeffs[ran] - exact[ran]) ** 2, np.arange(bands) ** 2, axis=1).sum(axis=0)
    dof = ran.sum() * (2 * np.arange(bands) + 1)
    assert np.all(err2 <= noise[ran].sum(axis=0) * (1 + 4 * np.sqrt(2 / dof)))
    stopped = ~ran
    assert np.all(noise[stopped] == 0)
    y_max = np.abs(sh.eval_basis(sh.quadrature(40)[0], bands)).max(axis=0)
    assert np.all(np.abs(coeffs[stopped] - exact[stopped]) <= np.pi * y_max / n0)


def test_negative_tolerance_is_refused(tracer):
    with pytest.raises(ValueError, match="tolerance"):
        tile(tracer, floor_points(2, 1.0), np.tile(UP, (2, 1)), 16, 2, tolerance=-1.0)


def test_split_tile_checks_the_column_count():
    arr = np.zeros((4, 9 + 3 + 1), np.float32)
    arr[:, -1] = 48
    c, nu, rays = transfer.split_tile(arr, 3)
    assert c.shape == (4, 9) and nu.shape == (4, 3) and rays.dtype == np.int64 and np.all(rays == 48)
    with pytest.raises(ValueError):
        transfer.split_tile(arr, 2)


# ----------------------------------------------------------------- light

def sky_dome(sun=60.0):
    return DomeLight(path="/World/Dome", image=meshes.sky_image(32, 64, sun_radiance=sun), scale=np.ones(3),
                     texture_file="/tmp/sky.exr")


def test_light_sh_and_description(tmp_path):
    const = DomeLight(path=None, image=None, scale=np.array([2.0, 2.0, 2.0]), is_default=True)
    L = lighting.light_coefficients(const, 3)
    assert L.shape == (9, 3) and np.allclose(L[0], 2.0 * math.sqrt(4 * math.pi)) and np.all(L[1:] == 0)
    d = decisions.light_description(const)
    assert d["kind"] == "constant" and d["texture"] is None and d["scale"] == [2.0, 2.0, 2.0]
    assert "default" in d["text"]
    # the texture as the stage authors it (no resolved path: the same bake elsewhere gives the same bytes)
    d = decisions.light_description(sky_dome(), "./env/sky.exr")
    assert d["kind"] == "dome" and d["texture"] == "./env/sky.exr" and d["path"] == "/World/Dome"
    assert "./env/sky.exr" in d["text"] and "/tmp" not in json.dumps(d) and "textureHash" not in d  # no file
    assert decisions.light_description(sky_dome())["texture"] == "sky.exr"
    sky = meshes.write_latlong_exr(tmp_path / "sky.exr", meshes.sky_image(8, 16))
    dome = DomeLight(path="/World/Dome", image=meshes.sky_image(8, 16), scale=np.ones(3), texture_file=str(sky))
    d = decisions.light_description(dome, "sky.exr")
    assert d["textureHash"] == hashlib.sha256(sky.read_bytes()).hexdigest()[:16] and str(tmp_path) not in json.dumps(d)


def test_band_norms_are_rotation_invariant_luminance_norms():
    """The clamped cosine rotated anywhere has band norms |z_l|; RGB goes through Rec. 709."""
    rng = np.random.default_rng(0)
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    z = np.abs(zonal_m.clamped_cosine_zonal(5))
    for c in zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(5), n):
        assert np.allclose(ad.band_norms(c), z, atol=1e-12)
    rgb = np.zeros((4, 3))
    rgb[0] = [1.0, 0.0, 0.0]
    rgb[2] = [0.0, 3.0, 4.0]
    assert np.allclose(ad.band_norms(rgb), [0.2126, 3 * 0.7152 + 4 * 0.0722])


# ----------------------------------------------------------------- band weights

def test_band_weights_under_a_constant_light():
    """Diffuse: only band 0 (L_l = 0 for l ≥ 1). Glossy: (Lρ)_l = L_00/√(4π)·ρ_l, so the lobe's
    zonal norms |z_l^ρ| scaled by w_s: the hemisphere lobe of roughness 1 has no even band ≥ 2."""
    L = lighting.light_coefficients(DomeLight(path=None, image=None, scale=np.ones(3)), 5)
    m = Material(path=None, roughness=1.0)
    wd = ad.band_weights(m, L, 5, glossy=False)
    assert wd[0] == pytest.approx(0.18 / math.pi * math.sqrt(4 * math.pi)) and np.all(wd[1:] == 0)
    w = ad.band_weights(m, L, 5, lobe="phong")
    fbar = 0.04 + 0.96 / 21
    rho = np.abs(zonal_m.cosine_power_zonal(0.0, 5))
    assert np.allclose(w[1:], fbar * rho[1:], atol=1e-12)
    assert w[0] == pytest.approx(0.18 * (1 - fbar) / math.pi * math.sqrt(4 * math.pi) + fbar * rho[0])
    assert w[2] < 1e-12 and w[4] < 1e-12


def ggx_band_norms(roughness, cos_o, f0, bands, n_theta=192, n_phi=384):
    """‖ρ_l‖ of the GGX slice f_s(v, ·) (no cosine) by midpoint quadrature over the hemisphere, float64."""
    th = (np.arange(n_theta) + 0.5) * (math.pi / 2) / n_theta
    ph = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    t, p = np.meshgrid(th, ph, indexing="ij")
    l = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    dw = (np.sin(t) * (math.pi / 2 / n_theta) * (2 * math.pi / n_phi)).ravel()
    v = np.array([math.sqrt(1 - cos_o ** 2), 0.0, cos_o])
    n = np.array([0.0, 0.0, 1.0])
    f = ggx.specular(np.broadcast_to(n, l.shape), np.broadcast_to(v, l.shape), l, float(ggx.alpha_of(roughness)),
                     np.full(3, f0))[:, 0]
    return ad.band_norms((f * dw) @ sh.eval_basis(l, bands))


def test_ggx_band_weights_under_a_constant_light():
    """With L = 1, ``M = tpfl_matrix(L)`` is the identity (``L_00·Y_00 = 1``), so the GGX glossy weights are the
    lobe's own band norms, max over the views' n·v (rotation-invariant, so n·v is all that matters): against
    an independent quadrature of ``ggx.specular`` (the table is float32 and bilinear in n·v: 1 %)."""
    L = lighting.light_coefficients(DomeLight(path=None, image=None, scale=np.ones(3)), 5)
    for r in (1.0, 0.5):
        w = ad.band_weights(Material(path=None, roughness=r), L, 5)
        want = np.max([ggx_band_norms(r, mu, 0.04, 5) for mu in ad.LOBE_VIEW_COSINES], axis=0)
        fbar = 0.04 + 0.96 / 21
        want[0] += 0.18 * (1 - fbar) / math.pi * math.sqrt(4 * math.pi)
        assert np.allclose(w, want, rtol=1e-2), (r, w, want)


def test_rough_weights_decay_much_faster_than_glossy_and_mirror():
    L = lighting.light_coefficients(sky_dome(sun=0.0), 6)
    rel = {r: (lambda w: w / w[0])(ad.band_weights(Material(path=None, roughness=r), L, 6)) for r in (1.0, 0.2, 0.0)}
    assert np.all(rel[1.0][2:] < 0.6 * rel[0.2][2:])
    assert np.all(rel[0.2][1:] <= rel[0.0][1:] + 1e-9)             # roughness 0.2 is nearly a mirror
    assert np.allclose(ad.band_weights(None, L, 6), ad.band_weights(Material(path=None), L, 6))


# ----------------------------------------------------------------- choose_bands

def unshadowed(count, bands, seed=0, up_only=False):
    rng = np.random.default_rng(seed)
    n = np.tile(UP, (count, 1)) if up_only else rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(bands), n)


def shadowed(count, bands, seed=1, half_angle=0.5):
    """Up-facing texels under cap-shaped occluders tilted by ~0.3 rad (closed form)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        axis = UP + 0.3 * rng.normal(size=3)
        out.append(cap_transfer(UP, axis / np.linalg.norm(axis), math.cos(half_angle), bands)[0])
    return np.array(out)


def test_constant_light_needs_one_band():
    L = lighting.light_coefficients(DomeLight(path=None, image=None, scale=np.ones(3)), 5)
    w = ad.band_weights(None, L, 5, glossy=False)
    for coeffs in (unshadowed(50, 5), shadowed(5, 5)):
        choice = ad.choose_bands(coeffs, None, w, target=1e-6, max_bands=5)
        assert choice.bands == 1 and choice.error == 0


def test_unshadowed_cosine_needs_three_bands_and_band_3_is_exactly_zero():
    """Under the sky (diffuse weights): err(2) counts l = 2, err(3) = err(4) (z_3 = 0) counts
    band 4; B = 3 once band 4's share is under the target, 5 when it is not."""
    L = lighting.light_coefficients(sky_dome(), 5)
    w = ad.band_weights(None, L, 5, glossy=False)
    coeffs = unshadowed(200, 5)
    z = np.abs(zonal_m.clamped_cosine_zonal(5))
    d = w @ z
    c = ad.choose_bands(coeffs, None, w, target=0.9 * w[2] * z[2] / d, max_bands=5)
    assert c.errors[3] == pytest.approx(c.errors[4], abs=1e-12)
    assert c.errors[3] == pytest.approx(w[4] * z[4] / d, rel=1e-9)
    assert c.errors[2] == pytest.approx((w[2] * z[2] + w[4] * z[4]) / d, rel=1e-9)
    assert c.bands == 3 and "target" in c.reason and f"{c.error:.3g}" in c.reason
    assert ad.choose_bands(coeffs, None, w, target=0.9 * c.errors[3], max_bands=5).bands == 5
    assert ad.choose_bands(coeffs, None, w, target=1.1 * c.errors[2], max_bands=5).bands == 2


def test_gaussian_noise_of_known_sigma_gives_the_noise_free_bands():
    """σ = 0.01 per coefficient, ν_l = (2l+1)σ²: the debiased powers give the same B as the
    exact transfer at every target; the raw noisy powers (noise=None) would not."""
    L = lighting.light_coefficients(sky_dome(), 6)
    w = ad.band_weights(None, L, 6, glossy=False)
    exact = unshadowed(1000, 6, up_only=True)
    sigma = 0.01
    rng = np.random.default_rng(2)
    noisy = exact + rng.normal(scale=sigma, size=exact.shape)
    nu = np.tile((2 * np.arange(6) + 1) * sigma ** 2, (len(exact), 1))
    for target in (0.2, 0.05, 0.02, 0.01):
        want = ad.choose_bands(exact, None, w, target=target, max_bands=5).bands
        assert ad.choose_bands(noisy, nu, w, target=target, max_bands=5).bands == want
    assert ad.choose_bands(noisy, None, w, target=0.05, max_bands=5).bands > 3


def test_a_small_shadow_on_a_large_floor_keeps_its_bands():
    """Max over texels: 1000 open floor texels + 5 shadowed need what the shadowed ones need,
    more than the open floor alone."""
    L = lighting.light_coefficients(sky_dome(), 6)
    w = ad.band_weights(None, L, 6, glossy=False)
    floor, shadow = unshadowed(1000, 6, up_only=True), shadowed(5, 6)
    kw = dict(target=0.05, max_bands=6)
    open_only = ad.choose_bands(floor, None, w, **kw).bands
    both = ad.choose_bands(np.r_[floor, shadow], None, w, **kw)
    assert open_only == 3
    assert both.bands == ad.choose_bands(shadow, None, w, **kw).bands > open_only
    assert both.errors == ad.choose_bands(shadow, None, w, **kw).errors


def test_rough_material_needs_fewer_bands_than_glossy():
    L = lighting.light_coefficients(sky_dome(), 6)
    rough = ad.band_weights(Material(path=None, roughness=1.0), L, 6)
    glossy = ad.band_weights(Material(path=None, roughness=0.2), L, 6)
    for coeffs, target in ((unshadowed(200, 6, up_only=True), 0.04), (shadowed(5, 6), 0.08)):
        b_rough = ad.choose_bands(coeffs, None, rough, target=target, max_bands=6).bands
        b_glossy = ad.choose_bands(coeffs, None, glossy, target=target, max_bands=6).bands
        assert b_rough < b_glossy


def test_choose_bands_limits():
    L = lighting.light_coefficients(sky_dome(), 5)
    w = ad.band_weights(None, L, 5)
    coeffs = shadowed(3, 5)
    capped = ad.choose_bands(coeffs, None, w, target=1e-9, max_bands=3)
    assert capped.bands == 3 and capped.error > 1e-9 and "cap" in capped.reason
    assert ad.choose_bands(unshadowed(10, 5), None, w, target=1.0, max_bands=5, min_bands=2).bands == 2
    assert ad.choose_bands(coeffs, None, np.zeros(5), target=0.01, max_bands=5).bands == 1


# ----------------------------------------------------------------- analytic

def test_unshadowed_deviation():
    rng = np.random.default_rng(3)
    n = rng.normal(size=(20, 3))
    c = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(4), n / np.linalg.norm(n, axis=1, keepdims=True))
    assert ad.unshadowed_deviation(c.astype(np.float32), n, 4) < 1e-6      # float32 storage
    t = shadowed(2, 4)
    expected = np.abs(t - zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(4), np.tile(UP, (2, 1)))).max()
    assert ad.unshadowed_deviation(np.r_[c, t], np.r_[n, np.tile(UP, (2, 1))], 4) == pytest.approx(expected)
    assert expected > 0.05


# ----------------------------------------------------------------- resolution

def test_world_area_uv_fraction_and_default_density():
    floor = plane(3.0)
    assert ad.mesh_world_area(floor) == pytest.approx(36.0)
    uv = np.array([[0, 0], [0.5, 0.5], [0.5, 0], [0, 0], [0, 0.5], [0.5, 0.5]], np.float32)
    assert ad.uv_area_fraction(floor, uv) == pytest.approx(0.25)
    scene = Scene(stage_path="<memory>", meshes=[floor], materials=[], dome=None, cameras=[])
    assert ad.default_texel_density(scene) == pytest.approx(1024 / (6 * math.sqrt(2)))


def test_nice_resolution():
    assert [ad.nice_resolution(x) for x in (1, 20, 21, 28, 29, 100, 1000, 1e5)] == \
        [16, 24, 24, 32, 32, 96, 1024, 4096]
    assert ad.nice_resolution(700, lo=32, hi=512) == 512 and ad.nice_resolution(0.0) == 16


def test_halving_density_quarters_bytes_and_the_budget_is_respected():
    areas, fractions = [36.0, 3.0, 0.5, 0.0], [0.7, 0.6, 0.65, 0.5]
    bpt = np.array([50.0, 50.0, 18.0, 50.0])

    def total(choices):
        return sum(c.resolution ** 2 * b for c, b in zip(choices, bpt))
    full = ad.choose_resolutions(areas, fractions, 100.0, budget_bytes=1e12, bytes_per_texel=bpt)
    half = ad.choose_resolutions(areas, fractions, 50.0, budget_bytes=1e12, bytes_per_texel=bpt)
    assert [c.resolution for c in full[:3]] == [2 * c.resolution for c in half[:3]]   # the set is ×2-closed
    assert (total(half) - 16 ** 2 * 50) / (total(full) - 16 ** 2 * 50) == pytest.approx(0.25)
    assert full[3].resolution == 16 and "no world or UV area" in full[3].reason
    budget = total(full) / 3
    fit = ad.choose_resolutions(areas, fractions, 100.0, budget_bytes=budget, bytes_per_texel=bpt)
    assert total(fit) <= budget and fit[0].density < 100.0 and "budget" in fit[0].reason
    bigger = ad.choose_resolutions(areas, fractions, fit[0].density * 1.01, budget_bytes=1e12, bytes_per_texel=bpt)
    assert total(bigger) > budget                                  # bisection found the largest scale
    starved = ad.choose_resolutions(areas, fractions, 100.0, budget_bytes=1000.0, bytes_per_texel=bpt)
    assert all(c.resolution == 16 and "exceeded" in c.reason for c in starved)


# ----------------------------------------------------------------- precision

def test_choose_precision():
    rng = np.random.default_rng(4)
    data = rng.normal(size=(8, 8, 9)).astype(np.float32)
    assert ad.choose_precision(data, None, "float")[0] == "float"
    assert ad.choose_precision(data, None, "auto")[0] == "half"
    big = data.copy()
    big[0, 0, 3] = 1e5
    precision, reason = ad.choose_precision(big, None, "auto")
    assert precision == "float" and "65504" in reason
    mask = np.ones((8, 8), bool)
    mask[0, 0] = False
    assert ad.choose_precision(big, mask, "auto")[0] == "half"       # the overflow is not covered
    tiny = data * 1e-6                                               # half's subnormal range
    precision, reason = ad.choose_precision(tiny, None, "auto")
    assert precision == "float" and "subnormal" in reason
    assert ad.choose_precision(data * 1e-3, None, "auto")[0] == "half"
    assert ad.choose_precision(data, None, "half")[0] == "half"
    with pytest.raises(ValueError):
        ad.choose_precision(data, None, "double")


# ----------------------------------------------------------------- inter-reflection

def test_interreflection_share_is_indirect_over_direct_irradiance():
    """Constant unit radiance: the direct irradiance of an open surface is π; T1_00 = 0.1·π/√(4π)
    is an indirect irradiance of 0.1·π, a share of 0.1 (the largest texel counts)."""
    L = lighting.light_coefficients(DomeLight(path=None, image=None, scale=np.ones(3)), 3)
    t1 = np.zeros((4, 9, 3))
    t1[1, 0] = 0.1 * math.pi / math.sqrt(4 * math.pi)
    t1[2, 0] = 0.02
    t1[:, 1:] = 0.3                                                  # higher bands do not count
    assert ad.interreflection_share(t1, L, 3) == pytest.approx(0.1)
    assert ad.interreflection_share(np.zeros((0, 9, 3)), L, 3) == 0.0


def test_default_first_round_bounds_what_it_can_miss():
    """Default n0 = ⌈(√π/2)/tolerance⌉: an occluder under one stratum moves T_00 by < tolerance."""
    assert transfer.first_round_samples(256, 0.005) == 178
    assert transfer.first_round_samples(256, 0.1) == 16
    assert transfer.first_round_samples(100, 0.001) == 100
    assert transfer.MISS_ERROR / transfer.first_round_samples(10**6, 0.005) <= 0.005


def test_clearcoat_adds_its_lobe_to_the_ggx_weights():
    """Under L = 1 the GGX weights are the lobe's band norms: a coat adds c·ρ_coat to ρ, so a sharp coat
    (roughness 0.5; the quadrature of ggx_band_norms resolves it) on a rough base (1) lifts the high bands."""
    L = lighting.light_coefficients(DomeLight(path=None, image=None, scale=np.ones(3)), 6)
    plain = ad.band_weights(Material(path=None, roughness=1.0), L, 6)
    coated = ad.band_weights(Material(path=None, roughness=1.0, clearcoat=1.0, clearcoat_roughness=0.5), L, 6)
    coat_only = np.max([ggx_band_norms(0.5, mu, 0.04, 6) for mu in ad.LOBE_VIEW_COSINES], axis=0)
    assert np.all(coated[3:] > 3 * plain[3:]), (coated, plain)
    # ‖ρ + c ρ_c‖ within the triangle inequality of the parts (max over the same views)
    assert np.all(coated[1:] <= plain[1:] + coat_only[1:] * 1.01) and np.all(coated[1:] >= coat_only[1:] * 0.99 - plain[1:])
