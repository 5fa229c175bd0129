"""Tests of prtusd.reference.environment and prtusd.reference against closed forms and statistics.

- The environment: lookups at texel centres, a pdf that integrates to 1, a
  sampler consistent with it (a chi-square over texels, E[L/pdf] = ∫L dω)
  with a 10⁶ dynamic range.
- The reference on stages whose answer is known in closed form, seen by an
  orthographic camera looking straight down (v = n, so Schlick's F is
  exactly F0): furnaces, a dome linear in ω_y, an occluder whose form factor
  is Lambert's polygon formula, one bounce off a roof by quadrature. Monte
  Carlo means are compared within :data:`MC_SIGMAS` standard errors that the
  renderer estimates from its own samples.
- Convergence at 1/√N, determinism, agreement of the camera with the
  rasterizer, the command line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats

from prtusd import reference
from prtusd.reference import environment as envmap
from prtusd.shmath import ggx, latlong
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.usd.light import DomeLight
from prtusd.usd.stage import read_scene

# A normal deviate beyond 5σ has p = 6e-7; every test is seeded.
MC_SIGMAS = 5.0
# Chi-square tests reject below this p-value.
CHI2_ALPHA = 1e-3
# float64 rounding of sums of at most a few thousand O(1) terms.
F64_TOL = 1e-12


def rotation(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    t = math.radians(deg)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


# --------------------------------------------------------------------------
# environment


def sky(h=8, w=16, seed=0, sun=None):
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.05, 1.0, size=(h, w, 3))
    if sun is not None:
        img[2, 5] = sun
    return img.astype(np.float32)


def test_env_radiance_at_texel_centres_and_scene_agreement():
    img = sky()
    R = rotation([1, 2, 0.5], 40)
    dome = DomeLight(path="/D", image=img, scale=np.array([2.0, 1.0, 0.5]), to_world=R)
    env = envmap.Environment(dome)
    d = latlong.latlong_directions(8, 16).reshape(-1, 3) @ R.T
    expected = img.reshape(-1, 3) * dome.scale
    np.testing.assert_allclose(env.radiance(d), expected, rtol=1e-7)
    np.testing.assert_allclose(env.radiance(d), dome.radiance(d), rtol=1e-7)
    np.testing.assert_allclose(env.background(d), expected, rtol=1e-6)   # bilinear at a centre: the texel
    np.testing.assert_allclose(env.integral(), np.einsum("hwc,h->c", expected.reshape(8, 16, 3),
                                                         latlong.latlong_solid_angles(8, 16)), rtol=F64_TOL)


def test_env_background_is_bilinear_and_wraps():
    img = sky()
    dome = DomeLight(path="/D", image=img, scale=np.ones(3))
    env = envmap.Environment(dome)
    # Halfway (in u) between the centres of columns 15 and 0 of row 3: the seam.
    theta = math.pi * 3.5 / 8
    u = 0.0
    d = np.array([[math.sin(theta) * math.sin(2 * math.pi * u), math.cos(theta),
                   -math.sin(theta) * math.cos(2 * math.pi * u)]])
    np.testing.assert_allclose(env.background(d)[0], 0.5 * (img[3, 15] + img[3, 0]), rtol=1e-6)
    # The top row clamps (GL CLAMP_TO_EDGE): straight up is u = ½, between columns 7 and 8 of row 0.
    top = np.array([[0.0, 1.0, 0.0]])
    np.testing.assert_allclose(env.background(top)[0], 0.5 * (img[0, 7] + img[0, 8]), rtol=1e-6)


def test_env_pdf_integrates_to_one_and_matches_the_sampler():
    img = sky(sun=[1e6, 9e5, 8e5])
    R = rotation([0.2, 1, -0.4], 75)
    env = envmap.Environment(DomeLight(path="/D", image=img, scale=np.array([1.0, 2.0, 3.0]), to_world=R))
    centres = latlong.latlong_directions(8, 16).reshape(-1, 3) @ R.T
    omega = np.repeat(latlong.latlong_solid_angles(8, 16), 16)
    np.testing.assert_allclose(np.sum(env.pdf(centres) * omega), 1.0, rtol=F64_TOL)
    rng = np.random.default_rng(1)
    d, pdf, L = env.sample(rng.random((50_000, 3)))
    assert np.isfinite(d).all() and np.isfinite(pdf).all() and np.isfinite(L).all()
    assert (pdf > 0).all()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    # A sample lies inside its texel; rounding may move one on a texel edge to the
    # neighbour (a set of measure zero): allow 1 in 10⁴.
    same = np.isclose(env.pdf(d), pdf, rtol=1e-12) & np.all(np.isclose(env.radiance(d), L, rtol=1e-12), axis=1)
    assert same.mean() > 1 - 1e-4


def test_env_sampler_chi_square_over_texels():
    img = sky(seed=3)
    env = envmap.Environment(DomeLight(path="/D", image=img, scale=np.ones(3)))
    n = 100_000
    rng = np.random.default_rng(2)
    d, _pdf, _L = env.sample(rng.random((n, 3)))
    row, col = latlong.latlong_texel(env.to_light(d), 8, 16)
    counts = np.bincount(row * 16 + col, minlength=128)
    lum = np.abs(img.astype(np.float64)) @ np.array([0.2126, 0.7152, 0.0722])
    prob = (lum * latlong.latlong_solid_angles(8, 16)[:, None]).ravel()
    prob /= prob.sum()
    keep = prob * n > 5
    chi2 = np.sum((counts[keep] - n * prob[keep]) ** 2 / (n * prob[keep]))
    assert stats.chi2.sf(chi2, keep.sum() - 1) > CHI2_ALPHA


@pytest.mark.parametrize("sun", [None, [1e6, 1e6, 1e6]])
def test_env_importance_sampling_is_unbiased(sun):
    """E[L/pdf] = ∫L dω per channel, within MC_SIGMAS standard errors of the sample mean.

    With a sun of 10⁶ (one texel holding ~99.99 % of the power) nothing is
    NaN/Inf and the estimate still converges (L/pdf is bounded by
    Σ lum Ω · max(L/lum): the sampler is proportional to the luminance).
    """
    img = sky(seed=4, sun=sun)
    env = envmap.Environment(DomeLight(path="/D", image=img, scale=np.array([0.5, 1.0, 2.0]),
                                       to_world=rotation([1, 0, 1], 30)))
    n = 200_000
    d, pdf, L = env.sample(np.random.default_rng(9).random((n, 3)))
    est = L / pdf[:, None]
    assert np.isfinite(est).all()
    exact = env.integral()
    se = est.std(0) / math.sqrt(n)
    assert (se > 0).all()
    assert np.all(np.abs(est.mean(0) - exact) < MC_SIGMAS * se + 1e-12 * exact), (est.mean(0), exact, se)


def test_env_constant_dome_is_uniform():
    env = envmap.Environment(DomeLight(path=None, image=None, scale=np.array([1.0, 2.0, 3.0])))
    d, pdf, L = env.sample(np.random.default_rng(0).random((1000, 3)))
    np.testing.assert_allclose(pdf, 1 / (4 * math.pi))
    np.testing.assert_allclose(L, np.broadcast_to([1.0, 2.0, 3.0], (1000, 3)))
    np.testing.assert_allclose(env.integral(), 4 * math.pi * np.array([1.0, 2.0, 3.0]))
    # An image with no light at all falls back to the uniform sampler too.
    dark = envmap.Environment(DomeLight(path="/D", image=np.zeros((4, 8, 3), np.float32), scale=np.ones(3)))
    assert dark.uniform and np.all(dark.sample(np.full((3, 3), 0.5))[2] == 0)


# --------------------------------------------------------------------------
# stages with closed forms


def square(half, height, facing_up=True, center=(0.0, 0.0)):
    cx, cz = center
    pts = np.array([[cx - half, height, cz + half], [cx + half, height, cz + half],
                    [cx + half, height, cz - half], [cx - half, height, cz - half]], float)
    idx = [0, 1, 2, 0, 2, 3] if facing_up else [0, 2, 1, 0, 3, 2]
    return meshes.MeshData(pts, np.array([3, 3]), np.array(idx))


def flat_stage(path, *, floor_half=10.0, floor=None, roof=None, dome_image=None, radiance=(1.0, 1.0, 1.0),
               cam_height=0.5, window=2.0):
    """A floor facing +Y at y = 0 seen straight down by an orthographic camera.

    ``floor``/``roof`` are material keyword dicts (roof: plus ``half``, ``height``,
    facing down); ``window`` is the camera's view width in scene units.
    """
    b = stagegen.StageBuilder(path)
    floor = dict(floor or {"diffuse_color": (0.7, 0.7, 0.7), "specular_color": (0.0, 0.0, 0.0)})
    b.mesh("Floor", square(floor_half, 0.0), material=b.material("FloorMat", **floor))
    if roof is not None:
        roof = dict(roof)
        half, height = roof.pop("half"), roof.pop("height")
        b.mesh("Roof", square(half, height, facing_up=False), material=b.material("RoofMat", **roof))
    if dome_image is not None:
        tex = meshes.write_latlong_exr(path.parent / (path.stem + "_env.exr"), dome_image, half=False)
        b.dome(texture=tex)
    else:
        b.dome(color=radiance)
    from pxr import Gf, UsdGeom

    cam = b.camera(eye=(0.0, cam_height, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0),
                   clipping_range=(0.01, 100.0))
    c = UsdGeom.Camera(b.stage.GetPrimAtPath(cam))
    c.GetProjectionAttr().Set(UsdGeom.Tokens.orthographic)
    c.GetHorizontalApertureAttr().Set(float(window * 10.0))   # tenths of a scene unit
    c.GetVerticalApertureAttr().Set(float(window * 10.0))
    c.GetClippingRangeAttr().Set(Gf.Vec2f(0.01, 100.0))
    return b.save()


def render(path, size=16, spp=64, **kw):
    settings = reference.ReferenceSettings(width=size, height=size, spp=spp, jobs=2, **kw)
    return reference.render(path, settings)


def mean_and_se(img):
    """Image mean per channel and its standard error from the per-pixel errors."""
    m = img.color.reshape(-1, 3).astype(np.float64)
    se = img.stderr.reshape(-1, 3).astype(np.float64)
    return m.mean(0), np.sqrt(np.sum(se ** 2, axis=0)) / m.shape[0]


def test_white_furnace_lambertian(stage_dir):
    """Constant dome L, albedo 1, F = 0 (F0 = 0 at v = n), nothing occluding: Lo = L."""
    L = np.array([1.0, 0.5, 0.25])
    path = flat_stage(stage_dir / "furnace.usda", radiance=L,
                      floor={"diffuse_color": (1.0, 1.0, 1.0), "specular_color": (0.0, 0.0, 0.0)})
    img = render(path)
    assert img.alpha.min() == 1.0
    mean, se = mean_and_se(img)
    assert (se > 0).all()  # MIS of two strategies: not a zero-variance estimator
    assert np.all(np.abs(mean - L) < MC_SIGMAS * se), (mean, L, se)


def test_white_furnace_glossy(stage_dir):
    """Metallic 1, albedo 1 (F = 1, no diffuse), roughness 0.4, view along n, the Phong lobe: Lo = L·∫ρ cos = L."""
    L = np.array([2.0, 1.0, 0.5])
    path = flat_stage(stage_dir / "metal.usda", radiance=L,
                      floor={"diffuse_color": (1.0, 1.0, 1.0), "metallic": 1.0, "roughness": 0.4})
    img = render(path, lobe="phong")
    mean, se = mean_and_se(img)
    assert np.all(np.abs(mean - L) < MC_SIGMAS * se), (mean, L, se)


@pytest.mark.parametrize("roughness", [0.4, 1.0])
def test_furnace_ggx_metal_is_its_directional_albedo(stage_dir, roughness):
    """GGX (the default lobe), metallic 1, albedo 1, v = n: Lo = L·E(1), single scattering loses energy.

    E by quadrature (:func:`prtusd.shmath.ggx.directional_albedo`); at roughness 1,
    D = 1/π and E(1) = 1 − ln 2 in closed form.
    """
    L = np.array([2.0, 1.0, 0.5])
    path = flat_stage(stage_dir / "ggx.usda", radiance=L,
                      floor={"diffuse_color": (1.0, 1.0, 1.0), "metallic": 1.0, "roughness": roughness})
    e = ggx.directional_albedo(1.0, float(ggx.alpha_of(roughness)), n_s=256, n_phi=512)
    if roughness == 1.0:
        assert abs(e - (1 - math.log(2))) < 1e-4
    img = render(path)
    mean, se = mean_and_se(img)
    assert np.all(np.abs(mean - L * e) < MC_SIGMAS * se), (mean, L * e, se)
    assert np.all(L * e < L - 10 * se)        # the energy loss is measured, not lost in the noise


def test_furnace_ggx_dielectric_mixture(stage_dir):
    """specularColor 0.3, albedo 0.5, roughness 0.7, v = n: Lo = L·[(1 − F0)·a + E(F0)] (F(n·v) = F0)."""
    a, f0 = np.array([0.5, 0.4, 0.2]), 0.3
    path = flat_stage(stage_dir / "plastic.usda", radiance=(1.0, 1.0, 1.0),
                      floor={"diffuse_color": tuple(a), "roughness": 0.7,
                             "specular_color": (f0, f0, f0)})
    exact = (1 - f0) * a + ggx.directional_albedo(1.0, float(ggx.alpha_of(0.7)), f0, n_s=256, n_phi=512)
    img = render(path, spp=128)
    mean, se = mean_and_se(img)
    assert np.all(np.abs(mean - exact) < MC_SIGMAS * se), (mean, exact, se)


def test_diffuse_model_is_lambertian(stage_dir):
    """model="diffuse": a metal, seen at an angle, shades as albedo·L under a constant dome (no F)."""
    path = flat_stage(stage_dir / "diffuse.usda", radiance=(1.0, 1.0, 1.0),
                      floor={"diffuse_color": (0.5, 0.25, 1.0), "metallic": 1.0, "roughness": 0.2})
    img = render(path, model="diffuse")
    mean, se = mean_and_se(img)
    assert np.all(np.abs(mean - [0.5, 0.25, 1.0]) < MC_SIGMAS * se), (mean, se)


def linear_dome(h=16, w=32, a=(1.0, 0.8, 0.6), b=(0.5, -0.3, 0.9)):
    """Texels a + b·ȳ with ȳ the solid-angle mean of ω_y over the texel's row."""
    t = math.pi * np.arange(h + 1) / h
    ybar = 0.5 * (np.sin(t[1:]) ** 2 - np.sin(t[:-1]) ** 2) / (np.cos(t[:-1]) - np.cos(t[1:]))
    img = np.asarray(a)[None, None, :] + np.asarray(b)[None, None, :] * ybar[:, None, None]
    return np.broadcast_to(img, (h, w, 3)).astype(np.float32)


def linear_dome_exact(image, albedo):
    """Lo of a +Y Lambertian under the piecewise-constant dome (rows above the horizon).

    ∫_row max(0, cos θ) dω = π (sin²θ₁ − sin²θ₀), so Lo = albedo·Σ_r L_r (sin²θ₁ − sin²θ₀).
    """
    h = image.shape[0]
    t = math.pi * np.arange(h + 1) / h
    upper = t[1:] <= math.pi / 2 + 1e-12
    rows = image[:, 0, :].astype(np.float64)
    weight = (np.sin(t[1:]) ** 2 - np.sin(t[:-1]) ** 2)[upper]
    return albedo * np.sum(rows[upper] * weight[:, None], axis=0)


def test_linear_dome_closed_form(stage_dir):
    """Dome L = a + b·ω_y: Lo = albedo·(a + 2b/3) in the continuum; exactly the row sum discretized."""
    image = linear_dome()
    albedo = 0.7
    path = flat_stage(stage_dir / "linear.usda", dome_image=image)
    exact = linear_dome_exact(read_scene(path).dome.image, albedo)
    # The discretization is O(1/H²) from the continuous closed form (here ≈ 0.3 %).
    continuous = albedo * (np.array([1.0, 0.8, 0.6]) + 2 * np.array([0.5, -0.3, 0.9]) / 3)
    np.testing.assert_allclose(exact, continuous, rtol=0.01)
    img = render(path, size=16, spp=64)
    mean, se = mean_and_se(img)
    assert np.all(np.abs(mean - exact) < MC_SIGMAS * se), (mean, exact, se)
    balance = render(path, size=16, spp=64, heuristic="balance")
    mean_b, se_b = mean_and_se(balance)
    assert np.all(np.abs(mean_b - exact) < MC_SIGMAS * se_b)


def test_mirror_under_a_bright_sun_is_finite_and_reflects_the_zenith(stage_dir):
    """Roughness 0 (the e = 1e6 mirror limit), metallic 1, view along n = +Y, a 10⁶ sun off-axis.

    The lobe (width ~1 mrad) lies inside the top latlong row, which is
    constant: Lo = albedo·L_top·∫ρ cos = albedo·L_top, and the sun adds
    nothing (the lobe is 0 there to float64 underflow). The Phong lobe: GGX's
    tail reaches the 10⁶ texel (:func:`test_mirror_ggx_reflects_the_zenith`).
    """
    image = linear_dome(16, 32).copy()
    image[5, 7] = 1e6
    albedo = np.array([0.9, 0.7, 0.4])
    path = flat_stage(stage_dir / "mirror.usda", dome_image=image,
                      floor={"diffuse_color": tuple(albedo), "metallic": 1.0, "roughness": 0.0})
    img = render(path, size=8, spp=16, lobe="phong")
    assert np.isfinite(img.color).all() and np.isfinite(img.stderr).all()
    top = read_scene(path).dome.image[0, 0].astype(np.float64)
    mean, se = mean_and_se(img)
    # The estimator is nearly deterministic here (f·cos/pdf ≈ F): the float32
    # image (2⁻²⁴ ≈ 6e-8 relative rounding per pixel) bounds the agreement too.
    assert np.all(np.abs(mean - albedo * top) < MC_SIGMAS * se + 4 * 2.0 ** -24 * albedo * top), \
        (mean, albedo * top, se)


def test_mirror_ggx_reflects_the_zenith(stage_dir):
    """Roughness 0 (α = ALPHA_MIN), metallic 1, v = n, a linear dome: Lo = L_top·E(1, F0 = albedo).

    The lobe is ~2α = 2 mrad wide; the GGX tail beyond the top latlong row
    (5.6° off n for h) holds α²/(α² + tan²5.6°) ≈ 1e-4 of the energy, the
    tolerance.
    """
    image = linear_dome(16, 32)
    albedo = np.array([0.9, 0.7, 0.4])
    path = flat_stage(stage_dir / "mirror_ggx.usda", dome_image=image,
                      floor={"diffuse_color": tuple(albedo), "metallic": 1.0, "roughness": 0.0})
    img = render(path, size=8, spp=16)
    top = read_scene(path).dome.image[0, 0].astype(np.float64)
    e = np.array([ggx.directional_albedo(1.0, ggx.ALPHA_MIN, f0) for f0 in albedo])
    assert np.all(e > 0.999 * albedo)
    mean, se = mean_and_se(img)
    assert np.all(np.abs(mean - e * top) < MC_SIGMAS * se + 3e-4 * e * top), (mean, e * top, se)


def test_converges_at_one_over_sqrt_n(stage_dir):
    """RMSE against the closed form at N and 4N spp: ratio 2 for an unbiased 1/√N estimator.

    Pixels are independent estimates (the integrand does not depend on the
    pixel position, so the stratified pixel jitter does not help). With M
    pixels the RMSE is known to a relative √(1/(2M)), the ratio of two to
    √2·√(1/(2M))·2 = 2/√M in absolute terms: 0.0625 for M = 1024;
    MC_SIGMAS of it is the tolerance.
    """
    image = linear_dome()
    path = flat_stage(stage_dir / "conv.usda", dome_image=image)
    exact = linear_dome_exact(read_scene(path).dome.image, 0.7)
    size, n = 32, 8
    rmse = []
    for spp in (n, 4 * n):
        img = render(path, size=size, spp=spp)
        rmse.append(math.sqrt(np.mean((img.color.astype(np.float64) - exact) ** 2)))
    ratio = rmse[0] / rmse[1]
    tol = MC_SIGMAS * 2 / size
    assert abs(ratio - 2.0) < tol, (rmse, ratio, tol)
    assert rmse[1] > 0


def polygon_form_factor(points, normal, verts):
    """Lambert's formula: point-to-polygon form factor (1/2π)|Σ βᵢ n·γᵢ| (unoccluded polygon).

    points : (N, 3); normal : (3,); verts : (K, 3) polygon corners in order.
    """
    u = verts[None, :, :] - points[:, None, :]
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    un = np.roll(u, -1, axis=1)
    cr = np.cross(u, un)
    sin = np.linalg.norm(cr, axis=2)
    beta = np.arctan2(sin, np.sum(u * un, axis=2))
    return np.abs(np.sum(beta * (cr @ normal) / sin, axis=1)) / (2 * math.pi)


ROOF = {"half": 0.6, "height": 1.0, "diffuse_color": (0.8, 0.6, 0.4), "roughness": 1.0,
        "specular_color": (0.5, 0.5, 0.5)}
FLOOR_ALBEDO = 0.7
PATCH = 0.05


def roof_corners(half, height):
    return np.array([[-half, height, half], [half, height, half], [half, height, -half], [-half, height, -half]])


def test_occluder_form_factor(stage_dir):
    """A square roof over the floor point: Lo = albedo·L·(1 − FF), FF by Lambert's formula."""
    L = np.array([1.0, 1.0, 1.0])
    path = flat_stage(stage_dir / "roof.usda", roof=ROOF, window=0.002)
    ff = polygon_form_factor(np.zeros((1, 3)), np.array([0.0, 1.0, 0.0]), roof_corners(0.6, 1.0))[0]
    assert 0.2 < ff < 0.4
    img = render(path)
    mean, se = mean_and_se(img)
    exact = FLOOR_ALBEDO * L * (1 - ff)
    assert np.all(np.abs(mean - exact) < MC_SIGMAS * se), (mean, exact, se)


def one_bounce_exact(n_quad=48):
    """Radiance from the roof's underside to the floor point p = 0 through one bounce.

    Roof point q = (x, h, z), n_q = −Y, v_q toward p: c = h/d, F = F0 + (1−F0)(1−c)⁵.
    q sees the constant dome (L = 1) below it except the floor patch; the
    roof's lobe (roughness 1: ρ = 1/π on r's hemisphere) integrates the
    cosine over H(n) ∩ H(r) to G = (1 + c)/2 (a half disk plus a half
    ellipse of semi-axis cos β = c, projected), and the patch, inside
    H(r) because 2·half² < h², takes its form factor FF_patch from both
    terms: L_q = (1−F)·a·(1 − FF_patch) + F·(G − FF_patch). Then
    bounce = (albedo_p/π) ∫_roof (h²/d⁴) L_q dA (cos at p and at q both h/d).
    """
    half, h = ROOF["half"], ROOF["height"]
    a = np.asarray(ROOF["diffuse_color"])
    f0 = ROOF["specular_color"][0]
    x, w = np.polynomial.legendre.leggauss(n_quad)
    x, w = half * x, half * w
    X, Z = np.meshgrid(x, x, indexing="ij")
    W = np.outer(w, w).ravel()
    q = np.stack([X.ravel(), np.full(X.size, h), Z.ravel()], axis=1)
    d = np.linalg.norm(q, axis=1)
    c = h / d
    F = f0 + (1 - f0) * (1 - c) ** 5
    patch = np.array([[-PATCH, 0, PATCH], [PATCH, 0, PATCH], [PATCH, 0, -PATCH], [-PATCH, 0, -PATCH]])
    ffp = polygon_form_factor(q, np.array([0.0, -1.0, 0.0]), patch)
    Lq = (1 - F)[:, None] * a[None, :] * (1 - ffp)[:, None] + (F * ((1 + c) / 2 - ffp))[:, None]
    return FLOOR_ALBEDO / math.pi * np.sum((W * h * h / d ** 4)[:, None] * Lq, axis=0)


def test_one_bounce_closed_form(stage_dir):
    """bounces=1 adds exactly light → roof → floor point → eye (quadrature of the closed form)."""
    path = flat_stage(stage_dir / "bounce.usda", floor_half=PATCH, roof=ROOF, window=0.002)
    ff = polygon_form_factor(np.zeros((1, 3)), np.array([0.0, 1.0, 0.0]), roof_corners(0.6, 1.0))[0]
    direct = FLOOR_ALBEDO * (1 - ff)
    bounce = one_bounce_exact()
    np.testing.assert_allclose(bounce, one_bounce_exact(64), rtol=1e-9)  # the quadrature converged
    img0 = render(path, spp=64, lobe="phong")
    mean0, se0 = mean_and_se(img0)
    assert np.all(np.abs(mean0 - direct) < MC_SIGMAS * se0), (mean0, direct, se0)
    img1 = render(path, spp=256, bounces=1, lobe="phong")   # the roof's closed form is the Phong lobe's
    mean1, se1 = mean_and_se(img1)
    exact = direct + bounce
    assert np.all(bounce > 20 * se1)   # the bounce is measured, not lost in the noise
    assert np.all(np.abs(mean1 - exact) < MC_SIGMAS * se1), (mean1, exact, se1)


def test_one_bounce_with_nothing_to_hit_equals_direct(stage_dir):
    path = flat_stage(stage_dir / "lone.usda", dome_image=linear_dome(8, 16))
    a = render(path, size=8, spp=8)
    b = render(path, size=8, spp=8, bounces=1)
    np.testing.assert_array_equal(a.color, b.color)


# --------------------------------------------------------------------------
# determinism, the camera, the command line


def test_deterministic_for_a_seed_and_independent_of_jobs(demo_stage):
    kw = dict(width=40, height=24, spp=4)
    one = reference.render(demo_stage, reference.ReferenceSettings(jobs=1, **kw))
    two = reference.render(demo_stage, reference.ReferenceSettings(jobs=2, **kw))
    np.testing.assert_array_equal(one.color, two.color)
    np.testing.assert_array_equal(one.stderr, two.stderr)
    other = reference.render(demo_stage, reference.ReferenceSettings(jobs=2, seed=1, **kw))
    assert not np.array_equal(one.color, other.color)
    assert np.isfinite(one.color).all()
    arr = reference.render_reference(demo_stage, width=40, height=24, spp=4, jobs=2)
    np.testing.assert_array_equal(arr, one.color)


def test_matches_the_rasterizer_pixels(demo_stage):
    """Coverage and background agree with the rasterizer (same camera, box filter, bilinear dome)."""
    from prtusd.core.errors import PrtError

    try:
        from prtusd.render.engine import RenderSettings, render_frames

        frame = render_frames(demo_stage, RenderSettings(width=64, height=36, msaa=4))[0]
    except PrtError as exc:  # no OpenGL here
        pytest.skip(str(exc))
    img = reference.render(demo_stage, reference.ReferenceSettings(width=64, height=36, spp=16, jobs=2))
    # 4 MSAA samples against 16 stratified ones: coverage differs by at most ~1/4 on edges only.
    diff = np.abs(frame[..., 3] - img.alpha)
    assert diff.max() <= 0.4 and diff.mean() < 0.01
    bg = (frame[..., 3] == 0) & (img.alpha == 0)
    assert bg.sum() > 100
    np.testing.assert_allclose(img.color[bg], frame[..., :3][bg], rtol=1e-5, atol=1e-6)


def test_z_up_twin_renders_like_the_y_up_stage(demo_stage):
    """stages/demo_zup.usda is demo.usda rotated by Rx(+90°), dome included.

    Environment samples are drawn in the light frame, so the two renders
    share most random directions: their squared difference must stay below
    the sum of their variances (what two independent renders of the same
    image would give); a dome turned the wrong way differs by far more.
    """
    kw = dict(width=48, height=27, spp=8, jobs=2)
    a = reference.render(demo_stage, reference.ReferenceSettings(**kw))
    b = reference.render(demo_stage.with_name("demo_zup.usda"), reference.ReferenceSettings(**kw))
    np.testing.assert_array_equal(a.alpha, b.alpha)
    d2 = np.mean((a.color.astype(np.float64) - b.color) ** 2)
    var = np.mean(a.stderr.astype(np.float64) ** 2 + b.stderr.astype(np.float64) ** 2)
    assert d2 < var, (d2, var)


def test_reports_progress(demo_stage, recorder):
    img = reference.render(demo_stage, reference.ReferenceSettings(width=20, height=12, spp=2, jobs=2),
                           recorder)
    assert recorder.tasks == [("reference", 2)]
    assert recorder.done["reference"] == 2
    assert recorder.figures["rays"] == img.rays > 20 * 12 * 2


def test_settings_are_validated():
    from prtusd.core.errors import PrtError

    for bad in (dict(spp=0), dict(bounces=2), dict(background="grey"), dict(heuristic="max"),
                dict(model="phong"), dict(lobe="beckmann"), dict(spp=reference.MAX_SPP + 1)):
        with pytest.raises(PrtError):
            reference.ReferenceSettings(**bad).validate()


def test_cli_writes_images(demo_stage, tmp_path):
    from prtusd.cli import main
    from prtusd.store.images import read_image

    runner = CliRunner()
    out = tmp_path / "ref.exr"
    res = runner.invoke(main, ["reference", str(demo_stage), "-o", str(out), "--spp", "2", "--width", "16",
                               "--height", "9", "--jobs", "2", "--quiet"])
    assert res.exit_code == 0, res.output
    assert read_image(out).shape == (9, 16, 3)
    png = tmp_path / "ref.png"
    res = runner.invoke(main, ["reference", str(demo_stage), "-o", str(png), "--spp", "1", "--width", "32",
                               "--quiet"])
    assert res.exit_code == 0, res.output
    # No --height: it follows the demo camera's aperture, 36 x 20.25 mm (16:9), so 32 px wide is
    # 32 * 20.25 / 36 = 18 px high exactly (a width of 8 would give 4.5, a rounding tie).
    assert read_image(png).shape[:2] == (18, 32)
    res = runner.invoke(main, ["reference", str(demo_stage), "-o", str(out), "--spp", "0"])
    assert res.exit_code == 2
