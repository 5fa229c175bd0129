"""Tests of prtusd.shmath.ggx (UsdPreviewSurface's GGX lobe) and its point BRDF for the reference.

- The model: GGX D normalized, the weak furnace test ∫ D·G₁(v)/(4μ_o) dω_l = 1,
  reciprocity, the directional albedo against its closed form at α = 1 and
  against visible-normal sampling; the sampler's pdf integrates to 1 and
  matches a histogram (chi-square), at roughness 0.1 … 1 and n·v down to 0.02.
  The integrals here use their own quadrature (Gauss–Legendre in
  u = atan(tanθ_h/α), D evaluated explicitly), not the module's CDF mapping.
- :class:`prtusd.shmath.ggx_sampling.PointGGX`: f·cos/pdf is F·G₁(μ_i) on
  the specular strategy, and the mixture's estimate of the albedo is the
  quadrature's plus the diffuse reflectance.
- The SH tables (:mod:`prtusd.shmath.ggx_table`): the stored table against a
  fresh projection, the projection against a plain ω-space quadrature, the
  zonal fit exact where the lobe is symmetric, and ``lobe_sh``'s error equal
  to the measured zonal loss (Pythagoras).
- ``prtusd reference --lobe``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats

from prtusd.cli import main
from prtusd.shmath import ggx, ggx_table, sh
from prtusd.shmath.ggx_sampling import PointGGX
from prtusd.store.images import read_image

ROUGHNESS = (0.1, 0.3, 0.6, 1.0)
COS_VIEW = (1.0, 0.5, 0.1, 0.02)
MC_SIGMAS = 5.0
CHI2_ALPHA = 1e-3


def half_vector_nodes(alpha, n_u=400, n_phi=512):
    """h (n = +Z) and solid-angle weights dω_h: Gauss–Legendre in u with tanθ_h = α·tan u, midpoint φ."""
    x, wx = np.polynomial.legendre.leggauss(n_u)
    u = (x + 1.0) * math.pi / 4.0                        # u ∈ (0, π/2)
    wu = wx * math.pi / 4.0
    theta = np.arctan(alpha * np.tan(u))
    dtheta = alpha / np.cos(u) ** 2 / (1.0 + (alpha * np.tan(u)) ** 2)
    phi = 2 * math.pi * (np.arange(n_phi) + 0.5) / n_phi
    T, P = np.meshgrid(theta, phi, indexing="ij")
    h = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    w = np.outer(wu * dtheta * np.sin(theta), np.full(n_phi, 2 * math.pi / n_phi)).ravel()
    return h, w


@pytest.mark.parametrize("roughness", ROUGHNESS)
def test_ndf_normalized_and_weak_furnace(roughness):
    """∫ D(h)(n·h) dω_h = 1 and ∫ D·G₁(μ_o)/(4μ_o) dω_l = ∫ D·G₁(μ_o)(v·h)⁺/μ_o dω_h = 1 at every n·v."""
    a = float(ggx.alpha_of(roughness))
    h, w = half_vector_nodes(a)
    D = ggx.ndf(h[:, 2], a)
    assert abs(np.sum(w * D * h[:, 2]) - 1.0) < 1e-6
    for mu in COS_VIEW:
        v = ggx.view_local(mu)
        weak = np.sum(w * D * ggx.g1(mu, a) * np.maximum(h @ v, 0.0) / mu)
        assert abs(weak - 1.0) < 2e-4, (roughness, mu, weak)


def test_g1_closed_forms():
    """G₁ = 1/(1 + Λ), Λ = (√(1 + α²tan²θ) − 1)/2; G₁(1) = 1; G₁/μ → 2/α at grazing."""
    mu = np.array([0.03, 0.2, 0.7, 1.0])
    for a in (0.01, 0.3, 1.0):
        tan2 = (1 - mu * mu) / (mu * mu)
        lam = (np.sqrt(1 + a * a * tan2) - 1) / 2
        np.testing.assert_allclose(ggx.g1(mu, a), 1 / (1 + lam), rtol=1e-12)
        assert abs(ggx.g1_over_cos(0.0, a) - 2 / a) < 1e-12


def test_reciprocity():
    rng = np.random.default_rng(3)
    n = np.tile([0.0, 0.0, 1.0], (4000, 1))
    v = rng.normal(size=(4000, 3))
    l = rng.normal(size=(4000, 3))
    v[:, 2], l[:, 2] = np.abs(v[:, 2]), np.abs(l[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    for r in ROUGHNESS:
        a = ggx.alpha_of(r)
        f0 = np.array([0.04, 0.5, 0.9])
        fvl = ggx.specular(n, v, l, a, f0)
        flv = ggx.specular(n, l, v, a, f0)
        np.testing.assert_allclose(fvl, flv, rtol=1e-12, atol=0)
        assert (fvl > 0).all()
    # Below either horizon it vanishes.
    assert np.all(ggx.specular(n, v, l * [1, 1, -1], 0.25, f0) == 0)


def directional_albedo_quadrature(mu, a, f0):
    """∫ f_s μ_i dω_l = ∫ f_s μ_i 4(v·h) dω_h on :func:`half_vector_nodes` (explicit D, G₁, F)."""
    h, w = half_vector_nodes(a)
    v = ggx.view_local(mu)
    vh = h @ v
    l = 2 * vh[:, None] * h - v
    keep = (vh > 0) & (l[:, 2] > 0)
    f = ggx.specular(np.tile([0.0, 0.0, 1.0], (keep.sum(), 1)), np.tile(v, (keep.sum(), 1)), l[keep], a,
                     np.array([f0]))[:, 0]
    return float(np.sum(w[keep] * f * l[keep, 2] * 4 * vh[keep]))


def test_directional_albedo_closed_form_at_alpha_one():
    """α = 1: D = 1/π, G₁(1) = 1, so E(1) = (1/4π)∫ 2μ/(1+μ) dω = 1 − ln 2 (F = 1)."""
    exact = 1 - math.log(2)
    # The horizon's kink limits the default 128 × 256 nodes to ~2e-4; it converges as the grid refines.
    assert abs(ggx.directional_albedo(1.0, 1.0) - exact) < 3e-4 * exact
    assert abs(ggx.directional_albedo(1.0, 1.0, n_s=256, n_phi=512) - exact) < 5e-5 * exact
    assert abs(directional_albedo_quadrature(1.0, 1.0, 1.0) - exact) < 1e-4


@pytest.mark.parametrize("roughness", ROUGHNESS)
def test_directional_albedo_against_sampling(roughness):
    """The module's quadrature, this file's and VNDF Monte Carlo (weight F·G₁(μ_i)) agree; E ≤ 1."""
    a = float(ggx.alpha_of(roughness))
    rng = np.random.default_rng(int(roughness * 100))
    N, f0 = 100_000, 0.04
    for mu in COS_VIEW:
        quad = ggx.directional_albedo(mu, a, f0)
        mine = directional_albedo_quadrature(mu, a, f0)
        assert abs(quad - mine) < 3e-3 * max(quad, 1e-3), (mu, quad, mine)
        v = np.tile(ggx.view_local(mu), (N, 1))
        n = np.tile([0.0, 0.0, 1.0], (N, 1))
        l = ggx.sample_vndf(n, v, a, rng.random((N, 2)))
        h = (v + l) / np.linalg.norm(v + l, axis=1, keepdims=True)
        ws = ggx.schlick_weight(np.sum(h * v, 1))
        est = ggx.g1(l[:, 2], a) * (f0 * (1 - ws) + ws)
        se = est.std() / math.sqrt(N)
        assert abs(est.mean() - quad) < MC_SIGMAS * se + 1e-4, (mu, est.mean(), quad, se)
        assert 0 < quad <= 1


@pytest.mark.parametrize("roughness", ROUGHNESS)
def test_vndf_pdf_integrates_to_one(roughness):
    """∫ pdf(l) dω_l over the sphere = 1: pdf(l(h))·4(v·h) over h with v·h > 0."""
    a = float(ggx.alpha_of(roughness))
    h, w = half_vector_nodes(a)
    for mu in COS_VIEW:
        v = ggx.view_local(mu)
        vh = h @ v
        keep = vh > 0
        l = 2 * vh[keep, None] * h[keep] - v
        m = int(keep.sum())
        pdf = ggx.vndf_pdf(np.tile([0.0, 0.0, 1.0], (m, 1)), np.tile(v, (m, 1)), l, a)
        total = np.sum(w[keep] * pdf * 4 * vh[keep])
        assert abs(total - 1) < 2e-4, (mu, total)


def bin_probabilities(mu, a, n_s, n_phi, sub=24):
    """∫ over each (s, φ) bin of D_v(h) dω_h, s = √(1 − ξ), ξ = tan²θ_h/(α² + tan²θ_h): midpoint sub-grid."""
    v = ggx.view_local(mu)
    s = (np.arange(n_s * sub) + 0.5) / (n_s * sub)
    phi = 2 * math.pi * (np.arange(n_phi * sub) + 0.5) / (n_phi * sub)
    xi = 1 - s * s
    tan = a * np.sqrt(xi) / s
    cos_t, sin_t = 1 / np.sqrt(1 + tan * tan), tan / np.sqrt(1 + tan * tan)
    S, P = np.meshgrid(np.arange(s.size), phi, indexing="ij")
    h = np.stack([sin_t[S] * np.cos(P), sin_t[S] * np.sin(P), cos_t[S]], -1)
    # D·h_z dω_h = dξ dφ/2π = 2s ds dφ/2π; D_v = G₁(μ)(v·h)⁺ D/μ
    dens = ggx.g1(mu, a) * np.maximum(h @ v, 0) / (mu * h[..., 2]) * (2 * s[S]) / (2 * math.pi)
    cell = dens / (n_s * sub) * (2 * math.pi / (n_phi * sub))
    return cell.reshape(n_s, sub, n_phi, sub).sum(axis=(1, 3))


@pytest.mark.parametrize("roughness", ROUGHNESS)
def test_vndf_sampler_chi_square(roughness):
    a = float(ggx.alpha_of(roughness))
    rng = np.random.default_rng(7 + int(100 * roughness))
    N, n_s, n_phi = 100_000, 10, 12
    for mu in COS_VIEW:
        v = np.tile(ggx.view_local(mu), (N, 1))
        l = ggx.sample_vndf(np.tile([0.0, 0.0, 1.0], (N, 1)), v, a, rng.random((N, 2)))
        h = (v + l) / np.linalg.norm(v + l, axis=1, keepdims=True)
        tan2 = (h[:, 0] ** 2 + h[:, 1] ** 2) / h[:, 2] ** 2
        s = np.sqrt(a * a / (a * a + tan2))
        phi = np.mod(np.arctan2(h[:, 1], h[:, 0]), 2 * math.pi)
        counts, _, _ = np.histogram2d(s, phi, bins=[n_s, n_phi], range=[[0, 1], [0, 2 * math.pi]])
        expected = bin_probabilities(mu, a, n_s, n_phi) * N
        assert abs(expected.sum() / N - 1) < 1e-3
        big = expected.ravel() >= 5
        obs = np.append(counts.ravel()[big], counts.ravel()[~big].sum())
        exp = np.append(expected.ravel()[big], expected.ravel()[~big].sum())
        if exp[-1] < 5:
            obs, exp = obs[:-1], exp[:-1]
        chi2 = np.sum((obs - exp) ** 2 / exp)
        p = stats.chi2.sf(chi2, len(obs) - 1)
        assert p > CHI2_ALPHA, (roughness, mu, chi2, len(obs), p)


def test_point_ggx_weight_and_mixture_albedo():
    """Specular strategy: f·cos/pdf = F·G₁(μ_i) pointwise; mixture MC of ∫ f cos = E_s(F0) + kd."""
    N, mu, a = 200_000, 0.4, float(ggx.alpha_of(0.5))
    rng = np.random.default_rng(11)
    n = np.tile([0.0, 0.0, 1.0], (N, 1))
    v = np.tile(ggx.view_local(mu), (N, 1))
    albedo = np.tile([0.6, 0.3, 0.1], (N, 1))
    f0d = np.full((N, 3), 0.04)
    spec = PointGGX.at(n, v, albedo, f0d, np.ones(N), np.full(N, a))
    assert np.all(spec.kd == 0) and np.all(spec.glossy_probability == 1)
    d, pdf = spec.sample(rng.random((N, 3)))
    up = d[:, 2] > 0
    h = (v + d) / np.linalg.norm(v + d, axis=1, keepdims=True)
    ws = ggx.schlick_weight(np.sum(h * v, 1))[:, None]
    F = spec.f0 * (1 - ws) + ws
    np.testing.assert_allclose((spec.eval(d) * d[:, 2:] / pdf[:, None])[up], (F * ggx.g1(d[:, 2], a)[:, None])[up],
                               rtol=1e-9)
    mixed = PointGGX.at(n, v, albedo, f0d, np.full(N, 0.3), np.full(N, a))
    d, pdf = mixed.sample(rng.random((N, 3)))
    est = mixed.eval(d) * np.maximum(d[:, 2:], 0) / pdf[:, None]
    f0 = mixed.f0[0]
    exact = np.array([ggx.directional_albedo(mu, a, c) for c in f0]) + mixed.kd[0]
    se = est.std(0) / math.sqrt(N)
    assert np.all(np.abs(est.mean(0) - exact) < MC_SIGMAS * se), (est.mean(0), exact, se)



def test_point_ggx_clearcoat_mixture():
    """With a clearcoat (weight c, α_c, F0_c): sampling the three-way mixture returns its pdf, and its MC
    estimate of ∫ f cos is E_s(F0) + c·E_s(F0_c at α_c) + kd (directional albedos by quadrature)."""
    N, mu, a = 200_000, 0.4, float(ggx.alpha_of(0.7))
    rc, c, f0c = 0.2, 0.8, 0.04
    ac = float(ggx.alpha_of(rc))
    rng = np.random.default_rng(12)
    n = np.tile([0.0, 0.0, 1.0], (N, 1))
    v = np.tile(ggx.view_local(mu), (N, 1))
    albedo = np.tile([0.6, 0.3, 0.1], (N, 1))
    pt = PointGGX.at(n, v, albedo, np.full((N, 3), 0.04), np.full(N, 0.3), np.full(N, a),
                     coat=(np.full(N, c), np.full(N, rc), np.full(N, f0c)))
    assert np.all(pt.coat_probability > 0.1) and np.all(pt.glossy_probability + pt.coat_probability < 1)
    d, pdf = pt.sample(rng.random((N, 3)))
    np.testing.assert_allclose(pdf, pt.pdf(d), rtol=1e-12)
    est = pt.eval(d) * np.maximum(d[:, 2:], 0) / pdf[:, None]
    exact = (np.array([ggx.directional_albedo(mu, a, f) for f in pt.f0[0]]) + pt.kd[0]
             + c * ggx.directional_albedo(mu, ac, f0c))
    se = est.std(0) / math.sqrt(N)
    assert np.all(np.abs(est.mean(0) - exact) < MC_SIGMAS * se), (est.mean(0), exact, se)
    plain = PointGGX.at(n[:4], v[:4], albedo[:4], np.full((4, 3), 0.04), np.full(4, 0.3), np.full(4, a))
    coated = pt.subset(np.arange(4)).eval(d[:4])
    assert plain.coat is None and np.all(coated >= plain.eval(d[:4])) and np.any(coated > plain.eval(d[:4]))

def test_view_clamp_at_silhouettes():
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    v = np.array([[1.0, 0.0, -0.2], [0.0, 0.0, -1.0], [0.6, 0.0, 0.8]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    c = ggx.clamp_view(n, v)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1, rtol=1e-12)
    np.testing.assert_allclose(c[:2, 2], ggx.COS_VIEW_MIN, rtol=1e-12)
    assert c[0, 0] > 0.99                                 # kept its azimuth
    np.testing.assert_array_equal(c[2], v[2])


# --------------------------------------------------------------------------
# the SH tables of the lobe (prtusd.shmath.ggx_table)


def test_stored_table_matches_a_fresh_projection():
    """A few nodes of ggx_lobe.npz against project() at a coarser quadrature (converged to ≪ 1e-4 there)."""
    t = ggx_table.load_table()
    B = ggx_table.TABLE_BANDS
    assert t.zonal_a.shape == (t.roughness.size, t.cos_view.size, B, B)
    r_nodes, mu_nodes = ggx_table.grid()
    np.testing.assert_array_equal(t.roughness, r_nodes)
    np.testing.assert_array_equal(t.cos_view, mu_nodes)
    for i, j, b in ((3, 0, 3), (13, 16, 5), (22, 32, 8), (32, 5, 4), (8, 29, 6)):
        th, za, zb = ggx_table.project(t.roughness[i], t.cos_view[j], b, nodes=(128, 256))
        scale = np.abs(za).max() + np.abs(zb).max()
        assert abs(th - t.theta_d[i, j, b - 1]) < 1e-6          # the same axis search, stored in float32
        assert np.abs(za - t.zonal_a[i, j, b - 1]).max() < 2e-4 * scale, (i, j)
        assert np.abs(zb - t.zonal_b[i, j, b - 1]).max() < 2e-4 * scale, (i, j)


def hemisphere_nodes(n_t=160, n_p=320):
    """Upper-hemisphere directions and dω: Gauss–Legendre in cos θ ∈ (0, 1), midpoint φ."""
    x, w = np.polynomial.legendre.leggauss(n_t)
    c, wc = 0.5 * (x + 1), 0.5 * w
    phi = 2 * math.pi * (np.arange(n_p) + 0.5) / n_p
    C, P = np.meshgrid(c, phi, indexing="ij")
    S = np.sqrt(1 - C * C)
    d = np.stack([S * np.cos(P), S * np.sin(P), C], -1).reshape(-1, 3)
    return d, np.outer(wc, np.full(n_p, 2 * math.pi / n_p)).ravel()


@pytest.mark.parametrize("roughness, mu", [(0.7, 0.5), (1.0, 0.2), (0.5, 0.9)])
def test_projection_against_direct_quadrature(roughness, mu):
    """project()'s zonal coefficients equal a plain ω-space quadrature of the split slices (broad lobes)."""
    d, w = hemisphere_nodes()
    a = float(ggx.alpha_of(roughness))
    n = np.tile([0.0, 0.0, 1.0], (len(d), 1))
    v = np.tile(ggx.view_local(mu), (len(d), 1))
    base, ws = ggx.specular_parts(n, v, d, a)
    th, za, zb = ggx_table.project(roughness, mu)
    axis = np.array([-math.sin(th), 0.0, math.cos(th)])
    y = ggx_table._legendre(d @ axis, ggx_table.TABLE_BANDS)
    np.testing.assert_allclose((w * base * (1 - ws)) @ y, za, atol=2e-4 * np.abs(za).max())
    np.testing.assert_allclose((w * base * ws) @ y, zb, atol=2e-4 * np.abs(za).max())


def test_zonal_fit_is_exact_for_symmetric_lobes():
    """At v = n (any roughness), and at roughness 1 (D = 1/π) with F = 1, the slice is symmetric about n."""
    # zonal_loss is √(1 − captured/total): a quadrature error ε in the ratio shows as √ε.
    for r in (0.2, 0.6, 1.0):
        assert ggx_table.zonal_loss(r, 1.0, 8, nodes=(64, 128)) < 1e-4
    assert ggx_table.zonal_loss(1.0, 0.3, 8, nodes=(64, 128)) < 1e-4
    assert abs(ggx_table.project(1.0, 0.3, nodes=(64, 128))[0]) < 1e-4      # the axis search is flat there
    # A grazing glossy lobe is not: the fit loses something, less about d than about r.
    about_d = ggx_table.zonal_loss(0.5, 0.2, 5, nodes=(64, 128))
    about_r = ggx_table.zonal_loss(0.5, 0.2, 5, theta_d=math.acos(0.2), nodes=(64, 128))
    assert 0.01 < about_d < about_r


def test_lobe_sh_is_the_rotated_zonal_fit():
    """lobe_sh at table nodes in world space: its error against the full projection is zonal_loss, exactly.

    The zonal fit is an orthogonal projection, so ‖ρ − ρ_zonal‖² = ‖ρ‖² − Σ z_l²
    (Pythagoras) inside the band limit; checked with a tilted normal and view.
    """
    t = ggx_table.load_table()
    bands = 5
    i, j = 16, 12
    r, mu = float(t.roughness[i]), float(t.cos_view[j])
    rot = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))[0]
    n_w = rot @ np.array([0.0, 0.0, 1.0])
    v_w = rot @ ggx.view_local(mu)
    f0 = np.array([0.04, 0.5, 1.0])
    rho = ggx_table.lobe_sh(n_w[None], v_w[None], r, f0, bands)[0]          # (B², 3)
    l, ma, mb = ggx_table.slice_nodes(r, mu)
    y = sh.eval_basis(l @ rot.T, bands)
    for c in range(3):
        full = (f0[c] * ma + mb) @ y
        err = np.linalg.norm(rho[:, c] - full) / np.linalg.norm(full)
        loss = ggx_table.zonal_loss(r, mu, bands, f0=f0[c])
        assert abs(err - loss) < 2e-3 + 0.02 * loss, (c, err, loss)


def test_lookup_interpolates_between_nodes():
    t = ggx_table.load_table()
    th, za, zb = ggx_table.lookup(t.roughness[[4, 5]], t.cos_view[[7, 7]], 5, t)
    np.testing.assert_allclose(za, t.zonal_a[[4, 5], [7, 7], 4, :5], rtol=1e-12)
    np.testing.assert_allclose(th, t.theta_d[[4, 5], [7, 7], 4], rtol=1e-12)
    mid = ggx_table.lookup(0.5 * (t.roughness[4] + t.roughness[5]), t.cos_view[7], 5, t)[1][0]
    np.testing.assert_allclose(mid, 0.5 * (t.zonal_a[4, 7, 4, :5] + t.zonal_a[5, 7, 4, :5]), rtol=1e-6)
    with pytest.raises(ValueError):
        ggx_table.lobe_sh(np.array([[0.0, 0, 1]]), np.array([[0.0, 0, 1]]), 0.5, 0.04, 9)


# --------------------------------------------------------------------------
# prtusd reference --lobe


def test_reference_lobe_option(demo_stage, tmp_path):
    """``--lobe ggx`` (default) and ``--lobe phong`` render the glossy demo differently; a bad lobe exits 2."""
    runner = CliRunner()
    images = {}
    for lobe in ("ggx", "phong", None):
        out = tmp_path / f"{lobe}.exr"
        args = ["reference", str(demo_stage), "-o", str(out), "--spp", "2", "--width", "32", "--height", "18",
                "--jobs", "2", "--quiet"] + (["--lobe", lobe] if lobe else [])
        res = runner.invoke(main, args)
        assert res.exit_code == 0, res.output
        images[lobe] = read_image(out)
    np.testing.assert_array_equal(images["ggx"], images[None])
    assert np.abs(images["ggx"] - images["phong"]).max() > 1e-3
    res = runner.invoke(main, ["reference", str(demo_stage), "-o", str(tmp_path / "x.exr"), "--lobe", "cook"])
    assert res.exit_code == 2
