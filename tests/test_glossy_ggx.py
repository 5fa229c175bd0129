"""The renderer's GGX lobe (``lobe="ggx"``, the default): the shader's table lookup and the frames it shades.

- At points (the probe target, prtusd.testing.probe): TP and TPFL with the
  GGX lobe table equal the float64 expression
  :func:`prtusd.shmath.ggx_table.shade_table` (the same table, bilinear
  interpolation, m-complete lobe on its nested axes and F0 split), for
  metals and dielectrics, views down to grazing, every band count 1 … 8,
  and with one bounce (T1 through the same split lobe).
- A sharp sun adds the exact GGX slice (closed form on a floor seen from above).
- Frames: TPFL on a metal ball against ``prtusd reference`` (GGX), within
  the measured fit loss plus the reference's noise, and far closer than the
  Phong lobe; the Phong option still renders the Phong expression.

Tolerances (points)
-------------------
TP_FLOAT32 of tests/test_glossy.py (the triple product in float32, relative
to the absolute scale Σ|C||L||T||ρ| of each term), plus the table lookup in
float32: the coordinate ``x = (√μ − √μ₀)/(1 − √μ₀)·32`` carries a few ulp of
32, 2⁻¹⁸ of a node spacing, so each interpolated weight errs by ≤ 2⁻¹⁸ of the
largest weight of its cell. TABLE = B·2⁻¹⁶ (a margin of 4B over that) of the
same absolute scale, where the lobe's scale is Σ_j |w_lj||y_lm(d_j)| (the
axes' terms before they cancel; ≤ 2.7× the coefficients, ggx_table's docs).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.methods import GLOSSY_METHODS
from prtusd.shmath import brdf, ggx, ggx_table, sh, triple
from prtusd.testing import meshes
from prtusd.testing.probe import shade_points
from prtusd.usd.material import Material

GLSL_SH = 1e-5
TP_FLOAT32 = GLSL_SH + 256 * 2.0 ** -24

pytestmark = pytest.mark.usefixtures("no_gl_error")

MATERIALS = {
    "metal-0.4": Material(path=None, diffuse_color=np.array([0.95, 0.7, 0.4]), roughness=0.4, metallic=1.0),
    "dielectric-0.2": Material(path=None, diffuse_color=np.array([0.6, 0.4, 0.2]), roughness=0.2, ior=1.6),
    "half-metal-0.7": Material(path=None, diffuse_color=np.array([0.2, 0.5, 0.8]), roughness=0.7, metallic=0.5),
    "specular-workflow": Material(path=None, diffuse_color=np.array([0.3, 0.3, 0.3]), roughness=0.55,
                                  use_specular_workflow=True, specular_color=np.array([0.1, 0.2, 0.05])),
    "mirror": Material(path=None, diffuse_color=np.array([0.8, 0.8, 0.8]), roughness=0.0, metallic=1.0),
    "roughest": Material(path=None, diffuse_color=np.array([0.5, 0.5, 0.5]), roughness=1.0, metallic=0.2),
}


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_points(seed: int, n: int = 160, bands: int = 5):
    """Band-limited light, transfer, normals; views on the normal's side, a quarter of them grazing (n·v < 0.05)."""
    rng = np.random.default_rng(seed)
    k = bands * bands
    L = rng.normal(size=(k, 3)) / (1.0 + np.repeat(np.arange(bands), 2 * np.arange(bands) + 1))[:, None]
    L[0] += 4.0
    T = rng.normal(size=(n, k)) * 0.4
    normals = unit(rng.normal(size=(n, 3)))
    views = unit(rng.normal(size=(n, 3)))
    views *= np.sign(np.sum(normals * views, axis=1, keepdims=True))
    q = n // 4
    tang = unit(views[:q] - np.sum(views[:q] * normals[:q], axis=1, keepdims=True) * normals[:q])
    mu = rng.uniform(0.0, 0.05, size=(q, 1))                       # below and above COS_VIEW_MIN
    views[:q] = mu * normals[:q] + np.sqrt(1.0 - mu * mu) * tang
    return L, T, normals, views


def abs_triple(L, T, rho):
    t = triple.tripling(sh.bands_of(L.shape[0]))
    return np.abs(T[:, t.j] * rho[:, t.k]) @ (np.abs(t.value)[:, None] * np.abs(L[t.i]))


def abs_lobes(n, v, roughness, bands):
    """Σ_j |w_A,lj||y_lm(d_j)| and the same for ρ_B, (N, B²) each: the lobes' terms before they cancel."""
    n, v = unit(n), unit(v)
    mu = np.sum(n * ggx.clamp_view(n, v), axis=1)
    wa, wb = ggx_table.lookup_axes(np.full(mu.shape, roughness), mu, bands)
    tang = ggx_table.reflection_tangent(n, v)
    out = [np.zeros((n.shape[0], bands * bands)) for _ in range(2)]
    for j in range(bands):
        y = np.abs(sh.eval_basis(math.cos(ggx_table.AXIS_ANGLES[j]) * n + math.sin(ggx_table.AXIS_ANGLES[j]) * tang,
                                 bands))
        for b in range(j, bands):
            k = ggx_table.axis_count(b) + j
            for o, w in zip(out, (wa, wb)):
                o[:, b * b:(b + 1) ** 2] += np.abs(w[:, k, None]) * y[:, b * b:(b + 1) ** 2]
    return out


def bound(L, T, n, v, material):
    """(TP_FLOAT32 + TABLE)·(F0·|ρ_A| + |ρ_B| triple scales + the diffuse scale) per point (module docs)."""
    bands = sh.bands_of(L.shape[0])
    rho_a, rho_b = abs_lobes(n, v, material.roughness, bands)
    f0 = brdf.fresnel_f0(material, material.diffuse_color)
    scale = f0 * abs_triple(L, T, rho_a) + abs_triple(L, T, rho_b) + np.abs(T) @ np.abs(L) / math.pi
    return (TP_FLOAT32 + bands * 2.0 ** -16) * scale + 1e-7


@pytest.mark.parametrize("name", list(MATERIALS))
@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_glsl_ggx_shading_equals_the_float64_table_expression(gl, method, name):
    material = MATERIALS[name]
    L, T, n, v = random_points(seed=len(name))
    out = shade_points(gl, L, T, n, v, material, method=method)
    expected = ggx_table.shade_table(L, T, n, v, material)
    err = np.abs(out["lo"] - expected) / bound(L, T, n, v, material)
    assert err.max() < 1.0, err.max()
    assert np.all(np.isfinite(out["lo"]))


@pytest.mark.parametrize("bands", [1, 2, 3, 8])
def test_ggx_table_at_every_band_count(gl, bands):
    """The texture holds the table's entry for the shaders' B (2B + 1 values, ⌈(2B+1)/4⌉ layers)."""
    material = MATERIALS["metal-0.4"]
    L, T, n, v = random_points(seed=bands, n=64, bands=bands)
    for method in GLOSSY_METHODS:
        out = shade_points(gl, L, T, n, v, material, method=method)
        err = np.abs(out["lo"] - ggx_table.shade_table(L, T, n, v, material)) / bound(L, T, n, v, material)
        assert err.max() < 1.0, (method, err.max())


@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_one_bounce_with_the_ggx_lobe(gl, method):
    """BOUNCES 1: T1 is weighed by the same split lobe, F0·Σ T1 ρ_A + Σ T1 ρ_B, plus the diffuse indirect."""
    material = MATERIALS["half-metal-0.7"]
    L, T, n, v = random_points(seed=17, n=96)
    rng = np.random.default_rng(4)
    T1 = rng.normal(size=(T.shape[0], T.shape[1], 3)) * 0.3
    T1[:, 0, :] = np.abs(T1[:, 0, :])
    scale = np.array([1.5, 0.7, 2.25])
    out = shade_points(gl, L, T, n, v, material, method=method, interreflection=T1, light_scale=scale)
    rho_b = ggx_table.lobe_sh_axes(n, v, material.roughness, np.zeros(3), 5)[..., 0]
    rho_a = ggx_table.lobe_sh_axes(n, v, material.roughness, np.ones(3), 5)[..., 0] - rho_b
    albedo = np.asarray(material.diffuse_color, np.float64)
    f0 = brdf.fresnel_f0(material, albedo)
    F = brdf.schlick(f0, np.sum(unit(n) * ggx.clamp_view(unit(n), unit(v)), axis=1))
    indirect = scale * (brdf.diffuse_weight(material, F) * albedo / math.pi * math.sqrt(4 * math.pi) * T1[:, 0, :]
                        + f0 * np.einsum("nk,nkc->nc", rho_a, T1) + np.einsum("nk,nkc->nc", rho_b, T1))
    expected = ggx_table.shade_table(L, T, n, v, material) + indirect
    abs_a, abs_b = abs_lobes(n, v, material.roughness, 5)
    tol = bound(L, T, n, v, material) + (TP_FLOAT32 + 5 * 2.0 ** -16) * scale * (
        np.einsum("nk,nkc->nc", abs_a, np.abs(T1)) + np.einsum("nk,nkc->nc", abs_b, np.abs(T1))
        + math.sqrt(4 * math.pi) / math.pi * np.abs(T1[:, 0, :]))
    err = np.abs(out["lo"] - expected) / tol
    assert err.max() < 1.0, err.max()
    assert np.abs(indirect).max() > 100 * tol.max()                 # the bounce is far above the tolerance


def test_phong_option_is_the_phong_expression_and_differs_from_ggx(gl):
    """``lobe="phong"`` shades brdf.shade_reference; the GGX frame differs from it by far more than rounding."""
    material = MATERIALS["metal-0.4"]
    L, T, n, v = random_points(seed=3, n=64)
    phong = shade_points(gl, L, T, n, v, material, method="tpfl", lobe="phong")["lo"]
    ref = brdf.shade_reference(L, T, n, v, material)
    assert np.abs(phong - ref).max() < 1e-4 * np.abs(ref).max()
    gg = shade_points(gl, L, T, n, v, material, method="tpfl")["lo"]
    assert np.abs(gg - phong).max() > 0.05 * np.abs(ref).max()


def test_glossy_b_carries_the_grazing_fresnel(gl):
    """At normal view Schlick's weight is ~0 inside a narrow lobe (ρ_B ≈ 0); at grazing it dominates a dark metal."""
    material = Material(path=None, diffuse_color=np.array([0.05, 0.05, 0.05]), roughness=0.2, metallic=1.0)
    L = np.zeros((25, 3))
    L[0] = 1.0
    T = np.zeros((2, 25))
    T[:, 0] = 1.0
    n = np.array([[0.0, 0.0, 1.0]] * 2)
    v = np.array([[0.0, 0.0, 1.0], [math.sqrt(1 - 0.02 ** 2), 0.0, 0.02]])
    out = shade_points(gl, L, T, n, v, material, method="tpfl")
    assert out["glossy_b"][0, 0] < 1e-3 * out["glossy"][0, 0]
    assert out["glossy_b"][1, 0] > 5.0 * 0.05 * out["glossy"][1, 0]
    assert ggx.COS_VIEW_MIN == 0.01                                  # the shader's GGX_COS_VIEW_MIN


@pytest.mark.parametrize("coat", [0.0, 0.7])
def test_sharp_sun_adds_the_exact_ggx_slice(gl, stage_builder, coat):
    """A floor seen from straight above (v = n) under a sharp sun at elevation β, no dome:
    Lo = (1−F)·ρ/π·E·sin β + E·sin β·(F0·a + b), f_s = F0·a + b the exact GGX slice (ggx.specular_parts);
    a clearcoat c adds E·sin β·c·(F0_c·a_c + b_c), the slice at clearcoatRoughness (0.6), F0_c = 0.04."""
    from pxr import Sdf, UsdGeom

    beta, albedo, E, roughness = math.radians(50.0), 0.5, 2.0, 0.45
    b = stage_builder("ggx_sun.usda")
    mat = b.material("FloorMat", diffuse_color=(albedo,) * 3, roughness=roughness, ior=1.5)
    if coat:
        shader = b.stage.GetPrimAtPath(f"{mat}/PreviewSurface")
        shader.CreateAttribute("inputs:clearcoat", Sdf.ValueTypeNames.Float).Set(coat)
        shader.CreateAttribute("inputs:clearcoatRoughness", Sdf.ValueTypeNames.Float).Set(0.6)
    b.mesh("Floor", meshes.plane(2.0), material=mat)
    b.distant(intensity=E, angle=0.0, direction=[math.cos(beta), math.sin(beta), 0.0])
    cam = b.camera(eye=[0.0, 3.0, 0.0], target=[0.0, 0.0, 0.0], up=[0.0, 0.0, -1.0], focal_length=12.0,
                   aperture=(20.0, 20.0))
    UsdGeom.Camera(b.stage.GetPrimAtPath(cam)).CreateProjectionAttr("orthographic")
    with Renderer(b.save(), RenderSettings(width=16, height=16, msaa=1, method="tpfl", bands=5), None, gl=gl) as r:
        frame = r.render()
        material = r.delegate.materials[0].material
    n = np.array([[0.0, 1.0, 0.0]])
    l = np.array([[math.cos(beta), math.sin(beta), 0.0]])
    base, w = ggx.specular_parts(n, n, l, ggx.alpha_of(roughness))
    f0 = brdf.fresnel_f0(material, np.full(3, albedo))
    F = brdf.schlick(f0, 1.0)
    x = math.sin(beta)
    want = (1 - F) * albedo / math.pi * E * x + E * x * (f0 * base * (1 - w) + base * w)
    if coat:
        base_c, w_c = ggx.specular_parts(n, n, l, ggx.alpha_of(0.6))
        want = want + E * x * coat * (0.04 * base_c * (1 - w_c) + base_c * w_c)
        assert material.clearcoat == pytest.approx(coat, rel=1e-6) and float(base_c[0]) > 0.05
    assert float(base[0]) > 0.05                          # the sun sits inside the lobe
    lo = frame.color[..., :3][frame.color[..., 3] == 1.0]
    assert lo.shape[0] > 150
    np.testing.assert_allclose(lo, np.broadcast_to(want, lo.shape), rtol=1e-4)


@pytest.mark.parametrize("roughness,mu", [(0.125, 0.25), (0.40625, 0.5), (0.71875, 0.01)])
def test_stored_axis_weights_reproduce_the_full_projection(roughness, mu):
    """At table nodes the stored weights on the nested axes give the lobe's whole B-band projection
    (every m), at the stored quadrature (AXIS_NODES), to float32 and the lstsq's rounding."""
    t = ggx_table.load_table()
    i = int(np.argmin(np.abs(t.roughness - roughness)))
    j = int(np.argmin(np.abs(t.cos_view - mu)))
    r, m = float(t.roughness[i]), float(t.cos_view[j])
    l, ma, mb = ggx_table.slice_nodes(r, m, ggx_table.AXIS_NODES)
    n = np.array([[0.0, 0.0, 1.0]])
    v = ggx.view_local(m)[None]
    for f0 in (0.04, 1.0):
        full = (f0 * ma + mb) @ sh.eval_basis(l, 8)
        axes = ggx_table.lobe_sh_axes(n, v, r, np.full(3, f0), 8)[0, :, 0]
        assert np.abs(axes - full).max() < 1e-5 * np.abs(full).max(), (f0, np.abs(axes - full).max())


def test_tpfl_ggx_matches_the_ggx_reference_on_a_metal_ball(gl, tmp_path):
    """The issue's scene, small: TPFL (GGX lobe) against ``prtusd reference`` over the ball's pixels.

    A 64² × 64-ray bake (B = 5) of a 32-segment ball, 96 × 54 px, the
    reference at 128 spp with its noise removed (metalball.ball_error).
    Bound: the issue's 4 % at roughness 0.4 for the default bake, plus 2 %
    for this bake's coarser transfer: its seed-to-seed noise (measured here,
    ≈ 1.2 %, asserted below 1.5 %) and the 64² texels and 32 segments
    (≈ 1 % more than the default bake's 3.5 % at 480 px, docs/conventions.md).
    The Phong lobe misses by ≈ 29 % (the issue: 30 %); GGX must be five times closer.
    """
    from prtusd import reference
    from prtusd.bake import pipeline
    from prtusd.bake import settings as bake
    from prtusd.testing import metalball

    stage = metalball.metal_ball(tmp_path / "ball.usda", 0.4, segments=32, rings=16)
    frames = {}
    for seed in (0, 1):
        baked = tmp_path / f"baked{seed}.usda"
        pipeline.bake_stage(str(stage), str(baked), bake.BakeSettings.fixed(
            resolution=64, samples=64, bands=5, precision="half", seed=seed, jobs=2, time=None))
        for lobe in ("ggx", "phong") if seed == 0 else ("ggx",):
            settings = RenderSettings(width=96, height=54, method="tpfl", lobe=lobe, background="black")
            with Renderer(str(baked), settings, gl=gl) as r:
                frames[seed, lobe] = r.render(aovs=("color",)).color
    ref = reference.render(str(stage), reference.ReferenceSettings(width=96, spp=128, background="black", jobs=2))
    mask = metalball.ball_mask(stage, 96, 54)
    assert mask.sum() > 500
    seed_noise = metalball.ball_error(frames[0, "ggx"], frames[1, "ggx"], mask)[0] / math.sqrt(2)
    assert seed_noise < 0.015
    _, ggx_err = metalball.ball_error(frames[0, "ggx"], ref.color, mask, ref.stderr)
    _, phong_err = metalball.ball_error(frames[0, "phong"], ref.color, mask, ref.stderr)
    assert ggx_err < 0.06, ggx_err
    assert ggx_err < 0.2 * phong_err, (ggx_err, phong_err)


def test_clearcoat_is_read(tmp_path, recorder):
    """clearcoat and clearcoatRoughness are read from UsdPreviewSurface (no warning), defaults 0 and 0.01."""
    from pxr import Sdf, Usd

    from prtusd.testing import stages as stagegen
    from prtusd.usd.stage import read_scene

    stage_path = stagegen.sphere_over_plane(tmp_path / "coat.usda", segments=8, rings=4)
    stage = Usd.Stage.Open(str(stage_path))
    shader = stage.GetPrimAtPath("/World/Looks/SphereMat/PreviewSurface")
    shader.CreateAttribute("inputs:clearcoat", Sdf.ValueTypeNames.Float).Set(0.8)
    shader.CreateAttribute("inputs:clearcoatRoughness", Sdf.ValueTypeNames.Float).Set(0.25)
    scene = read_scene(stage, report=recorder)
    assert not [w for w in recorder.warnings if "clearcoat" in w]
    mats = {m.path.rsplit("/", 1)[-1]: m for m in scene.materials if m.path}
    assert mats["SphereMat"].clearcoat == pytest.approx(0.8) and mats["SphereMat"].clearcoat_roughness == 0.25
    assert mats["FloorMat"].clearcoat == 0.0 and mats["FloorMat"].clearcoat_roughness == pytest.approx(0.01)
    assert brdf.clearcoat(mats["SphereMat"]) == pytest.approx((0.8, 0.25, 0.04))


COATED = {
    "coat-on-metal": Material(path=None, diffuse_color=np.array([0.95, 0.7, 0.4]), roughness=0.6, metallic=1.0,
                              clearcoat=1.0, clearcoat_roughness=0.1),
    "coat-on-dielectric": Material(path=None, diffuse_color=np.array([0.6, 0.1, 0.1]), roughness=0.8, ior=1.7,
                                   clearcoat=0.6, clearcoat_roughness=0.3),
}


@pytest.mark.parametrize("name", list(COATED))
@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_glsl_clearcoat_equals_the_float64_table_expression(gl, method, name):
    """The clearcoat's second lobe (rho_B += c·(F0_c ρ_A + ρ_B) at clearcoatRoughness) against
    shade_table; the bound adds the coat lobe's own absolute scale (weight × its |ρ| terms)."""
    material = COATED[name]
    L, T, n, v = random_points(seed=7 + len(name))
    out = shade_points(gl, L, T, n, v, material, method=method)
    expected = ggx_table.shade_table(L, T, n, v, material)
    weight, rough_c, f0_c = brdf.clearcoat(material)
    ca, cb = abs_lobes(n, v, rough_c, sh.bands_of(L.shape[0]))
    coat = (TP_FLOAT32 + 5 * 2.0 ** -16) * weight * (f0_c * abs_triple(L, T, ca) + abs_triple(L, T, cb))
    err = np.abs(out["lo"] - expected) / (bound(L, T, n, v, material) + coat)
    assert err.max() < 1.0, err.max()
    plain = ggx_table.shade_table(L, T, n, v, Material(**{**material.__dict__, "clearcoat": 0.0}))
    assert np.abs(expected - plain).max() > 100 * np.abs(out["lo"] - expected).max()   # the coat is seen


def _coat_layer(base, out, coat: float):
    """A layer over ``base`` setting the ball's clearcoat (1: at roughness 0.35) — what an artist's edit does."""
    from pxr import Sdf

    layer = Sdf.Layer.CreateNew(str(out))
    layer.subLayerPaths.append(base.name)
    shader = Sdf.CreatePrimInLayer(layer, "/World/Looks/SphereMat/PreviewSurface")
    shader.specifier = Sdf.SpecifierOver
    for p in ("/World", "/World/Looks", "/World/Looks/SphereMat"):
        layer.GetPrimAtPath(p).specifier = Sdf.SpecifierOver
    for name, value in (("clearcoat", coat), ("clearcoatRoughness", 0.35)):
        Sdf.AttributeSpec(shader, f"inputs:{name}", Sdf.ValueTypeNames.Float).default = value
    layer.Save()
    return out


def test_tpfl_clearcoat_matches_the_ggx_reference_on_a_coated_ball(gl, tmp_path):
    """A red dielectric ball (roughness 0.8) under a clearcoat (1, roughness 0.35) over the metal-ball scene:
    TPFL against ``prtusd reference`` (the GGX mixture with the coat's VNDF strategy) over the ball's pixels.

    A 64² × 64-ray bake (B = 5), 96 × 54 px, the reference at 96 spp, its noise
    removed. Bound 6 %: the metal ball's (above) at roughness 0.4 — the coat's 0.35 (measured: 3.0 %;
    is the sharpest lobe here). The coat must matter: the same bake rendered without (measured: 16 %)
    it misses the coated reference by over three times as much.
    """
    from prtusd import reference
    from prtusd.bake import pipeline
    from prtusd.bake import settings as bake
    from prtusd.testing import metalball

    stage = metalball.metal_ball(tmp_path / "ball.usda", 0.8, color=(0.6, 0.08, 0.05), segments=32, rings=16)
    # the stage builder's sphere is metallic 1: a layer makes it a dielectric, coated or not
    baked = tmp_path / "baked.usda"
    pipeline.bake_stage(str(stage), str(baked), bake.BakeSettings.fixed(
        resolution=64, samples=64, bands=5, precision="half", seed=0, jobs=2, time=None))
    frames = {}
    for coat in (1.0, 0.0):
        layer = _coat_layer(baked, tmp_path / f"coat{coat}.usda", coat)
        _dielectric(layer)
        settings = RenderSettings(width=96, height=54, method="tpfl", background="black")
        with Renderer(str(layer), settings, gl=gl) as r:
            frames[coat] = r.render(aovs=("color",)).color
    # tpfl-texture's per-fragment Σ_k u_k ρ_k takes the same coated ρ (float32 apart)
    with Renderer(str(layer.with_name("coat1.0.usda")), RenderSettings(width=96, height=54, method="tpfl-texture",
                                                                       background="black"), gl=gl) as r:
        np.testing.assert_allclose(r.render(aovs=("color",)).color, frames[1.0], atol=1e-5)
    ref_stage = _dielectric(_coat_layer(stage, tmp_path / "ref_coat.usda", 1.0))
    ref = reference.render(str(ref_stage), reference.ReferenceSettings(width=96, spp=96, background="black", jobs=2))
    mask = metalball.ball_mask(stage, 96, 54)
    assert mask.sum() > 500
    _, err = metalball.ball_error(frames[1.0], ref.color, mask, ref.stderr)
    _, uncoated = metalball.ball_error(frames[0.0], ref.color, mask, ref.stderr)
    assert err < 0.06, (err, uncoated)
    assert uncoated > 3.0 * err, (err, uncoated)


def _dielectric(layer_path):
    """Set the ball's metallic to 0 in the layer at ``layer_path`` (in place); returns the path."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(layer_path))
    shader = layer.GetPrimAtPath("/World/Looks/SphereMat/PreviewSurface")
    spec = shader.attributes.get("inputs:metallic") or Sdf.AttributeSpec(shader, "inputs:metallic",
                                                                         Sdf.ValueTypeNames.Float)
    spec.default = 0.0
    layer.Save()
    return layer_path

