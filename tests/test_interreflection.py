"""T1, the one-bounce inter-reflection transfer, against closed forms and quadrature.

Scenes are built directly as arrays (no USD), as in ``test_transfer.py``: a
floor point p under a horizontal roof square whose front faces down. With a
constant unit dome and the roof's *unshadowed* T0 the radiance leaving a roof
point q towards p depends only on μ = cos θ_p = n_q·w_o (zonal algebra, the
TPFL matrix of a constant light being the identity):

    L(μ) = max(0, (1−m)(1−F(μ))·a + F(μ)·Σ_l z^cos_l z^lobe_l P_l(μ)),

and T1_i = ∫_roof L(μ)·y_i(ω)·μ·(μ/d²) dA, a smooth 2-D integral over the
roof (Gauss–Legendre, exact to ~1e-10 at the orders used). Monte Carlo
tolerances are 5 standard errors of the iid estimator X = π·L·y_i (the
stratified pattern is at least as good), from the same quadrature's second
moment, plus float32 storage.
"""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import eval_legendre

from prtusd.bake import interreflection as ir
from prtusd.bake import settings as bake
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import brdf, lighting, sampling, sh, zonal
from prtusd.shmath.texlookup import sample_st
from prtusd.store import provenance
from prtusd.testing.scenes import make_mesh, make_scene, sphere
from prtusd.usd import material as material_m
from prtusd.usd.light import DomeLight
from prtusd.usd.material import Material, UVTexture

BANDS = 4
K = BANDS * BANDS
#: float32 storage of T1 and float32 ray directions: relative error budget.
F32 = 2e-6
#: Standard errors allowed in a Monte Carlo comparison.
Z = 5.0

GLOSSY = Material(path="/Glossy", diffuse_color=np.array([0.8, 0.5, 0.2]), roughness=0.4, metallic=0.25)
#: As black as the material model allows: no albedo, F0 = 0 (ior 1). Schlick's
#: grazing term (1 − μ)^5 remains, so T1 is small but not zero.
BLACK = Material(path="/Black", diffuse_color=np.zeros(3), ior=1.0)
ROUGH = Material(path="/Rough", diffuse_color=np.array([0.3, 0.6, 0.9]), roughness=1.0)


def floor(half=3.0):
    pts = [[-half, 0, -half], [half, 0, -half], [half, 0, half], [-half, 0, half]]
    return make_mesh("/Floor", pts, [[0, 2, 1], [0, 3, 2]])          # face normal +Y


def roof_uv(x, z, s):
    """The roof's transfer UVs: a map of the square into [0.1, 0.9]² (u along x, v along z)."""
    return np.stack([0.1 + 0.8 * (np.asarray(x) + s) / (2 * s), 0.1 + 0.8 * (np.asarray(z) + s) / (2 * s)], -1)


def roof(s=2.0, h=1.0, facing_down=True, double_sided=False):
    pts = np.array([[-s, h, -s], [s, h, -s], [s, h, s], [-s, h, s]])
    tris = [[0, 1, 2], [0, 2, 3]] if facing_down else [[0, 2, 1], [0, 3, 2]]
    return make_mesh("/Roof", pts, tris, uv=roof_uv(pts[:, 0], pts[:, 2], s), double_sided=double_sided)


def constant_light(bands=BANDS):
    L = np.zeros((bands * bands, 3))
    L[0] = math.sqrt(4 * math.pi)
    return L


def unshadowed(n, bands=BANDS):
    return zonal.rotate_zonal(zonal.clamped_cosine_zonal(bands), np.atleast_2d(n))[0]


def t1_at(scene, points, normals, samples, t0_textures=None, light=None, texels=None, seed=0, surfaces=None):
    tracer = Tracer(scene)
    if surfaces is None:
        t0_textures = t0_textures if t0_textures is not None else [None] * len(scene.meshes)
        uvs = [m.primvars.get("st") for m in scene.meshes]
        surfaces = ir.SecondarySurfaces(scene, t0_textures, uvs, constant_light() if light is None else light,
                                        BANDS)
    points = np.asarray(points, np.float64)
    normals = np.broadcast_to(np.asarray(normals, np.float64), points.shape).copy()
    texels = np.arange(len(points), dtype=np.int64) if texels is None else texels
    return ir.interreflection_tile(tracer, surfaces, points, normals, normals, texels, samples, seed,
                                   sampling.string_key("/Floor")).astype(np.float64)


def roof_radiance(mu, material, bands=BANDS):
    """(M, 3) closed-form L(μ) of the unshadowed roof under the constant unit dome."""
    m = brdf.effective_metallic(material)
    a = np.asarray(material.diffuse_color, np.float64)
    f0 = (1 - m) * brdf.fresnel_f0_dielectric(material) + m * a
    F = f0 + (1 - f0) * (1 - mu[:, None]) ** 5
    zc, zl = zonal.clamped_cosine_zonal(bands), brdf.lobe_zonal(material, bands)
    G = sum(zc[l] * zl[l] * eval_legendre(l, mu) for l in range(bands))
    return np.maximum((1 - m) * (1 - F) * a + F * G[:, None], 0.0)


def roof_quadrature(p, material, s=2.0, h=1.0, weight=None, order=96):
    """T1 (k, 3) at floor point p (normal +Y) and the per-ray variance of the estimator.

    ``weight(x, z)`` scales T0 on the roof (a texture ramp); default 1.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = x * s, w * s
    X, Zc = np.meshgrid(x, x, indexing="ij")
    W = np.outer(w, w).ravel()
    q = np.stack([X.ravel(), np.full(X.size, h), Zc.ravel()], 1)
    d = q - p
    dist = np.linalg.norm(d, axis=1)
    omega = d / dist[:, None]
    mu = omega[:, 1]
    L = roof_radiance(mu, material)
    if weight is not None:
        L = L * weight(X.ravel(), Zc.ravel())[:, None]
    y = sh.eval_basis(omega, BANDS)
    dA = W * mu / dist ** 2                                # solid angle of dA seen from p
    mean = np.einsum("n,ni,nc->ic", dA * mu, y, L)
    second = math.pi * np.einsum("n,ni,nc->ic", dA * mu, y ** 2, L ** 2)
    return mean, second - mean ** 2


def test_bilinear_fetch_orientation_and_clamp():
    """Texel (r, c) sits at uv ((c+½)/W, 1−(r+½)/H): row 0 is the top (v ≈ 1)."""
    h, w = 4, 5
    tex = (10.0 * np.arange(h)[:, None] + np.arange(w)[None, :])[..., None].astype(np.float32)
    r, c = np.mgrid[0:h, 0:w]
    centres = np.stack([(c.ravel() + 0.5) / w, 1 - (r.ravel() + 0.5) / h], 1)
    assert np.array_equal(sample_st(tex, centres)[:, 0], tex.ravel())
    # Halfway between rows 0 and 1 of column 2; a quarter of the way from column 3 to 4 in row 3.
    got = sample_st(tex, np.array([[2.5 / w, 1 - 1.0 / h], [3.75 / w, 1 - 3.5 / h]]))[:, 0]
    assert np.allclose(got, [7.0, 33.25], atol=1e-12)
    # Outside the centre grid: clamped to the edge texels (the texture is dilated).
    edges = sample_st(tex, np.array([[0.0, 1.0], [1.0, 0.0], [-0.3, 0.5]]))[:, 0]
    assert np.allclose(edges, [0.0, 34.0, 10 * 1.5], atol=1e-12)
    # The renderer's per-vertex fetch is the same function and GL's texture() its twin
    # (tests/test_conventions.py).


def test_lone_plane_has_no_inter_reflection():
    """Nothing to hit: every ray escapes and T1 is exactly 0."""
    scene = make_scene(floor())
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-2.5, 2.5, 32), np.zeros(32), rng.uniform(-2.5, 2.5, 32)]
    t1 = t1_at(scene, pts, [0, 1, 0], 64)
    assert t1.shape == (32, K, 3)
    assert np.all(t1 == 0.0)


def test_unlit_and_back_facing_secondary_surfaces_give_nothing():
    """A roof whose T0 is 0 (it receives no light), or whose back faces p (one-sided), reflects nothing."""
    pts = np.array([[0.0, 0, 0], [0.7, 0, -0.4], [-1.5, 0, 1.2]])
    dark = make_scene(floor(), roof(), materials=(Material(path=None), GLOSSY))
    t1 = t1_at(dark, pts, [0, 1, 0], 64, t0_textures=[None, np.zeros((8, 8, K), np.float32)])
    assert np.all(t1 == 0.0)
    inside = make_scene(floor(), roof(facing_down=False), materials=(Material(path=None), GLOSSY))
    assert np.all(t1_at(inside, pts, [0, 1, 0], 64) == 0.0)


@pytest.mark.parametrize("material", [GLOSSY, BLACK, ROUGH], ids=["glossy", "black", "rough"])
def test_roof_matches_quadrature(material):
    """T1 at floor points under an unshadowed roof: every coefficient and channel.

    Per point: |T1 − exact| ≤ 5σ/√N. Averaged over 64 independent texels at
    one point (a bias check): ≤ 5σ/√(64·N).
    """
    samples = 256
    scene = make_scene(floor(), roof(), materials=(Material(path=None), material))
    pts = np.array([[0.0, 0, 0], [0.8, 0, -0.5], [1.6, 0, 1.1], [-2.5, 0, 0.3]])
    t1 = t1_at(scene, pts, [0, 1, 0], samples)
    for p, got in zip(pts, t1):
        exact, var = roof_quadrature(p, material)
        tol = Z * np.sqrt(var / samples) + F32 * np.abs(exact).max() + 1e-7
        assert np.all(np.abs(got - exact) <= tol), (p, np.abs(got - exact).max(), (np.abs(got - exact) / tol).max())
    n_tex, n = 64, 64
    p = np.array([0.4, 0.0, 0.2])
    many = t1_at(scene, np.tile(p, (n_tex, 1)), [0, 1, 0], n, texels=np.arange(1000, 1000 + n_tex))
    exact, var = roof_quadrature(p, material)
    tol = Z * np.sqrt(var / (n_tex * n)) + F32 * np.abs(exact).max() + 1e-7
    assert np.all(np.abs(many.mean(axis=0) - exact) <= tol)
    if material is BLACK:
        # Only Schlick's grazing term is left: a few percent of the glossy roof's.
        glossy, _ = roof_quadrature(p, GLOSSY)
        assert 0 < exact[0].max() < 0.1 * glossy[0].min()


def test_texture_path_equals_unshadowed_path_for_a_constant_texture():
    """A T0 texture holding the unshadowed coefficients everywhere gives the None path's T1."""
    scene = make_scene(floor(), roof(), materials=(Material(path=None), GLOSSY))
    pts = np.array([[0.0, 0, 0], [0.8, 0, -0.5], [1.6, 0, 1.1]])
    tex = np.tile(unshadowed([0, -1, 0]).astype(np.float32), (8, 8, 1))
    a = t1_at(scene, pts, [0, 1, 0], 128)
    b = t1_at(scene, pts, [0, 1, 0], 128, t0_textures=[None, tex])
    assert np.allclose(a, b, rtol=0, atol=10 * F32 * np.abs(a).max())


@pytest.mark.parametrize("axis", [0, 1], ids=["u-ramp", "v-ramp"])
def test_texture_fetch_orientation_end_to_end(axis):
    """T0 on the roof = unshadowed × a linear ramp in u (or v) of its texture.

    Averaged over 32 independent texels at one point (tolerance 5σ/√(32·N)).

    Bilinear filtering reproduces a linear ramp exactly inside the texel-centre
    grid (the roof's UVs stay in [0.1, 0.9]), so T1 is the quadrature with the
    ramp as a weight. A flipped axis (rows read bottom-first, or columns
    reversed) would weight with 1.2 − v (or 1.2 − u) instead; at this
    off-centre point that expectation is more than 3 tolerances away.
    """
    R, s, samples, n_tex = 16, 2.0, 128, 32
    scene = make_scene(floor(), roof(s=s), materials=(Material(path=None), GLOSSY))
    r, c = np.mgrid[0:R, 0:R]
    uv = np.stack([(c + 0.5) / R, 1 - (r + 0.5) / R], -1)
    ramp = 0.2 + uv[..., axis]
    tex = (ramp[..., None] * unshadowed([0, -1, 0])[None, None, :]).astype(np.float32)
    p = np.array([1.2, 0.0, 1.2])
    got = t1_at(scene, np.tile(p, (n_tex, 1)), [0, 1, 0], samples, t0_textures=[None, tex]).mean(axis=0)
    exact, var = roof_quadrature(p, GLOSSY, s=s, weight=lambda x, z: 0.2 + roof_uv(x, z, s)[:, axis])
    wrong, _ = roof_quadrature(p, GLOSSY, s=s, weight=lambda x, z: 1.2 - roof_uv(x, z, s)[:, axis])
    tol = Z * np.sqrt(var / (n_tex * samples)) + F32 * np.abs(exact).max() + 1e-7
    assert np.all(np.abs(got - exact) <= tol)
    assert np.all(np.abs(wrong[0] - exact[0]) > 3 * tol[0])


def test_double_sided_back_shades_like_the_front():
    """A double-sided roof wound upwards, seen from below, shades with its flipped normal:
    with the unshadowed fallback that is the downward-facing roof exactly."""
    pts = np.array([[0.0, 0, 0], [0.8, 0, -0.5], [-1.6, 0, 1.1]])
    front = make_scene(floor(), roof(), materials=(Material(path=None), GLOSSY))
    back = make_scene(floor(), roof(facing_down=False, double_sided=True), materials=(Material(path=None), GLOSSY))
    a = t1_at(front, pts, [0, 1, 0], 64)
    b = t1_at(back, pts, [0, 1, 0], 64)
    assert np.abs(a).max() > 0
    assert np.allclose(a, b, rtol=0, atol=10 * F32 * np.abs(a).max())


def test_radiance_is_the_shared_shading_expression(tmp_path):
    """SecondarySurfaces.radiance = brdf.shade_reference(L, T0, n_q, w_o) clipped at 0,
    for a non-constant light and a textured albedo whose st is known from q's position."""
    import OpenImageIO as oiio

    img = np.random.default_rng(2).uniform(0.05, 0.95, (4, 6, 3)).astype(np.float32)
    path = str(tmp_path / "albedo.exr")
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(6, 4, 3, oiio.FLOAT))
    out.write_image(img)
    out.close()
    tex = UVTexture(file=path, wrap_s="clamp", wrap_t="clamp", source_color_space="raw")
    mat = dataclasses.replace(GLOSSY, diffuse_texture=tex, roughness=0.3)
    scene = make_scene(floor(), roof(), materials=(Material(path=None), mat))
    rng = np.random.default_rng(3)
    light = rng.normal(size=(K, 3))
    light[0] = 4.0
    t0 = rng.normal(size=(8, 8, K)).astype(np.float32) * 0.3 + unshadowed([0, -1, 0]).astype(np.float32)
    surfaces = ir.SecondarySurfaces(scene, [None, t0], [None, scene.meshes[1].primvars["st"]], light, BANDS)
    origins = np.c_[rng.uniform(-1, 1, 64), np.full(64, 0.01), rng.uniform(-1, 1, 64)].astype(np.float32)
    dirs = sampling.cosine_directions(rng.uniform(size=(64, 1, 2)), np.tile([0.0, 1, 0], (64, 1)))[:, 0]
    hits = Tracer(scene).intersect(origins, dirs)
    ok = hits["geomID"] == 1
    d = dirs[ok].astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    got = surfaces.radiance(hits["geomID"][ok], hits["primID"][ok], hits["u"][ok], hits["v"][ok], hits["Ng"][ok], d)
    q = origins[ok] + hits["tfar"][ok][:, None] * dirs[ok]
    st = roof_uv(q[:, 0], q[:, 2], 2.0)
    albedo = material_m.sample_albedo(material_m.load_albedo_texture(tex), tex, st)
    T = sample_st(t0, st)
    expected = np.maximum(brdf.shade_reference(light, T, [0, -1, 0], -d, mat, albedo=albedo), 0.0)
    assert ok.sum() > 20
    assert np.allclose(got, expected, rtol=1e-4, atol=1e-5 * np.abs(expected).max())


def test_same_rays_as_the_transfer():
    """With L(q→p) ≡ 1 on every hit, T1 is (π/N)·Σ_hit y = c(n) − T0: the same rays as T0."""

    class White(ir.SecondarySurfaces):
        def radiance(self, geom, prim, bary_u, bary_v, ng, dirs):
            return np.ones((len(geom), 3))

    scene = make_scene(floor(), roof(s=1.0, h=0.7))
    surfaces = White(scene, [None, None], [None, None], constant_light(), BANDS)
    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-2, 2, 16), np.zeros(16), rng.uniform(-2, 2, 16)]
    texels = np.arange(500, 516, dtype=np.int64)
    t1 = t1_at(scene, pts, [0, 1, 0], 64, texels=texels, seed=7, surfaces=surfaces)
    n = np.tile([0.0, 1, 0], (16, 1))
    # T0's rays, traced here: (pi/N) * sum over the occluded ones of y.
    tracer = Tracer(scene)
    dirs = sampling.texel_directions(64, 7, sampling.string_key("/Floor"), texels, n)
    origins = np.repeat(tracer.offset(pts, n, n), 64, axis=0)
    hit = tracer.occluded(origins, dirs.reshape(-1, 3)).reshape(16, 64)
    y = sh.eval_basis(dirs.reshape(-1, 3).astype(np.float64), BANDS).reshape(16, 64, -1)
    occluded = (np.pi / 64) * np.einsum("tn,tnk->tk", hit.astype(np.float64), y)
    assert np.abs(occluded).max() > 0.1
    for ch in range(3):
        assert np.allclose(t1[:, :, ch], occluded, atol=1e-5)


def test_finite_non_negative_deterministic_under_a_ringing_light():
    """A sphere over a floor under a sharp (ringing) light, points on both meshes:
    every T1 finite, T1_00 ≥ 0 and the diffuse indirect albedo/π·√(4π)·T1_00 ≥ 0
    (L(q→p) is clamped at 0); the same call gives the same bytes, and splitting the
    tile changes nothing beyond float64 summation order."""
    sun = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    light = np.repeat(zonal.rotate_zonal(zonal.cosine_power_zonal(40.0, BANDS) * 30, sun[None])[0][:, None], 3, 1)
    center = np.array([0.0, 1.2, 0.0])
    ball = sphere(center, 1.0, n_theta=8, n_phi=16)
    scene = make_scene(floor(), ball, materials=(ROUGH, GLOSSY))
    rng = np.random.default_rng(5)
    fl = np.c_[rng.uniform(-2, 2, 24), np.zeros(24), rng.uniform(-2, 2, 24)]
    fn = np.tile([0.0, 1, 0], (24, 1))
    sd = -np.abs(rng.normal(size=(24, 3))) * [1, 1, 1] + [0, -0.5, 0]
    sd /= np.linalg.norm(sd, axis=1, keepdims=True)
    sp = center + 0.999 * sd                                             # just inside the facets' hull
    pts, nrm = np.r_[fl, sp], np.r_[fn, sd]
    tracer = Tracer(scene)
    surfaces = ir.SecondarySurfaces(scene, [None, None], [None, None], light, BANDS)
    texels = np.arange(len(pts), dtype=np.int64)
    key = sampling.string_key("/Any")
    t1 = ir.interreflection_tile(tracer, surfaces, pts, nrm, nrm, texels, 64, 3, key)
    assert t1.dtype == np.float32 and np.isfinite(t1).all()
    assert np.abs(t1).max() > 0
    assert (t1[:, 0, :] >= 0).all()
    e_ind = ROUGH.diffuse_color / math.pi * math.sqrt(4 * math.pi) * t1[:, 0, :]
    assert (e_ind >= 0).all()
    again = ir.interreflection_tile(tracer, surfaces, pts, nrm, nrm, texels, 64, 3, key)
    assert np.array_equal(t1, again)
    parts = np.concatenate([ir.interreflection_tile(tracer, surfaces, pts[s], nrm[s], nrm[s], texels[s], 64, 3, key)
                            for s in (slice(0, 17), slice(17, None))])
    assert np.allclose(parts, t1, rtol=0, atol=F32 * np.abs(t1).max())


def test_bake_interreflection_fills_covered_texels_only():
    """The mesh-level loop: covered texels get interreflection_tile's values, the rest 0."""
    R = 6
    mask = np.zeros((R, R), bool)
    mask[1:5, 2:6] = True
    r, c = np.nonzero(mask)
    pos = np.zeros((R, R, 3))
    pos[r, c] = np.c_[(c - 3) * 0.3, np.zeros(len(r)), (r - 3) * 0.3]
    nrm = np.zeros((R, R, 3), np.float32)
    nrm[..., 1] = 1
    gbuf = SimpleNamespace(mask=mask, position=pos, normal=nrm, geo_normal=nrm)
    scene = make_scene(floor(), roof(), materials=(Material(path=None), GLOSSY))
    tracer = Tracer(scene)
    surfaces = ir.SecondarySurfaces(scene, [None, None], [None, None], constant_light(), BANDS)
    settings = bake.BakeSettings.fixed(resolution=R, samples=32, bands=BANDS, seed=2)

    class Pool:
        map = staticmethod(map)

    class Count:
        texels = rays = 0

        def advance(self, n=1, rays=0):
            Count.texels += n
            Count.rays += rays

    tex, rays = ir.bake_interreflection(tracer, surfaces, gbuf, settings, 99, Pool(), Count())
    assert tex.shape == (R, R, K, 3) and rays == mask.sum() * 32
    assert Count.texels == mask.sum() and Count.rays == rays
    assert np.all(tex[~mask] == 0) and np.all(tex[mask][:, 0] > 0)
    flat = np.flatnonzero(mask.ravel())
    direct = ir.interreflection_tile(tracer, surfaces, pos[r, c], nrm[r, c], nrm[r, c], flat, 32, 2, 99)
    assert np.array_equal(tex[r, c], direct)


# ----------------------------------------------------------------- hashes

def sky_dome(**kw):
    img = np.linspace(0.1, 2.0, 8 * 16 * 3, dtype=np.float32).reshape(8, 16, 3)
    return DomeLight(path="/Sky", image=img, scale=np.ones(3), **kw)


def test_light_hash_follows_distribution_not_scale():
    dome = sky_dome()
    h = provenance.light_distribution_hash(dome)
    for scaled in (dataclasses.replace(dome, scale=np.full(3, 7.0)),                # intensity / exposure
                   dataclasses.replace(dome, scale=np.array([1.0, 0.5, 0.25]))):     # colour, temperature
        assert provenance.light_distribution_hash(scaled) == h
    img = dome.image.copy()
    img[3, 5, 1] += 0.01
    rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    for changed in (dataclasses.replace(dome, image=img), dataclasses.replace(dome, to_world=rz),
                    dataclasses.replace(dome, image=None)):
        assert provenance.light_distribution_hash(changed) != h
    # The unit light is the scaled one divided by the scale.
    from prtusd.shmath.lighting import light_coefficients

    scaled = dataclasses.replace(dome, scale=np.array([3.0, 1.5, 0.5]))
    assert np.allclose(lighting.light_coefficients(scaled, 3, unit=True) * scaled.scale, light_coefficients(scaled, 3))


def test_materials_hash_follows_materials_and_bindings(tmp_path):
    scene = make_scene(floor(), roof(), materials=(Material(path="/A"), GLOSSY))
    h = provenance.materials_hash(scene)
    assert provenance.materials_hash(make_scene(floor(), roof(), materials=(Material(path="/A"), GLOSSY))) == h
    for mat in (dataclasses.replace(GLOSSY, roughness=0.41), dataclasses.replace(GLOSSY, ior=1.4),
                dataclasses.replace(GLOSSY, diffuse_color=np.array([0.8, 0.5, 0.3])),
                dataclasses.replace(GLOSSY, metallic=0.0),
                dataclasses.replace(GLOSSY, diffuse_texture=UVTexture(file=str(tmp_path / "a.png")))):
        assert provenance.materials_hash(make_scene(floor(), roof(), materials=(Material(path="/A"), mat))) != h
    rebound = make_scene(floor(), roof(), materials=(Material(path="/A"), GLOSSY))
    rebound.meshes[1].face_material[:] = 0
    assert provenance.materials_hash(rebound) != h
    flipped = make_scene(floor(), roof(double_sided=True), materials=(Material(path="/A"), GLOSSY))
    assert provenance.materials_hash(flipped) != h
    # A texture's content, not only its name.
    f = tmp_path / "t.exr"
    f.write_bytes(b"one")
    textured = dataclasses.replace(GLOSSY, diffuse_texture=UVTexture(file=str(f)))
    h1 = provenance.materials_hash(make_scene(floor(), roof(), materials=(Material(path="/A"), textured)))
    f.write_bytes(b"two")
    assert provenance.materials_hash(make_scene(floor(), roof(), materials=(Material(path="/A"), textured))) != h1


def test_interreflection_hash_combines_its_inputs():
    settings = bake.BakeSettings.fixed(samples=64, bands=3).hashed()
    base = dict(t0_hash="a", seen_t0_hashes=["a", "b"], light_hash="L", materials_digest="M",
                settings=settings)
    h = provenance.interreflection_input_hash(**base)
    assert provenance.interreflection_input_hash(**{**base, "seen_t0_hashes": ["b", "a"]}) == h
    for key, value in (("t0_hash", "b"), ("seen_t0_hashes", ["a", "c"]), ("seen_t0_hashes", ["a", None]),
                       ("light_hash", "L2"), ("materials_digest", "M2"),
                       ("settings", {**settings, "seed": 1})):
        assert provenance.interreflection_input_hash(**{**base, key: value}) != h
    # End to end: a new dome intensity keeps the hash, a rotated dome does not.
    dome = sky_dome()

    def full(d):
        return provenance.interreflection_input_hash("a", ["a"], provenance.light_distribution_hash(d), "M", settings)

    assert full(dataclasses.replace(dome, scale=np.full(3, 4.0))) == full(dome)
    assert full(dataclasses.replace(dome, to_world=np.diag([-1.0, 1, -1]))) != full(dome)
