"""Tests of prtusd.shmath.brdf: Fresnel and F0, the lobe's normalization, its SH, sampling, textures.

Three layers, as Mitsuba tests BSDFs: closed forms (F0 of ior 1.5, the lobe
integrating to 1), exact quadrature against the SH side (Parseval gives the
band-limit error of a lobe in closed form), and statistics (a chi-square of
the lobe sampler against its pdf; the mixture's estimator against the
albedo). Every tolerance says where it comes from; generators are seeded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from prtusd.shmath import brdf, brdf_sampling, sh, zonal
from prtusd.shmath.sampling import orthonormal_frames
from prtusd.usd import material
from prtusd.usd.material import Material, UVTexture

# float64 rounding of a few arithmetic operations on O(1) values.
F64_TOL = 1e-12
# Gauss–Legendre with 400 nodes on an interval where the integrand is
# analytic (or a polynomial of degree < 800): converged to rounding; sums of
# 400 O(1) terms round to ≲ 1e-13.
QUAD_TOL = 1e-10
# Chi-square tests: reject below this p-value (seeded, so a pass is
# reproducible; 1e-3 makes a false alarm on a changed seed rare).
CHI2_ALPHA = 1e-3
# Monte Carlo means: within this many standard errors (estimated from the
# samples) of the exact value. A normal deviate exceeds 5σ with p = 6e-7.
MC_SIGMAS = 5.0


def exponent_tol(exponent: float) -> float:
    """QUAD_TOL plus the rounding of x = r·ω recomputed from a direction (a few ulp) raised
    to the power e: a relative e·4·eps (2e-10 at the mirror limit e = 1e6)."""
    return QUAD_TOL + (exponent + 1.0) * 4 * np.finfo(np.float64).eps


def gl_interval(a: float, b: float, n: int = 400):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (b - a) * x + 0.5 * (b + a), 0.5 * (b - a) * w


def zonal_dirs(axis: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Directions at cos θ = x from ``axis`` (φ = 0 in the Duff frame)."""
    t, _s = orthonormal_frames(axis[None, :])
    return x[:, None] * axis[None, :] + np.sqrt(np.maximum(0.0, 1.0 - x * x))[:, None] * t


def glossy_only(axis, exponent, count):
    """PointBRDF that is the lobe alone (kd = 0, ks = 1) about ``axis``, n = axis."""
    a = np.broadcast_to(axis, (count, 3)).astype(np.float64)
    return brdf_sampling.PointBRDF(normal=a.copy(), reflected=a.copy(), kd=np.zeros((count, 3)),
                          ks=np.ones((count, 3)), exponent=np.full(count, float(exponent)))


AXIS = np.array([0.3, -0.5, 0.8124]) / np.linalg.norm([0.3, -0.5, 0.8124])


# --------------------------------------------------------------------------
# Fresnel and F0


def test_f0_from_ior_is_004_for_glass():
    m = Material(path="/m", ior=1.5, metallic=0.0)
    np.testing.assert_allclose(brdf.fresnel_f0(m), [0.04] * 3, rtol=0, atol=F64_TOL)
    np.testing.assert_allclose(brdf.fresnel_f0(Material(path="/m", ior=1.0)), 0.0, atol=F64_TOL)


def test_metallic_one_gives_albedo_and_metallic_mixes_linearly():
    albedo = np.array([0.9, 0.6, 0.2])
    metal = Material(path="/m", diffuse_color=albedo, metallic=1.0, ior=1.5)
    np.testing.assert_allclose(brdf.fresnel_f0(metal), albedo, atol=F64_TOL)
    half = Material(path="/m", diffuse_color=albedo, metallic=0.5, ior=1.5)
    np.testing.assert_allclose(brdf.fresnel_f0(half), 0.5 * (0.04 + albedo), atol=F64_TOL)
    # Per-point albedo (a texture) mixes per point.
    pts = np.array([[1.0, 0.0, 0.0], [0.0, 0.5, 1.0]])
    np.testing.assert_allclose(brdf.fresnel_f0(half, pts), 0.5 * (0.04 + pts), atol=F64_TOL)


def test_specular_workflow_uses_specular_color_and_ignores_metallic():
    m = Material(path="/m", diffuse_color=np.array([0.2, 0.3, 0.4]), metallic=1.0,
                 use_specular_workflow=True, specular_color=np.array([0.1, 0.5, 0.9]))
    np.testing.assert_allclose(brdf.fresnel_f0(m), [0.1, 0.5, 0.9], atol=F64_TOL)
    assert brdf.effective_metallic(m) == 0.0
    F = np.array([0.25, 0.5, 1.0])
    np.testing.assert_allclose(brdf.diffuse_weight(m, F), 1.0 - F, atol=F64_TOL)


def test_schlick_limits_and_monotone():
    f0 = np.array([0.04, 0.5, 1.0])
    np.testing.assert_allclose(brdf.schlick(f0, 1.0), f0, atol=F64_TOL)
    np.testing.assert_allclose(brdf.schlick(f0, 0.0), 1.0, atol=F64_TOL)
    np.testing.assert_allclose(brdf.schlick(f0, -0.3), 1.0, atol=F64_TOL)  # back side: clipped
    c = np.linspace(0, 1, 101)
    F = brdf.schlick(f0[0], c)[:, 0]
    assert np.all(np.diff(F) <= 0)
    np.testing.assert_allclose(brdf.schlick(0.04, 0.5), 0.04 + 0.96 / 32, atol=F64_TOL)


def test_reflect():
    n = np.array([[0.0, 1.0, 0.0]])
    v = np.array([[1.0, 1.0, 0.0]]) / math.sqrt(2)
    np.testing.assert_allclose(brdf.reflect(v, n), [[-1 / math.sqrt(2), 1 / math.sqrt(2), 0]], atol=F64_TOL)


# --------------------------------------------------------------------------
# the lobe


@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.88, 10.5, 245.0, 1e4, zonal.EXPONENT_MAX])
def test_lobe_is_normalized_as_a_brdf(exponent):
    """∫ ρ (r·ω) dω = 1 with ρ the pointwise lobe PointBRDF evaluates (kd = 0, F = 1).

    The integrand is zonal about r: 2π ∫ ρ(x) x dx over x = r·ω ∈ [0, 1],
    on [1 − 60/(e+1), 1] where x^(e+1) ≥ e^-60 (the rest is below 1e-26).
    """
    lo = max(0.0, 1.0 - 60.0 / (exponent + 1.0))
    x, w = gl_interval(lo, 1.0)
    b = glossy_only(AXIS, exponent, x.size)
    f = b.eval(zonal_dirs(AXIS, x))[:, 0]
    assert np.isfinite(f).all()
    np.testing.assert_allclose(2 * math.pi * np.sum(w * f * x), 1.0, rtol=exponent_tol(exponent))


@pytest.mark.parametrize("exponent", [0.0, 2.88, 245.0, zonal.EXPONENT_MAX])
def test_lobe_pdf_integrates_to_one(exponent):
    lo = max(0.0, 1.0 - 60.0 / (exponent + 1.0))
    x, w = gl_interval(lo, 1.0)
    p = brdf_sampling.lobe_pdf(np.broadcast_to(AXIS, (x.size, 3)), exponent, zonal_dirs(AXIS, x))
    np.testing.assert_allclose(2 * math.pi * np.sum(w * p), 1.0, rtol=exponent_tol(exponent))


def test_pointwise_lobe_matches_its_sh_by_parseval():
    """The pointwise lobe against its SH reconstruction (rough lobe, roughness 0.8, B = 8).

    The reconstruction is the orthogonal projection, so the L² error is, by
    Parseval, exactly √(‖ρ‖² − Σ_{l<B} z_l²) with ‖ρ‖² = ((e+2)/2π)²·2π/(2e+1):
    the band-limit error in closed form. Quadrature (zonal about r, split at
    the kink x = 0) must reproduce it, and the reconstruction at r must
    approach the peak (e+2)/(2π) within the stated L∞ tail bound
    Σ_{l≥B} |z_l|·√((2l+1)/4π) (computed to l = 200).
    """
    mat = Material(path="/m", roughness=0.8)
    e = brdf.lobe_exponent(mat)
    np.testing.assert_allclose(e, 2.0 / 0.8 ** 4 - 2.0, rtol=F64_TOL)
    bands = 8
    coeffs = brdf.lobe_sh(mat, AXIS[None, :], bands)[0]
    xa, wa = gl_interval(-1.0, 0.0)
    xb, wb = gl_interval(0.0, 1.0)
    x, w = np.concatenate([xa, xb]), np.concatenate([wa, wb])
    dirs = zonal_dirs(AXIS, x)
    pointwise = glossy_only(AXIS, e, x.size).eval(dirs)[:, 0]
    recon = sh.eval_basis(dirs, bands) @ coeffs
    l2 = math.sqrt(2 * math.pi * np.sum(w * (pointwise - recon) ** 2))
    norm2 = ((e + 2) / (2 * math.pi)) ** 2 * 2 * math.pi / (2 * e + 1)
    z = zonal.cosine_power_zonal(e, bands)
    parseval = math.sqrt(norm2 - np.sum(z ** 2))
    assert parseval > 1e-3  # a real band-limit error, not a vacuous test
    np.testing.assert_allclose(l2, parseval, rtol=1e-6)  # sqrt of a difference of O(1) sums: 1e-12/1e-6
    tail = zonal.cosine_power_zonal(e, 200)[bands:]
    linf = np.sum(np.abs(tail) * np.sqrt((2 * np.arange(bands, 200) + 1) / (4 * math.pi)))
    peak = (e + 2) / (2 * math.pi)
    assert abs(recon[np.argmax(x)] - peak) <= linf + 1e-9


def test_window_is_applied_to_the_zonal_coefficients():
    mat = Material(path="/m", roughness=0.3)
    plain = brdf.lobe_zonal(mat, 5)
    np.testing.assert_allclose(brdf.lobe_zonal(mat, 5, "hann"), plain * zonal.window(5, "hann"), atol=F64_TOL)
    sigma = np.array([1.0, 0.5, 0.25, 0.125, 0.0])
    np.testing.assert_allclose(brdf.lobe_zonal(mat, 5, sigma), plain * sigma, atol=F64_TOL)
    with pytest.raises(ValueError):
        brdf.lobe_zonal(mat, 5, np.ones(4))


def test_mirror_limit_is_finite_and_sharp():
    mat = Material(path="/m", roughness=0.0)
    e = brdf.lobe_exponent(mat)
    assert e == zonal.EXPONENT_MAX
    assert np.isfinite(brdf.lobe_sh(mat, AXIS[None, :], 8)).all()
    rng = np.random.default_rng(7)
    d = brdf_sampling.sample_lobe(np.broadcast_to(AXIS, (10000, 3)), e, rng.random((10000, 2)))
    assert np.isfinite(d).all()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    # cos θ ~ ξ^(1/(e+1)): P(θ > θ0) = 1 − cos(θ0)^(e+1); θ0 = 5 mrad gives e^-12.5 ≈ 4e-6.
    assert np.arccos(np.clip(d @ AXIS, -1, 1)).max() < 5e-3
    p = brdf_sampling.lobe_pdf(np.broadcast_to(AXIS, (10000, 3)), e, d)
    assert np.isfinite(p).all() and (p > 0).all()


@pytest.mark.parametrize("exponent", [0.0, 2.88, 245.0, zonal.EXPONENT_MAX])
def test_lobe_sampler_chi_square_against_its_pdf(exponent):
    """Histogram of sampled (cos θ, φ) about r against the pdf integrated over each bin.

    Bins: 10 in x = cos θ over [x_lo, 1] (x_lo as in the normalization test)
    × 8 in φ; expected counts from Gauss–Legendre of :func:`lobe_pdf`.
    """
    n = 200_000
    rng = np.random.default_rng(11)
    axis = np.broadcast_to(AXIS, (n, 3))
    d = brdf_sampling.sample_lobe(axis, exponent, rng.random((n, 2)))
    t, s = orthonormal_frames(AXIS[None, :])
    x = d @ AXIS
    phi = np.mod(np.arctan2(d @ s[0], d @ t[0]), 2 * math.pi)
    lo = max(0.0, 1.0 - 60.0 / (exponent + 1.0))
    x_edges = np.linspace(lo, 1.0, 11)
    n_phi = 8
    counts, _, _ = np.histogram2d(x, phi, bins=[x_edges, np.linspace(0, 2 * math.pi, n_phi + 1)])
    expected = np.empty(10)
    for i in range(10):
        xx, ww = gl_interval(x_edges[i], x_edges[i + 1], 64)
        expected[i] = 2 * math.pi * np.sum(ww * brdf_sampling.lobe_pdf(np.broadcast_to(AXIS, (xx.size, 3)), exponent,
                                                            zonal_dirs(AXIS, xx)))
    np.testing.assert_allclose(expected.sum(), 1.0, rtol=1e-8)
    exp_counts = np.repeat(expected[:, None] / n_phi, n_phi, axis=1) * n
    keep = exp_counts > 5  # the chi-square approximation needs ≥ 5 expected per cell
    chi2 = np.sum((counts[keep] - exp_counts[keep]) ** 2 / exp_counts[keep])
    dof = keep.sum() - 1
    assert stats.chi2.sf(chi2, dof) > CHI2_ALPHA, (chi2, dof)


def test_cosine_sampler_chi_square():
    n = 100_000
    rng = np.random.default_rng(3)
    nrm = np.broadcast_to(AXIS, (n, 3))
    d = brdf_sampling.sample_cosine(nrm, rng.random((n, 2)))
    # cos θ has cdf cos²θ: uniform in x² = cos²θ.
    counts = np.histogram((d @ AXIS) ** 2, bins=20, range=(0, 1))[0]
    chi2, p = stats.chisquare(counts)
    assert p > CHI2_ALPHA


def test_mixture_estimator_is_unbiased_for_the_albedo():
    """E[f cos / pdf] = ∫ f max(0, n·ω) dω = kd + ks (view along n: r = n, ∫ρ cos = 1)."""
    n = 200_000
    rng = np.random.default_rng(5)
    nrm = np.broadcast_to(AXIS, (n, 3)).copy()
    albedo = np.broadcast_to([0.7, 0.4, 0.1], (n, 3))
    b = brdf_sampling.PointBRDF.at(nrm, nrm, albedo, np.full((n, 3), 0.3), np.full(n, 0.2), np.full(n, 30.0))
    d, pdf = b.sample(rng.random((n, 3)))
    np.testing.assert_allclose(pdf, b.pdf(d), rtol=F64_TOL)
    cos = np.maximum(np.sum(d * nrm, axis=1), 0)
    est = b.eval(d) * (cos / pdf)[:, None]
    exact = b.kd[0] + b.ks[0]
    err = np.abs(est.mean(0) - exact)
    se = est.std(0) / math.sqrt(n)
    assert (se > 0).all()
    assert (err < MC_SIGMAS * se).all(), (est.mean(0), exact, se)


# --------------------------------------------------------------------------
# the SH shading expression


def test_shade_reference_glossy_white_furnace_within_band_limit():
    """Constant dome L, unoccluded T, metallic 1 with albedo 1 (F = 1), view along n.

    Lo = L·Σ_{l<B} z^cos_l z^ρ_l (the band-limited inner product of the
    clamped cosine and the lobe, both about n, by the addition theorem
    Σ_m y_lm(n)² = (2l+1)/4π); the exact ∫ρ cos = Σ_{all l} … = 1
    differs by the tails, bounded by Cauchy–Schwarz with Parseval norms
    (‖max(0, cos)‖² = 2π/3, ‖ρ‖² = ((e+2)/2π)²·2π/(2e+1)).
    """
    bands = 5
    k = bands * bands
    L = np.zeros((k, 3))
    L[0] = math.sqrt(4 * math.pi) * np.array([1.0, 2.0, 0.5])
    n = AXIS[None, :]
    T = zonal.rotate_zonal(zonal.clamped_cosine_zonal(bands), n)
    for roughness in (0.3, 0.6, 1.0):
        mat = Material(path="/m", diffuse_color=np.ones(3), metallic=1.0, roughness=roughness)
        lo = brdf.shade_reference(L, T, n, n, mat)[0]
        e = brdf.lobe_exponent(mat)
        zc = zonal.clamped_cosine_zonal(bands)
        zr = zonal.cosine_power_zonal(e, bands)
        inner = np.sum(zc * zr)
        np.testing.assert_allclose(lo, inner * np.array([1.0, 2.0, 0.5]), rtol=1e-12)
        tail_c = math.sqrt(max(2 * math.pi / 3 - np.sum(zc ** 2), 0))
        tail_r = math.sqrt(max(((e + 2) / (2 * math.pi)) ** 2 * 2 * math.pi / (2 * e + 1) - np.sum(zr ** 2), 0))
        assert abs(inner - 1.0) <= tail_c * tail_r + 1e-12


def test_shade_reference_equals_quadrature_of_band_limited_product():
    """Random band-limited L, T; the expression against exact quadrature of L_B T_B (kd/π + F ρ_B).

    Σ C L T ρ = ∫ L_B T_B ρ_B dω exactly, and the quadrature of order
    3(B−1) integrates that product exactly.
    """
    bands = 4
    k = bands * bands
    rng = np.random.default_rng(2)
    L = rng.normal(size=(k, 3))
    npts = 6
    T = rng.normal(size=(npts, k))
    nrm = rng.normal(size=(npts, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    v = nrm + 0.7 * rng.normal(size=(npts, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    mat = Material(path="/m", diffuse_color=np.array([0.8, 0.5, 0.3]), metallic=0.3, roughness=0.5, ior=1.6)
    got = brdf.shade_reference(L, T, nrm, v, mat)
    dirs, w = sh.quadrature(3 * (bands - 1))
    Y = sh.eval_basis(dirs, bands)
    albedo = mat.diffuse_color
    f0 = 0.7 * ((1.6 - 1) / 2.6) ** 2 + 0.3 * albedo
    for p in range(npts):
        c = float(nrm[p] @ v[p])
        F = f0 + (1 - f0) * (1 - max(c, 0.0)) ** 5
        r = 2 * c * nrm[p] - v[p]
        rho = brdf.lobe_sh(mat, r[None, :], bands)[0]
        LT = (Y @ L) * (Y @ T[p])[:, None]
        diffuse = 0.7 * (1 - F) * albedo / math.pi * (w @ LT)
        glossy = F * (w @ (LT * (Y @ rho)[:, None]))
        np.testing.assert_allclose(got[p], diffuse + glossy, rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------
# textures


def write_png(path, pixels):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], "uint8")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(pixels)
    out.close()


def test_albedo_texture_decode_bilinear_wrap_scale_bias(tmp_path):
    pixels = np.zeros((2, 4, 3), np.uint8)
    pixels[0, :, 0] = [0, 64, 128, 255]      # top row: ramp in red
    pixels[1, :, 1] = 255                     # bottom row: green
    path = tmp_path / "albedo.png"
    write_png(path, pixels)
    tex = UVTexture(file=str(path))
    texels = material.load_albedo_texture(tex)
    assert texels.shape == (2, 4, 4)
    srgb = pixels / 255.0
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(texels[..., :3], lin, atol=1e-6)   # 8-bit + auto → sRGB decoded
    raw = material.load_albedo_texture(UVTexture(file=str(path), source_color_space="raw"))
    np.testing.assert_allclose(raw[..., :3], srgb, atol=1e-6)
    # Texel centres: st = ((i + ½)/W, 1 − (j + ½)/H) reads texel (row j, column i).
    st = np.array([[(i + 0.5) / 4, 1 - (j + 0.5) / 2] for j in range(2) for i in range(4)])
    got = material.sample_albedo(texels, tex, st)
    np.testing.assert_allclose(got, texels[..., :3].reshape(-1, 3), atol=1e-12)
    # Halfway between two texels: their mean; repeat wraps column 3 to column 0.
    mid = material.sample_albedo(texels, tex, np.array([[1.0, 0.75], [0.0, 0.75]]))
    np.testing.assert_allclose(mid[0], 0.5 * (texels[0, 3, :3] + texels[0, 0, :3]), atol=1e-12)
    np.testing.assert_allclose(mid[1], mid[0], atol=1e-12)
    clamp = UVTexture(file=str(path), wrap_s="clamp", wrap_t="clamp")
    np.testing.assert_allclose(material.sample_albedo(texels, clamp, np.array([[1.0, 0.75]]))[0],
                               texels[0, 3, :3], atol=1e-12)
    sb = UVTexture(file=str(path), scale=np.array([2.0, 2.0, 2.0, 1.0]), bias=np.array([0.1, 0.1, 0.1, 0.0]),
                   output="r")
    got = material.sample_albedo(texels, sb, st[:1])
    np.testing.assert_allclose(got[0], [2 * texels[0, 0, 0] + 0.1] * 3, atol=1e-12)
    assert material.load_albedo_texture(UVTexture(file=str(tmp_path / "missing.png"))) is None
