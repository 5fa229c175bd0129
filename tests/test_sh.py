"""Tests of prtusd.shmath.sh: closed forms, cross-checks against scipy and sympy, exact quadrature.

Tolerances are named below with where they come from. Random inputs are
seeded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special

from prtusd.shmath import latlong, sh, triple
from prtusd.shmath import zonal as zonal_m

# float64 rounding of an O(l)-step recurrence on values of size O(1): a few
# times l·eps ≈ 1e-14; 1e-12 leaves two orders of margin, and any convention
# or normalization error is O(1).
F64_TOL = 1e-12
# Quadrature that is exact in exact arithmetic: only rounding of sums of a
# few thousand O(1) terms remains (≲ 1e-14).
EXACT_QUAD_TOL = 1e-12
# Orthonormality to 1e-12 at up to 20 bands.
ORTHO_TOL = 1e-10
# Fast path vs recurrence: monomial coefficients of N_lm·P_l^(m) for l ≤ 5
# are at most ~20, so Horner rounding is ≲ 20·eps ≈ 5e-15.
FAST_TOL = 1e-13
# float32 evaluation of B = 5 vs float64: input rounding (|∇y| < 3.8 times
# 6e-8) plus ~10 float32 operations on values ≤ 1.3 (1.2e-7 each): ≲ 2e-6.
F32_TOL = 2e-6
# y_l0 at the poles: the fast path sums ≤ 3 Horner terms, the recurrence
# takes ≤ l steps; either rounds by a few ulp (8 eps = 1.8e-15).
POLE_RTOL = 8 * np.finfo(np.float64).eps
# Latlong projection after Richardson extrapolation of H = 24 and 48: the
# O(h²) term cancels, the O(h⁴) remainder measured 1e-5 for a unit-scale
# 4-band function; a 1e-4 relative scale error in the projection fails.
RICHARDSON_TOL = 5e-5
# Real-Gaunt entries from sympy are exact; ours are float64 quadrature.
GAUNT_TOL = 1e-13

C1 = math.sqrt(3.0 / (4.0 * math.pi))


def random_dirs(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def scipy_real_sh(l, m, dirs):
    """Our y_lm from scipy's complex Y_l^m (Condon–Shortley) by the documented relation."""
    theta = np.arccos(np.clip(dirs[:, 2], -1.0, 1.0))
    phi = np.arctan2(dirs[:, 1], dirs[:, 0])
    y = special.sph_harm_y(l, abs(m), theta, phi)
    if m > 0:
        return (-1) ** m * math.sqrt(2.0) * y.real
    if m < 0:
        return (-1) ** m * math.sqrt(2.0) * y.imag
    return y.real


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# --------------------------------------------------------------------------
# indexing


def test_index_round_trip():
    i = 0
    for l in range(12):
        for m in range(-l, l + 1):
            assert sh.index(l, m) == i
            assert sh.lm(i) == (l, m)
            i += 1
    assert sh.n_coeffs(5) == 25 and sh.bands_of(25) == 5
    with pytest.raises(ValueError):
        sh.bands_of(24)
    with pytest.raises(ValueError):
        sh.index(2, 3)


def test_expand_bands():
    e = sh.expand_bands(np.array([1.0, 2.0, 3.0]))
    assert e.tolist() == [1, 2, 2, 2, 3, 3, 3, 3, 3]
    assert sh.expand_bands(np.ones((4, 3))).shape == (4, 9)


# --------------------------------------------------------------------------
# basis


@pytest.mark.parametrize("bands", [1, 5, 10, 16, 20])
def test_orthonormal_by_quadrature(bands):
    dirs, w = sh.quadrature(2 * (bands - 1))
    y = sh.eval_basis(dirs, bands)
    assert np.all(np.isfinite(y))
    gram = (y * w[:, None]).T @ y
    assert np.abs(gram - np.eye(bands * bands)).max() < ORTHO_TOL


def test_high_band_no_overflow():
    rng = np.random.default_rng(7)
    dirs = np.vstack([random_dirs(rng, 200), np.eye(3), -np.eye(3)])
    y = sh.eval_basis(dirs, 40)
    assert np.all(np.isfinite(y))
    # Unsöld: Σ_m y_lm² = (2l+1)/(4π) at every direction, for every band.
    for l in (20, 30, 39):
        band = y[:, l * l:(l + 1) ** 2]
        np.testing.assert_allclose((band ** 2).sum(1), (2 * l + 1) / (4 * np.pi), rtol=1e-11)


def test_matches_scipy_under_stated_relation():
    rng = np.random.default_rng(1)
    dirs = random_dirs(rng, 500)
    y = sh.eval_basis(dirs, 11, method="general")
    for l in range(11):
        scale = math.sqrt(2 * (2 * l + 1) / (4 * math.pi))  # bound on |y_lm|
        for m in range(-l, l + 1):
            ref = scipy_real_sh(l, m, dirs)
            err = np.abs(y[:, sh.index(l, m)] - ref).max()
            assert err < F64_TOL * scale, (l, m, err)


def test_sign_convention_first_band():
    rng = np.random.default_rng(2)
    d = random_dirs(rng, 50)
    y = sh.eval_basis(d, 2)
    np.testing.assert_allclose(y[:, 0], 0.5 / math.sqrt(math.pi), rtol=1e-15)
    np.testing.assert_allclose(y[:, 1], C1 * d[:, 1], rtol=1e-14)  # y_{1,-1} = +c y
    np.testing.assert_allclose(y[:, 2], C1 * d[:, 2], rtol=1e-14)  # y_{1,0} = +c z
    np.testing.assert_allclose(y[:, 3], C1 * d[:, 0], rtol=1e-14)  # y_{1,1} = +c x


@pytest.mark.parametrize("method", ["fast", "general"])
def test_poles_and_axes_exact(method):
    axes = np.vstack([np.eye(3), -np.eye(3)])
    bands = 6
    y = sh.eval_basis(axes, bands, method=method)
    assert np.all(np.isfinite(y))
    # l = 1 on the six axes: exactly c times the coordinate.
    np.testing.assert_allclose(y[:, [3, 1, 2]], C1 * axes, rtol=0, atol=1e-16)
    for l in range(bands):
        norm = math.sqrt((2 * l + 1) / (4 * math.pi))
        for sign, row in ((1, 2), (-1, 5)):  # ±Z
            np.testing.assert_allclose(y[row, sh.index(l, 0)], sign ** l * norm, rtol=POLE_RTOL)
            others = [sh.index(l, m) for m in range(-l, l + 1) if m != 0]
            assert np.all(y[row, others] == 0.0)  # exactly zero at the poles
    # +X: y_22 = √(15/(16π)), y_20 = -√(5/(16π)), y_2,-2 = y_2,±1 = 0 exactly.
    x = y[0]
    assert x[sh.index(2, 2)] == pytest.approx(math.sqrt(15 / (16 * math.pi)), rel=1e-15)
    assert x[sh.index(2, 0)] == pytest.approx(-math.sqrt(5 / (16 * math.pi)), rel=1e-15)
    assert x[sh.index(2, -2)] == 0 and x[sh.index(2, -1)] == 0 and x[sh.index(2, 1)] == 0


def test_fast_equals_general():
    rng = np.random.default_rng(3)
    dirs = np.vstack([random_dirs(rng, 3000), np.eye(3), -np.eye(3)])
    for bands in range(1, sh.FAST_BANDS + 1):
        fast = sh.eval_basis(dirs, bands, method="fast")
        slow = sh.eval_basis(dirs, bands, method="general")
        assert np.abs(fast - slow).max() < FAST_TOL, bands
    with pytest.raises(ValueError):
        sh.eval_basis(dirs, sh.FAST_BANDS + 1, method="fast")


def test_float32_within_bound_of_float64():
    rng = np.random.default_rng(4)
    dirs = random_dirs(rng, 20000)
    ref = sh.eval_basis(dirs, 5, np.float64)
    for method in ("fast", "general"):
        y32 = sh.eval_basis(dirs, 5, np.float32, method=method)
        assert y32.dtype == np.float32
        assert np.abs(y32 - ref).max() < F32_TOL, method
    y32 = sh.eval_basis(dirs.astype(np.float32), 16, np.float32)
    assert np.abs(y32 - sh.eval_basis(dirs, 16)).max() < 10 * F32_TOL  # input rounding: |∇y| < 25 for l ≤ 15, × 6e-8


def test_shapes_chunks_and_out():
    rng = np.random.default_rng(5)
    n = sh._CHUNK * 2 + 17  # crosses chunk boundaries
    dirs = random_dirs(rng, n)
    y = sh.eval_basis(dirs, 4)
    one_by_one = np.stack([sh.eval_basis(d[None], 4)[0] for d in dirs[[0, sh._CHUNK, n - 1]]])
    np.testing.assert_array_equal(y[[0, sh._CHUNK, n - 1]], one_by_one)
    grid = sh.eval_basis(dirs[:12].reshape(3, 4, 3), 4)
    assert grid.shape == (3, 4, 16)
    np.testing.assert_array_equal(grid.reshape(12, 16), y[:12])
    out = np.empty((n, 16), np.float32)
    assert sh.eval_basis(dirs, 4, np.float32, out=out) is out
    assert sh.eval_basis(np.zeros((0, 3)), 3).shape == (0, 9)
    with pytest.raises(ValueError):
        sh.eval_basis(np.zeros((4, 2)), 3)
    with pytest.raises(ValueError):
        sh.eval_basis(dirs, 4, out=np.empty((n, 9)))


def test_eval_sh_and_project_function_round_trip():
    rng = np.random.default_rng(6)
    c = rng.normal(size=(25, 3))
    coeffs = sh.project_function(lambda d: sh.eval_sh(c, d), 5)
    np.testing.assert_allclose(coeffs, c, atol=EXACT_QUAD_TOL)
    c1 = sh.project_function(lambda d: sh.eval_sh(c[:, 0], d), 5)
    np.testing.assert_allclose(c1, c[:, 0], atol=EXACT_QUAD_TOL)
    # Projection onto fewer bands keeps the leading coefficients.
    np.testing.assert_allclose(sh.project_function(lambda d: sh.eval_sh(c, d), 3), c[:9],
                               atol=EXACT_QUAD_TOL)


# --------------------------------------------------------------------------
# quadrature


def monomial_integral(a, b, c):
    """∫ x^a y^b z^c dω: 2 Γ((a+1)/2)Γ((b+1)/2)Γ((c+1)/2)/Γ((a+b+c+3)/2), or 0 if any is odd."""
    if a % 2 or b % 2 or c % 2:
        return 0.0
    g = special.gamma
    return 2 * g((a + 1) / 2) * g((b + 1) / 2) * g((c + 1) / 2) / g((a + b + c + 3) / 2)


@pytest.mark.parametrize("order", [0, 1, 4, 7, 12])
def test_quadrature_exact_to_order(order):
    dirs, w = sh.quadrature(order)
    assert w.sum() == pytest.approx(4 * np.pi, rel=1e-14)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, rtol=1e-15)
    for a in range(order + 1):
        for b in range(order + 1 - a):
            c = order - a - b
            got = np.sum(w * dirs[:, 0] ** a * dirs[:, 1] ** b * dirs[:, 2] ** c)
            assert got == pytest.approx(monomial_integral(a, b, c), abs=EXACT_QUAD_TOL)


def test_quadrature_too_low_order_fails():
    """Guards the node counts: one order below is not exact for z^order."""
    dirs, w = sh.quadrature(7)
    got = np.sum(w * dirs[:, 2] ** 8)
    assert abs(got - monomial_integral(0, 0, 8)) > 1e-6


# --------------------------------------------------------------------------
# zonal lobes


def test_clamped_cosine_table():
    z = zonal_m.clamped_cosine_zonal(9)
    table = [math.sqrt(math.pi) / 2, math.sqrt(math.pi / 3), math.sqrt(5 * math.pi) / 8,
             0.0, -math.sqrt(math.pi) / 16]
    np.testing.assert_allclose(z[:5], table, rtol=1e-15, atol=0)
    assert z[3] == 0 and z[5] == 0 and z[7] == 0
    assert np.all(z[[0, 1, 2, 4, 6, 8]] != 0)


def test_clamped_cosine_vs_exact_hemisphere_quadrature():
    # 2π √((2l+1)/(4π)) ∫₀¹ x P_l(x) dx; the integrand is a polynomial of
    # degree l+1, so 32 Gauss–Legendre nodes on [0, 1] are exact for l ≤ 40.
    bands = 40
    x, w = np.polynomial.legendre.leggauss(32)
    x, w = 0.5 * (x + 1), 0.5 * w
    l = np.arange(bands)
    ref = np.array([2 * np.pi * math.sqrt((2 * li + 1) / (4 * np.pi))
                    * np.sum(w * x * special.eval_legendre(li, x)) for li in l])
    np.testing.assert_allclose(zonal_m.clamped_cosine_zonal(bands), ref, atol=EXACT_QUAD_TOL)
    # The full transfer of an unoccluded +Z-facing point (what the bake's
    # control variate is): the hemisphere product rule is exact for
    # max(0, z)·y_i, and every m ≠ 0 coefficient vanishes.
    n_t, n_p = 16, 16
    zt, wt = np.polynomial.legendre.leggauss(n_t)
    zt, wt = 0.5 * (zt + 1), 0.5 * wt
    phi = (np.arange(n_p) + 0.5) * 2 * np.pi / n_p
    r = np.sqrt(1 - zt ** 2)
    d = np.stack(np.broadcast_arrays(r[:, None] * np.cos(phi), r[:, None] * np.sin(phi),
                                     zt[:, None]), -1).reshape(-1, 3)
    wd = np.repeat(wt * 2 * np.pi / n_p, n_p)
    proj = sh.eval_basis(d, 5).T @ (wd * d[:, 2])
    want = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(5), np.array([[0, 0, 1.0]]))[0]
    np.testing.assert_allclose(proj, want, atol=EXACT_QUAD_TOL)


def quad_cosine_power(n, l):
    """∫₀¹ xⁿ P_l(x) dx by adaptive quadrature after x = exp(-u/(n+1)) (smooth at any n)."""
    def f(u):
        return np.exp(-u) * special.eval_legendre(l, np.exp(-u / (n + 1)))
    val, _ = integrate.quad(f, 0, np.inf, epsabs=1e-14, epsrel=1e-12, limit=200)
    return val / (n + 1)


@pytest.mark.parametrize("n", [0.0, 1.0, 2.5, 10.0, 1000.0, 1e6])
def test_cosine_power_integral_vs_numeric(n):
    bands = 21
    got = zonal_m.cosine_power_integral(n, bands)
    assert np.all(np.isfinite(got))
    for l in range(bands):
        ref = quad_cosine_power(n, l)
        # quad's accuracy: 1e-12 relative to I_0 = 1/(n+1), the integrand's scale.
        assert abs(got[l] - ref) < 1e-11 / (n + 1), (n, l, got[l], ref)


@pytest.mark.parametrize("n", [0.0, 1.0, 3.7, 10.0, 250.0, 1e4, 1e6])
def test_cosine_power_integral_vs_gamma_form(n):
    """The ratio recurrence equals the Gamma closed form (log-gamma with signs)."""
    l = np.arange(21)
    a, b = 1 + (n - l) / 2, (n + l + 3) / 2
    log_mag = (0.5 * math.log(math.pi) - (n + 1) * math.log(2) + special.gammaln(n + 1)
               - special.gammaln(a) - special.gammaln(b))
    sign = special.gammasgn(a)
    pole = (a <= 0) & (a == np.round(a))
    ref = np.where(pole, 0.0, sign * np.exp(log_mag))
    # Cancellation in log_mag: each gammaln is ~n ln n, so relative error of
    # ref ~ eps·n ln n (2e-9 at n = 1e6).
    rtol = max(1e-13, 4 * np.finfo(float).eps * n * math.log(n + 2))
    got = zonal_m.cosine_power_integral(n, 21)
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=1e-300)
    assert np.all(got[pole] == 0)


def test_cosine_power_zonal_normalization_and_limits():
    ns = np.array([0.0, 1.0, 10.0, 1000.0, 1e6])
    z = zonal_m.cosine_power_zonal(ns, 20)
    assert z.shape == (5, 20) and np.all(np.isfinite(z))
    # ∫ρ dω = √(4π) z_0 = (n+2)/(n+1).
    np.testing.assert_allclose(np.sqrt(4 * np.pi) * z[:, 0], (ns + 2) / (ns + 1), rtol=1e-15)
    # ∫ρ cosθ dω = 1, numerically: 2π ∫₀¹ (n+2)/(2π) x^(n+1) dx.
    for n in ns:
        assert (n + 2) * quad_cosine_power(n + 1, 0) == pytest.approx(1.0, rel=1e-11)
    # The same identity in SH (Parseval about the shared axis): Σ_l z_l^ρ z_l^cos.
    # Exact finite sums for n = 0 and n = 10 (one of each pair vanishes for
    # large l); for n = 1 the tail beyond 200 bands is ~1e-8.
    for n, tol in ((0.0, 1e-13), (10.0, 1e-13), (1.0, 1e-6)):
        s = np.sum(zonal_m.cosine_power_zonal(n, 200) * zonal_m.clamped_cosine_zonal(200))
        assert s == pytest.approx(1.0, abs=tol), n
    # n = 0 is the Lambertian 1/π hemisphere: z_0 = (1/π)·2π·y_00 = 1/√π, and
    # even l ≥ 2 vanish (∫₀¹ P_l = 0).
    z0 = zonal_m.cosine_power_zonal(0.0, 7)
    assert z0[0] == pytest.approx(1 / math.sqrt(math.pi), rel=1e-15)
    assert z0[2] == 0 and z0[4] == 0 and z0[6] == 0
    # n → ∞: a delta, z_l → √((2l+1)/(4π)) with relative (1 - l(l+1)/2)/n.
    l = np.arange(20)
    dev = z[-1] / np.sqrt((2 * l + 1) / (4 * np.pi)) - 1
    np.testing.assert_allclose(dev * 1e6, 1 - l * (l + 1) / 2, atol=0.05)
    with pytest.raises(ValueError):
        zonal_m.cosine_power_zonal(-1.0, 5)


def test_roughness_to_exponent():
    assert zonal_m.roughness_to_exponent(1.0) == 0.0
    assert zonal_m.roughness_to_exponent(0.5) == pytest.approx(30.0)  # α = 1/4, 2/α² - 2
    assert zonal_m.roughness_to_exponent(0.0) == zonal_m.EXPONENT_MAX
    assert zonal_m.roughness_to_exponent(-3.0) == zonal_m.EXPONENT_MAX
    assert zonal_m.roughness_to_exponent(7.0) == 0.0
    r = np.linspace(0, 1, 101)
    n = zonal_m.roughness_to_exponent(r)
    assert n.shape == r.shape and np.all(np.diff(n) <= 0)
    assert np.all((n >= zonal_m.EXPONENT_MIN) & (n <= zonal_m.EXPONENT_MAX))
    assert np.all(np.isfinite(zonal_m.cosine_power_zonal(n, 5)))


def test_rotate_zonal_equals_projection_of_rotated_function():
    rng = np.random.default_rng(8)
    bands = 5

    def g(t):  # a band-limited zonal profile (degree 4)
        return 0.3 + t - 0.7 * t ** 3 + 0.25 * t ** 4

    zonal = sh.project_function(lambda d: g(d[:, 2]), bands)
    m0 = [sh.index(l, 0) for l in range(bands)]
    assert np.abs(np.delete(zonal, m0)).max() < EXACT_QUAD_TOL  # zonal about +Z
    z = zonal[m0]
    axes = random_dirs(rng, 4)
    rot = zonal_m.rotate_zonal(z, axes)
    for a, row in zip(axes, rot):
        ref = sh.project_function(lambda d: g(d @ a), bands)
        np.testing.assert_allclose(row, ref, atol=EXACT_QUAD_TOL)
    # Per-direction zonal coefficients.
    zs = np.stack([z, 2 * z, -z, 0 * z])
    np.testing.assert_allclose(zonal_m.rotate_zonal(zs, axes), rot * np.array([1, 2, -1, 0])[:, None],
                               atol=1e-15)
    assert zonal_m.rotate_zonal(z, axes, np.float32).dtype == np.float32


def test_window_shapes():
    b = 5
    np.testing.assert_array_equal(zonal_m.window(b, "none"), np.ones(b))
    for kind in ("hann", "lanczos"):
        s = zonal_m.window(b, kind)
        assert s.shape == (b,) and s[0] == 1.0
        assert np.all(np.diff(s) < 0) and np.all(s > 0)
    l = np.arange(b)
    np.testing.assert_allclose(zonal_m.window(b, "hann"), 0.5 * (1 + np.cos(np.pi * l / b)), rtol=1e-15)
    np.testing.assert_allclose(zonal_m.window(b, "lanczos")[1:],
                               np.sin(np.pi * l[1:] / b) / (np.pi * l[1:] / b), rtol=1e-15)
    s = zonal_m.window(b, "hann", width=3)
    assert s[3] == 0 and s[4] == 0 and s[2] > 0
    with pytest.raises(ValueError):
        zonal_m.window(b, "gauss")


def test_windows_reduce_negative_lobes():
    """A sharp lobe (n = 100) at 5 bands rings negative; Hann and Lanczos shrink it."""
    t = np.linspace(-1, 1, 4001)
    z = zonal_m.cosine_power_zonal(100.0, 5)

    def profile(sigma):
        return sum(z[l] * sigma[l] * math.sqrt((2 * l + 1) / (4 * np.pi)) * special.eval_legendre(l, t)
                   for l in range(5))

    neg = {k: -profile(zonal_m.window(5, k)).min() for k in ("none", "hann", "lanczos")}
    assert neg["none"] > 0.2  # measured 0.27
    assert neg["hann"] < 0.2 * neg["none"]  # measured 0.028
    assert neg["lanczos"] < 0.3 * neg["none"]  # measured 0.052


# --------------------------------------------------------------------------
# latlong


def test_latlong_orientation():
    np.testing.assert_allclose(latlong.latlong_directions(1, 1)[0, 0], [0, 0, 1], atol=1e-15)  # u=½ → +Z
    d = latlong.latlong_directions(1, 2)[0]  # u = ¼, ¾
    np.testing.assert_allclose(d, [[1, 0, 0], [-1, 0, 0]], atol=1e-15)
    h = 64
    top = latlong.latlong_directions(h, 8)[0]
    np.testing.assert_allclose(top[:, 1], math.cos(math.pi / (2 * h)), rtol=1e-15)  # row 0 → +Y
    np.testing.assert_allclose(np.linalg.norm(latlong.latlong_directions(7, 9), axis=-1), 1.0, rtol=1e-15)


def test_latlong_solid_angles():
    h, w = 17, 40
    om = latlong.latlong_solid_angles(h, w)
    assert om.sum() * w == pytest.approx(4 * np.pi, rel=1e-14)
    np.testing.assert_allclose(om, om[::-1], rtol=1e-13)
    r = 5
    ref = 2 * np.pi / w * integrate.quad(np.sin, np.pi * r / h, np.pi * (r + 1) / h)[0]
    assert om[r] == pytest.approx(ref, rel=1e-13)


def latlong_error_bound(h, w, grad_bound):
    """|Σ Ω f(d_t) - ∫ f| ≤ 4π · max|∇f| · (max texel-centre-to-point distance ≤ π/(2H) + π/W)."""
    return 4 * np.pi * grad_bound * (np.pi / (2 * h) + np.pi / w)


def test_project_latlong_constant():
    h, w, bands = 32, 64, 5
    img = np.full((h, w, 3), [1.0, 2.0, 0.5])
    c = latlong.project_latlong(img, np.eye(3), bands)
    np.testing.assert_allclose(c[0], math.sqrt(4 * np.pi) * np.array([1.0, 2.0, 0.5]), rtol=1e-13)
    # Max |∇y_lm| ≤ √(l(l+1)(2l+1)/(4π)) (Unsöld's theorem for the gradient) < 3.8
    # for l ≤ 4, times the largest channel value 2.
    bound = latlong_error_bound(h, w, 3.8) * 2.0
    assert np.abs(c[1:]).max() < bound
    # The midpoint-in-θ rule is second order: doubling the resolution divides by ~4.
    e1 = np.abs(c[1:, 0]).max()
    e2 = np.abs(latlong.project_latlong(np.ones((2 * h, 2 * w)), np.eye(3), bands)[1:]).max()
    assert 3.5 < e1 / e2 < 4.5
    assert latlong.project_latlong(np.ones((h, w)), np.eye(3), bands).shape == (25,)


def test_project_latlong_band_limited_and_rotated():
    rng = np.random.default_rng(9)
    rot = random_rotation(rng)
    c = rng.normal(size=16)  # a random 4-band function of the world direction
    errs = {}
    for h in (24, 48):
        dirs = latlong.latlong_directions(h, 2 * h).reshape(-1, 3)
        img = sh.eval_sh(c, dirs @ rot.T).reshape(h, 2 * h)
        errs[h] = latlong.project_latlong(img, rot, 4) - c
        # First-order bound on |∇(f y_i)| ≤ |f||∇y_i| + |∇f||y_i|, with
        # |f| ≤ Σ|c_i||y_i| and |∇f| ≤ Σ|c_i||∇y_i| (l ≤ 3: |y| ≤ √(7/(4π)) < 0.8 and, by Unsöld's
        # theorem for gradients, |∇y| ≤ √(l(l+1)(2l+1)/(4π)) < 2.6).
        grad = 2 * np.abs(c).sum() * 0.8 * 2.6
        assert np.abs(errs[h]).max() < latlong_error_bound(h, 2 * h, grad)
    # Second order: halving the texel size divides the error by ~4, and
    # Richardson extrapolation leaves the O(h⁴) remainder (measured 1e-5).
    ratio = np.abs(errs[24]).max() / np.abs(errs[48]).max()
    assert 3.5 < ratio < 4.5
    assert np.abs((4 * errs[48] - errs[24]) / 3).max() < RICHARDSON_TOL
    h, w = 48, 96
    dirs = latlong.latlong_directions(h, w).reshape(-1, 3)
    # A Z-up stage: rotateX(90°) maps light +Y to world +Z, so a light-frame
    # image bright toward +Y is world y_{1,0}.
    rx = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    img_y = (C1 * dirs[:, 1]).reshape(h, w)  # c·y in the light frame
    cz = latlong.project_latlong(img_y, rx, 2)
    assert cz[sh.index(1, 0)] == pytest.approx(1.0, abs=5e-3)
    assert abs(cz[sh.index(1, -1)]) < 1e-12 and abs(cz[sh.index(1, 1)]) < 1e-12
    with pytest.raises(ValueError):
        latlong.project_latlong(np.full((4, 8), np.nan), np.eye(3), 2)


# --------------------------------------------------------------------------
# tripling


def test_tripling_count_order_and_cache():
    t = triple.tripling(5)
    assert t.nnz == 1158 and t.bands == 5
    assert t.i.dtype == np.int32 and t.value.dtype == np.float64
    key = (t.i.astype(np.int64) * 25 + t.j) * 25 + t.k
    assert np.all(np.diff(key) > 0)  # lexicographic (i, j, k), no duplicates
    assert triple.tripling(5) is t
    assert not t.value.flags.writeable
    assert triple.tripling(1).nnz == 1 and triple.tripling(1).value[0] == pytest.approx(1 / math.sqrt(4 * np.pi))


def test_tripling_symmetry_and_identity():
    d = triple.tripling_dense(4)
    for perm in ((0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        np.testing.assert_array_equal(d, d.transpose(perm))
    np.testing.assert_allclose(d[0], np.eye(16) / math.sqrt(4 * np.pi), atol=1e-15)


def test_tripling_vs_higher_order_quadrature():
    bands = 4
    dirs, w = sh.quadrature(3 * (bands - 1) + 6)
    y = sh.eval_basis(dirs, bands)
    ref = np.einsum("n,ni,nj,nk->ijk", w, y, y, y)
    np.testing.assert_allclose(triple.tripling_dense(bands), ref, atol=EXACT_QUAD_TOL)


def test_tripling_vs_sympy_real_gaunt():
    from sympy.physics.wigner import real_gaunt

    rng = np.random.default_rng(10)
    t = triple.tripling(5)
    dense = triple.tripling_dense(5)
    picks = [tuple(int(v) for v in (t.i[e], t.j[e], t.k[e]))
             for e in rng.choice(t.nnz, 30, replace=False)]
    zeros = np.argwhere(dense == 0)
    picks += [tuple(int(v) for v in z) for z in zeros[rng.choice(len(zeros), 10, replace=False)]]
    for i, j, k in picks:
        (l1, m1), (l2, m2), (l3, m3) = sh.lm(i), sh.lm(j), sh.lm(k)
        # real_gaunt's harmonics are (-1)^μ y_lμ (its U matrix); every
        # non-zero entry has an even m1 + m2 + m3 (checked below), so the
        # values agree with ours directly.
        ref = float(real_gaunt(l1, l2, l3, m1, m2, m3))
        assert dense[i, j, k] == pytest.approx(ref, abs=GAUNT_TOL), (i, j, k)
    m_of = np.array([sh.lm(i)[1] for i in range(25)])
    assert np.all((m_of[t.i] + m_of[t.j] + m_of[t.k]) % 2 == 0)


def test_tpfl_matrix_and_triple_product():
    rng = np.random.default_rng(11)
    b, k = 5, 25
    dense = triple.tripling_dense(b)
    L = rng.normal(size=(k, 3))
    M = triple.tpfl_matrix(L, b)
    assert M.shape == (3, k, k)
    np.testing.assert_allclose(M, np.einsum("ijk,ic->cjk", dense, L), atol=1e-14)
    np.testing.assert_allclose(M, M.transpose(0, 2, 1), atol=1e-15)
    np.testing.assert_allclose(triple.tpfl_matrix(L[:, 0]), M[0], atol=0)
    T = rng.normal(size=(7, k))
    rho = rng.normal(size=(7, k))
    tp = triple.triple_product(L, T, rho)
    assert tp.shape == (7, 3)
    np.testing.assert_allclose(tp, np.einsum("ijk,ic,nj,nk->nc", dense, L, T, rho), rtol=1e-12,
                               atol=1e-13)
    np.testing.assert_allclose(tp, np.einsum("nj,cjk,nk->nc", T, M, rho), rtol=1e-12, atol=1e-13)
    # Constant light of radiance 1 (L = √(4π) δ_i0): the triple product is T·ρ.
    L1 = np.zeros(k)
    L1[0] = math.sqrt(4 * np.pi)
    np.testing.assert_allclose(triple.triple_product(L1, T, rho), np.sum(T * rho, 1), rtol=1e-13)
    assert np.ndim(triple.triple_product(L1, T[0], rho[0])) == 0
    with pytest.raises(ValueError):
        triple.tpfl_matrix(L, 4)


# --------------------------------------------------------------------------
# rotation


def test_rotation_matrix():
    rng = np.random.default_rng(12)
    b = 6
    R1, R2 = random_rotation(rng), random_rotation(rng)
    D1 = sh.rotation_matrix(R1, b)
    c = rng.normal(size=b * b)
    w = random_dirs(rng, 100)
    # coeffs(f ∘ R⁻¹): evaluating D c at ω equals c at Rᵀ ω.
    np.testing.assert_allclose(sh.eval_sh(D1 @ c, w), sh.eval_sh(c, w @ R1), atol=1e-12)
    np.testing.assert_allclose(D1.T @ D1, np.eye(b * b), atol=1e-12)
    np.testing.assert_allclose(sh.rotation_matrix(R1 @ R2, b), D1 @ sh.rotation_matrix(R2, b),
                               atol=1e-12)
    # A lobe about +Z goes to the same lobe about R ẑ.
    zonal = zonal_m.cosine_power_zonal(8.0, b)
    ez = np.array([[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(D1 @ zonal_m.rotate_zonal(zonal, ez)[0],
                               zonal_m.rotate_zonal(zonal, (R1 @ ez.T).T)[0], atol=1e-12)
    # The reflection z → -z: y_lm(x, y, -z) = (-1)^(l+m) y_lm(x, y, z).
    F = np.diag([1.0, 1.0, -1.0])
    parity = np.array([(-1) ** (l + m) for l in range(b) for m in range(-l, l + 1)])
    np.testing.assert_allclose(sh.rotation_matrix(F, b), np.diag(parity), atol=1e-12)
    with pytest.raises(ValueError):
        sh.rotation_matrix(2 * np.eye(3), b)
