"""Glossy PRT in the renderer: TP and TPFL against float64, closed forms and each other.

The GLSL (glsl/prt.glsl) is checked three ways: at arbitrary shading points
through the probe target (prtusd.testing.probe) against
prtusd.shmath.brdf.shade_reference; on whole frames of small stages (closed forms:
a white furnace, a rough lobe against the diffuse result, rotations); and
TP against TPFL, fragment against vertex. Stages come from prtusd.testing.stages
and prtusd.testing.synthetic (transfer textures from closed forms), so these
tests do not depend on the bake. Every GL test runs in one headless EGL
context and asserts GL records no error. Every test here renders the
Phong lobe (``lobe="phong"``: the closed forms are the cosⁿ lobe's);
tests/test_glossy_ggx.py checks the GGX lobe the renderer defaults to.

Tolerances
----------
- GLSL_SH: sh_eval in float32 is within 1e-5 of prtusd.shmath.sh.eval_basis
  (tests/test_render_shaders.py), so ρ is within 1e-5 relative to its
  coefficients' magnitude.
- TP_FLOAT32 = GLSL_SH + 256·2⁻²⁴: a glossy value is a float32 sum over the
  238 unique tripling entries of B = 5 (six products each; the dense loop
  nests three sums of 25, TPFL sums 3·k⌈k/4⌉ dot products in runs of 25),
  each rounding at most 2⁻²⁴ relative; 256 terms' worth of rounding bounds
  the accumulation. It is relative to the *absolute* triple product
  Σ|C_ijk||L_i||T_j||ρ_k| (plus Σ|L_i T_i|/π for the diffuse part), the
  scale the rounding acts on, not to the (possibly cancelling) result.
- TP_VS_TPFL = n·2⁻²⁴ with n = 1,158, the number of products Σ_ijk C_ijk L_i T_j ρ_k sums
  for B = 5 (the sparse tripling list), relative to the absolute triple product
  S = Σ|C_ijk||L_i||T_j||ρ_k|: the bound on |TP − TPFL| on a frame. TP and TPFL are
  algebraically equal; both read the same float32 T (one fetch) and ρ (prt_lobe) and share
  the diffuse and Fresnel code, so frames differ only by the rounding of
  G = Σ C L T ρ. A float32 chain of m roundings errs by at most γ_m·Σ|terms|
  (γ_m = m·2⁻²⁴/(1 − m·2⁻²⁴)). TP: L_i and w rounded to float32 (2), 6 products per
  unique entry summed (≤ 6), 238 entries into one accumulator (≤ 238). TPFL:
  M_jk = Σ_i C_ijk L_i in float64, rounded once to float32 (1); Tᵀ M ρ per channel: 7
  vec4 dots of 4 (≤ 11) per row, 25 rows (≤ 25). ρ evaluated twice by two programs
  (≤ 20 each), the combine with F ≤ 1 and the MSAA resolve (≤ 4). The chains total
  ≈ 330 ≤ 1,158, and TPFL's Σ|T||M||ρ| ≤ S, so |TP − TPFL| ≤ γ_1158·S per shading
  point; per-vertex interpolation and the resolve are convex combinations of such
  points, so a frame differs by at most TP_VS_TPFL·max S over the scene's surface.
  (The worst case: rounding errors add up as ≈ √m·2⁻²⁴ in practice.)
- Band limit (white furnace): with a constant dome L, T the clamped cosine
  about n and r = n, Σ C L T ρ = L·S_B with S_B = Σ_{l<B} c_l z_l (c, z the
  zonal coefficients of the clamped cosine and of the lobe); S_∞ = 1 is the
  lobe's normalization, so e_B = |1 − S_B| is the band-limit error, stated
  from the spectra: at B = 5, 3.1 % for a mirror (roughness 0), 2.6 % at
  roughness 0.4, 0.26 % at 0.7 and exactly 0 at roughness 1.
- Rough lobe against diffuse: Σ C L T ρ − Σ L T/π = ∫ P_B L · P_B T ·
  (P_B ρ − 1/π) dω exactly (products of truncated expansions), so the
  difference is bounded by ∫ |P_B L||P_B T||P_B ρ − 1/π| dω, computed by
  quadrature (≈ 10 % of the diffuse value for the sky at B = 5; the actual
  difference is ≈ 2 %).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.glossy import symmetric_tripling
from prtusd.render.methods import GLOSSY_METHODS
from prtusd.shmath import brdf, sh, triple
from prtusd.shmath import zonal as zonal_m
from prtusd.testing import meshes, synthetic
from prtusd.testing.probe import shade_points
from prtusd.tools import metrics
from prtusd.usd.material import Material

BANDS = 5
K = BANDS * BANDS
GLSL_SH = 1e-5
TP_FLOAT32 = GLSL_SH + 256 * 2.0 ** -24
TP_VS_TPFL = len(triple.tripling(BANDS).value) * 2.0 ** -24    # 1,158 products (module docs)
FLOAT32_FRAME = 1e-4            # relative: a frame's float32 shading against itself rotated (module docs)


pytestmark = pytest.mark.usefixtures("no_gl_error")


def render(stage, gl, time=None, **kw):
    """(frame, {path: prim id}, renderer stats, light SH) of one frame."""
    with Renderer(stage, RenderSettings(**{"lobe": "phong", **kw}), gl=gl) as r:
        frame = r.render(time)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
        light = r.delegate.light_sh.copy()
    return frame, ids, light


def interior(frame, prim_id):
    """Pixels fully covered by ``prim_id``."""
    return (frame.aovs["primId"][..., 0] == prim_id) & (frame.color[..., 3] == 1.0)


def assert_within(error, bound, what="error"):
    """Every |error| below its (broadcast) bound; the message gives the worst ratio."""
    error, bound = np.broadcast_arrays(np.abs(error), bound)
    ratio = (error / bound).max()
    assert ratio < 1.0, f"{what}: {ratio:.3g} of the bound (max {error.max():.3g})"


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def abs_triple(L, T, rho):
    """Σ|C_ijk||L_i||T_j||ρ_k| per point and channel: the scale float32 rounding acts on."""
    t = triple.tripling(sh.bands_of(L.shape[0]))
    pair = np.abs(T[:, t.j] * rho[:, t.k])
    return pair @ (np.abs(t.value)[:, None] * np.abs(L[t.i]))


def top_down(builder, *, material: dict, dome: dict, orthographic: bool = True, half_size: float = 2.0,
             height: float = 3.0, focal_length: float = 12.0, aperture: float = 20.0):
    """A 2-triangle floor seen straight down (−Y), square image; returns the saved stage."""
    from pxr import UsdGeom

    mat = builder.material("FloorMat", **material)
    builder.mesh("Floor", meshes.plane(half_size), material=mat)
    builder.dome(**dome)
    cam = builder.camera(eye=[0.0, height, 0.0], target=[0.0, 0.0, 0.0], up=[0.0, 0.0, -1.0],
                         focal_length=focal_length, aperture=(aperture, aperture))
    if orthographic:
        UsdGeom.Camera(builder.stage.GetPrimAtPath(cam)).CreateProjectionAttr("orthographic")
    return builder.save()


# ------------------------------------------------------------------ the shading code at points

MATERIALS = {
    "dielectric-0.4": Material(path=None, diffuse_color=np.array([0.6, 0.4, 0.2]), roughness=0.4),
    "metal-0.3": Material(path=None, diffuse_color=np.array([0.9, 0.7, 0.3]), roughness=0.3, metallic=1.0),
    "half-metal-0.7": Material(path=None, diffuse_color=np.array([0.2, 0.5, 0.8]), roughness=0.7, metallic=0.5,
                               ior=1.8),
    "specular-workflow": Material(path=None, diffuse_color=np.array([0.3, 0.3, 0.3]), roughness=0.5,
                                  metallic=0.9, use_specular_workflow=True,
                                  specular_color=np.array([0.1, 0.2, 0.05])),
    "mirror": Material(path=None, diffuse_color=np.array([0.8, 0.8, 0.8]), roughness=0.0, metallic=1.0),
    "roughest": Material(path=None, diffuse_color=np.array([0.5, 0.5, 0.5]), roughness=1.0, metallic=0.2),
}


def random_points(seed: int, n: int = 200, bands: int = BANDS):
    """Band-limited random light (RGB), transfer, normals and view vectors on the normal's side."""
    rng = np.random.default_rng(seed)
    k = bands * bands
    L = rng.normal(size=(k, 3)) / (1.0 + np.repeat(np.arange(bands), 2 * np.arange(bands) + 1))[:, None]
    L[0] += 4.0
    T = rng.normal(size=(n, k)) * 0.4
    normals = unit(rng.normal(size=(n, 3)))
    views = unit(rng.normal(size=(n, 3)))
    views *= np.sign(np.sum(normals * views, axis=1, keepdims=True))
    return L, T, normals, views


def expected_error(L, T, normals, views, material, window="none"):
    """TP_FLOAT32 times the absolute scale of each point's Lo (module docs)."""
    rho = brdf.lobe_sh(material, brdf.reflect(views, normals), sh.bands_of(L.shape[0]),
                       None if window == "none" else window)
    F = brdf.schlick(brdf.fresnel_f0(material), np.sum(normals * views, axis=1))
    diffuse_scale = np.abs(T) @ np.abs(L) / math.pi
    return TP_FLOAT32 * (np.abs(F) * abs_triple(L, T, rho) + diffuse_scale) + 1e-7


@pytest.mark.parametrize("name", list(MATERIALS))
@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_glsl_shading_equals_the_float64_reference(gl, method, name):
    """Lo, its diffuse sum and its triple product equal brdf.shade_reference / sh.triple_product."""
    material = MATERIALS[name]
    L, T, n, v = random_points(seed=len(name))
    out = shade_points(gl, L, T, n, v, material, lobe="phong", method=method)
    bound = expected_error(L, T, n, v, material)
    assert_within((out["lo"] - brdf.shade_reference(L, T, n, v, material)), bound)
    rho = brdf.lobe_sh(material, brdf.reflect(v, n), BANDS)
    glossy_bound = TP_FLOAT32 * abs_triple(L, T, rho) + 1e-7
    assert_within((out["glossy"] - triple.triple_product(L, T, rho)), glossy_bound)
    assert_within((out["diffuse"] - T @ L / math.pi),
                                 TP_FLOAT32 * np.abs(T) @ np.abs(L) / math.pi + 1e-7)
    assert np.all(np.isfinite(out["lo"]))


@pytest.mark.parametrize("bands", [1, 2, 3, 8])
@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_other_band_counts(gl, method, bands):
    """Every band count the renderer accepts (1 … 8): the tripling list and the TPFL block sizes follow B.

    TP_FLOAT32 holds at B = 8 too: its 2,300 unique entries sum in float32 with a rounding that stays
    near √n·2⁻²⁴ in practice (the worst case n·2⁻²⁴ would be 1.4e-4).
    """
    material = MATERIALS["dielectric-0.4"]
    L, T, n, v = random_points(seed=bands, n=64, bands=bands)
    out = shade_points(gl, L, T, n, v, material, lobe="phong", method=method)
    assert_within(out["lo"] - brdf.shade_reference(L, T, n, v, material), expected_error(L, T, n, v, material))


def test_dense_loop_gives_the_sparse_result(gl):
    material = MATERIALS["dielectric-0.4"]
    L, T, n, v = random_points(seed=7, n=64)
    dense = shade_points(gl, L, T, n, v, material, lobe="phong", method="tp", tp_variant="dense")
    assert_within((dense["lo"] - brdf.shade_reference(L, T, n, v, material)),
                                 expected_error(L, T, n, v, material))


@pytest.mark.parametrize("window", ["hann", "lanczos"])
def test_windowed_lobe_reaches_the_shader(gl, window):
    material = MATERIALS["mirror"]
    L, T, n, v = random_points(seed=11, n=64)
    out = shade_points(gl, L, T, n, v, material, lobe="phong", method="tpfl", lobe_window=window)
    ref = brdf.shade_reference(L, T, n, v, material, window=window)
    assert_within((out["lo"] - ref), expected_error(L, T, n, v, material, window))
    plain = brdf.shade_reference(L, T, n, v, material)
    assert np.abs(ref - plain).max() > 100 * expected_error(L, T, n, v, material).max()   # the window acts


def test_symmetric_tripling_list_sums_every_ordered_entry():
    """The unique entries with weight C·p/6 reproduce the full sparse sum (float64)."""
    abc, w = symmetric_tripling(BANDS)
    assert abc.shape == (238, 3) and np.all(abc[:, 0] <= abc[:, 1]) and np.all(abc[:, 1] <= abc[:, 2])
    rng = np.random.default_rng(3)
    L, T, rho = rng.normal(size=(K, 3)), rng.normal(size=K), rng.normal(size=K)
    a, b, c = abc.T
    six = (L[a] * (T[b] * rho[c] + T[c] * rho[b])[:, None] + L[b] * (T[a] * rho[c] + T[c] * rho[a])[:, None]
           + L[c] * (T[a] * rho[b] + T[b] * rho[a])[:, None])
    np.testing.assert_allclose((w[:, None] * six).sum(0), triple.triple_product(L, T, rho), rtol=1e-12)


# ------------------------------------------------------------------ closed forms on frames

@pytest.mark.parametrize("roughness", [0.0, 0.4, 1.0])
@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_white_furnace(gl, stage_builder, stage_dir, method, roughness):
    """Constant dome L, unoccluded floor, F = 1 (metallic 1, albedo 1), v = n: Lo = L·S_B, |Lo − L| ≤ e_B·L."""
    L = np.array([0.7, 1.1, 1.6])
    stage = top_down(stage_builder("furnace.usda"),
                     material=dict(diffuse_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=roughness),
                     dome=dict(color=L.tolist()))
    baked = synthetic.write_overlay(stage, stage_dir / "furnace_baked.usda", {"/World/Floor": synthetic.unshadowed(5)},
                                    bands=BANDS, resolution=8)
    frame, ids, _ = render(baked, gl, width=16, height=16, method=method, msaa=1)
    floor = interior(frame, ids["/World/Floor"])
    assert floor.all()                                  # the floor fills the orthographic view
    zonal = zonal_m.clamped_cosine_zonal(BANDS) * zonal_m.cosine_power_zonal(zonal_m.roughness_to_exponent(roughness), BANDS)
    s_b = zonal.sum()
    e_b = abs(1.0 - s_b)
    assert e_b <= {0.0: 0.032, 0.4: 0.026, 1.0: 1e-12}[roughness]   # the band-limit errors of the module docs
    got = frame.color[floor][:, :3]
    scale = L * np.abs(zonal).sum()                     # Σ|C L T ρ| reduces to L Σ|c_l z_l| here
    assert_within((got - L * s_b), TP_FLOAT32 * scale + 1e-7)
    assert_within((got - L), e_b * L + TP_FLOAT32 * scale + 1e-7)


@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_roughest_lobe_at_normal_view_approaches_diffuse(gl, stage_builder, sky_exr, method):
    """Roughness 1 (ρ = 1/π over r's hemisphere), F = 1, v = n: the glossy frame is diffuse, within the bound."""
    material = dict(diffuse_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=1.0)
    stage = top_down(stage_builder("rough.usda"), material=material, dome=dict(texture=sky_exr))
    glossy, ids, L = render(stage, gl, width=16, height=16, method=method, msaa=1)
    diffuse, _, _ = render(stage, gl, width=16, height=16, method="diffuse", msaa=1)
    floor = interior(glossy, ids["/World/Floor"])
    assert floor.all()
    n = np.array([[0.0, 1.0, 0.0]])
    T = zonal_m.rotate_zonal(zonal_m.clamped_cosine_zonal(BANDS), n)[0]
    rho = zonal_m.rotate_zonal(zonal_m.cosine_power_zonal(0.0, BANDS), n)[0]
    dirs, w = sh.quadrature(6 * BANDS)
    Y = sh.eval_basis(dirs, BANDS)
    bound = (np.abs(Y @ L) * (np.abs(Y @ T) * np.abs(Y @ rho - 1.0 / math.pi) * w)[:, None]).sum(0)
    d = diffuse.color[floor][:, :3]
    g = glossy.color[floor][:, :3]
    np.testing.assert_allclose(d, np.broadcast_to(T @ L / math.pi, d.shape), rtol=TP_FLOAT32)
    assert np.all(np.abs(g - d) <= bound + TP_FLOAT32 * np.abs(d))
    assert np.all(bound < 0.12 * d)                     # the stated ≈ 10 %: the bound says something
    assert np.abs(g - d).max() > 1e-3 * d.max()        # and the two frames are computed differently


@pytest.mark.parametrize("shading", ["fragment", "vertex"])
@pytest.mark.parametrize("roughness", [0.0, 1.0])
def test_extreme_roughness_renders_finite(gl, stage_dir, roughness, shading):
    """Roughness 0 (exponent 1e6, the mirror limit) and 1 (exponent 0) give finite, bounded frames."""
    stage = synthetic.glossy_figure2(stage_dir, resolution=16, order=24, sphere_roughness=roughness,
                                     floor_roughness=roughness)
    frame, _, L = render(stage, gl, width=48, method="tpfl", shading=shading)
    rgb = frame.color[..., :3]
    assert np.all(np.isfinite(rgb))
    # |Lo| ≤ Σ_i |L_i|·max|T|·max|ρ|·Σ|C| is far above this; a blow-up (inf, 1e30) is what is excluded.
    assert np.abs(rgb).max() < 10.0 * np.abs(L).sum()


@pytest.mark.parametrize("roughness", [0.0, 0.2, 0.4])
@pytest.mark.parametrize("window", ["hann", "lanczos"])
def test_windowing_reduces_the_negative_lobe(window, roughness):
    """Measured on the band-limited lobe itself: its most negative value and its negative mass shrink.

    Numbers (B = 5, roughness 0 / 0.4): unwindowed min −0.30 / −0.26, negative mass 50 % / 46 % of the
    positive; Hann −0.031 / −0.027, 8 % / 7 %; Lanczos −0.059 / −0.049, 15 % / 12 %. (For an already smooth
    lobe, roughness ≥ 0.8, a window does not help: its negative mass is under 1 % either way.)
    """
    dirs, w = sh.quadrature(80)
    Y = sh.eval_basis(dirs, BANDS)
    e = zonal_m.roughness_to_exponent(roughness)
    axis = np.array([[0.0, 0.0, 1.0]])

    def measure(kind):
        f = Y @ zonal_m.rotate_zonal(zonal_m.cosine_power_zonal(e, BANDS) * zonal_m.window(BANDS, kind), axis)[0]
        return f.min(), (np.maximum(-f, 0) * w).sum() / (np.maximum(f, 0) * w).sum()

    plain_min, plain_share = measure("none")
    min_, share = measure(window)
    assert plain_min < -0.2 and min_ > 0.25 * plain_min
    assert share < 0.35 * plain_share


# ------------------------------------------------------------------ frames: rotation, methods, shading

def test_rotating_the_dome_rotates_the_highlight(gl, stage_builder, stage_dir):
    """A dome turned 90° about the floor's normal turns the frame of a top-down camera by 90° (exactly).

    The floor is unoccluded (one transfer everywhere) and the camera looks straight down its normal
    through the origin with a square, centred frustum and msaa 1, so a rotation R about +Y of the light
    maps the radiance field on the floor, hence the image, by the pixel permutation np.rot90. Which
    quarter turn is predicted by projecting a world point P and R·P. Time-sampled rotation: the second
    frame re-projects the light (and rebuilds the TPFL matrices) in the same renderer.
    """
    from pxr import UsdGeom

    sky = meshes.write_latlong_exr(stage_dir / "sun60.exr", meshes.sky_image(
        32, 64, sun_dir=(np.cos(np.radians(60)), np.sin(np.radians(60)), 0.0), sun_radiance=40.0, sun_angle_deg=8))
    b = stage_builder("turn.usda")
    top_down(b, material=dict(diffuse_color=(0.9, 0.9, 0.9), metallic=1.0, roughness=0.3), dome=dict(texture=sky),
             orthographic=False, half_size=20.0, height=2.0)
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath("/World/DomeLight")).AddRotateYOp()
    op.Set(0.0, 0.0)
    op.Set(90.0, 1.0)
    stage = b.save()
    for method in GLOSSY_METHODS:
        with Renderer(stage, RenderSettings(width=48, height=48, method=method, msaa=1, lobe="phong"), gl=gl) as r:
            before = r.render(0.0)
            after = r.render(1.0)
            assert r.delegate.stats.mesh_uploads == 1
            assert r.delegate.stats.tpfl_updates == (2 if method in ("tpfl", "tpfl-texture") else 0)
        a, c = before.color[..., :3], after.color[..., :3]
        R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])   # rotateY(90°)
        P = np.array([[0.8, 0.0, 0.3]])
        p0, p1 = (np.floor(before.view.project(q)[0]).astype(int) for q in (P, P @ R.T))
        index = np.arange(48 * 48).reshape(48, 48)
        turns = [t for t in range(4) if np.rot90(index, t)[p1[1], p1[0]] == index[p0[1], p0[0]]]
        assert len(turns) == 1
        expected = np.rot90(a, turns[0])
        np.testing.assert_allclose(c, expected, atol=FLOAT32_FRAME * a.max())
        assert np.abs(c - a).max() > 0.2 * a.max()      # the highlight did move
        peak = [np.unravel_index(np.argmax(x.sum(-1)), x.shape[:2]) for x in (a, c)]
        centre = np.array([23.5, 23.5])
        d0, d1 = peak[0] - centre, peak[1] - centre
        assert np.linalg.norm(d0) > 4                     # off centre, so the turn is visible
        angle = np.degrees(np.arccos(np.dot(d0, d1) / (np.linalg.norm(d0) * np.linalg.norm(d1))))
        assert abs(angle - 90.0) < 1.0


@pytest.fixture(scope="module")
def figure2(tmp_path_factory):
    return synthetic.glossy_figure2(tmp_path_factory.mktemp("figure2"), resolution=48, order=48)


def surface_abs_triple(stage_path, light, eye) -> np.ndarray:
    """(3,) max over the stage's surface of S = Σ|C||L||T||ρ| (module docs, TP_VS_TPFL), per channel.

    Floor: every texel of its transfer texture (what the shader fetches; a bilinear fetch is a
    convex combination of texels and S is convex in T) at the texel centre's surface point and
    reflection direction. Sphere (unbaked): the unshadowed transfer c(n) at 8,192 quadrature
    directions on it, the normal turned to the viewer. ρ from each prim's material.
    """
    from prtusd.store import textures
    from prtusd.usd import schema
    from prtusd.usd.stage import open_stage, read_scene

    stage = open_stage(stage_path)
    scene = read_scene(stage)
    worst = np.zeros(3)
    for mesh in scene.meshes:
        material = scene.materials[mesh.face_material[0]]
        rec = schema.read_transfer(stage.GetPrimAtPath(mesh.path))
        if rec is not None and rec.file:
            data = textures.read_sh_texture(rec.file).data
            pos, nrm, _ = synthetic.rasterize_uv(np.asarray(mesh.primvars[rec.uv_primvar]), mesh.triangles,
                                                 mesh.corner_points, mesh.normals.astype(np.float64), data.shape[0])
            points, normals = pos.reshape(-1, 3), nrm.reshape(-1, 3)
            T = data.reshape(len(points), -1).astype(np.float64)
        else:
            centre = mesh.points.mean(axis=0)
            radius = np.linalg.norm(mesh.points - centre, axis=1).max()
            dirs, _ = sh.quadrature(64)
            points, normals = centre + radius * dirs, dirs
            T = None
        views = unit(eye - points)
        normals = normals * np.sign(np.sum(normals * views, axis=1, keepdims=True))
        if T is None:
            T = zonal_m.unshadowed_transfer(normals, BANDS).astype(np.float64)
        rho = brdf.lobe_sh(material, brdf.reflect(views, normals), BANDS)
        worst = np.maximum(worst, abs_triple(light, T, rho).max(axis=0))
    return worst


@pytest.mark.parametrize("shading", ["fragment", "vertex"])
def test_tp_and_tpfl_give_the_same_frame(gl, figure2, shading, monkeypatch):
    """Every pixel within TP_VS_TPFL·max S (module docs) of the other method's; a sign slip on one light
    coefficient of TPFL's M (the last, band 4: the smallest effect of any) lies far outside.

    Measured (llvmpipe): max |TP − TPFL| 1.3e-6 per fragment, 5.4e-6 per vertex, against a bound of
    2.3e-4 (max S ≈ 3.4, the frame's peak 1.34); the sign slip moves pixels by 1.2e-2.
    """
    import prtusd.render.primlight as primlight

    tp, _, light = render(figure2, gl, width=96, method="tp", shading=shading)
    tpfl, _, _ = render(figure2, gl, width=96, method="tpfl", shading=shading)
    bound = TP_VS_TPFL * surface_abs_triple(figure2, light, np.asarray(tp.view.eye, np.float64))
    assert np.all(bound < 1e-3 * tp.color[..., :3].max())          # the bound is tight: 1e-3 of the peak
    assert_within(tpfl.color[..., :3] - tp.color[..., :3], bound, "TP − TPFL")

    honest = primlight.tpfl_blocks_bytes       # the matrices every drawn prim reads (one per rotation)

    def one_sign_wrong(L, stride=None):
        L = np.array(L, dtype=np.float64)
        L[:, -1] *= -1.0
        return honest(L, stride)

    monkeypatch.setattr(primlight, "tpfl_blocks_bytes", one_sign_wrong)
    wrong, _, _ = render(figure2, gl, width=96, method="tpfl", shading=shading)
    assert np.abs(wrong.color[..., :3] - tp.color[..., :3]).max() > 10 * bound.max()


def test_glossy_frame_is_not_the_diffuse_one(gl, figure2):
    glossy, ids, _ = render(figure2, gl, width=96, method="tpfl")
    diffuse, _, _ = render(figure2, gl, width=96, method="diffuse")
    sphere = interior(glossy, ids["/World/Sphere"])
    err = metrics.relative_rmse(glossy.color[sphere][:, None, :3], diffuse.color[sphere][:, None, :3])
    assert err > 0.2, f"a metallic sphere should look nothing like a Lambertian one, got {err:.3f}"


def test_vertex_shading_loses_the_glossy_shadow(gl, figure2):
    """The paper's Figure 2: on the 2-triangle floor per-vertex TP/TPFL interpolates four corners.

    The metallic floor mirrors the sphere: at the floor point whose reflection direction aims at the
    sphere's centre, the lobe looks into the sphere's occlusion held in the transfer texture (PRT has
    no inter-reflection at 0 bounces, so the mirror image is dark). The corners see no sphere there.
    """
    fragment, ids, _ = render(figure2, gl, width=96, method="tpfl")
    vertex, _, _ = render(figure2, gl, width=96, method="tpfl", shading="vertex")
    floor = interior(fragment, ids["/World/Floor"])
    err = metrics.relative_rmse(vertex.color[floor][:, None, :3], fragment.color[floor][:, None, :3])
    assert err > 0.05, f"vertex shading should be measurably worse on the floor, got {err:.4f}"
    mirrored_eye = fragment.view.eye * np.array([1.0, -1.0, 1.0])
    centre = np.array([0.0, 1.0, 0.0])
    t = -mirrored_eye[1] / (centre[1] - mirrored_eye[1])
    hole = mirrored_eye + t * (centre - mirrored_eye)                 # on the floor, y = 0
    px, py = (int(c) for c in fragment.view.project(hole[None])[0])
    assert fragment.aovs["primId"][py, px, 0] == ids["/World/Floor"]
    assert fragment.color[py, px, :3].sum() < 0.8 * vertex.color[py, px, :3].sum()


def test_render_command_accepts_tp_and_tpfl(tmp_path, figure2):
    from click.testing import CliRunner

    from prtusd.cli import main
    from prtusd.store.images import read_image

    runner = CliRunner()
    for method in GLOSSY_METHODS:
        for shading in ("fragment", "vertex"):
            out = tmp_path / f"{method}_{shading}.exr"
            res = runner.invoke(main, ["render", str(figure2), "-o", str(out), "--width", "24", "--method", method,
                                       "--shading", shading])
            assert res.exit_code == 0, res.output
            assert np.all(np.isfinite(read_image(out)))
