"""One-bounce inter-reflections in the renderer (``--bounces 1``) and T1 staleness in inspect/check.

Three layers, as for the glossy renderer (tests/test_glossy.py):

- the GLSL of ``prt_shade_bounce`` at arbitrary points through the probe
  target against the float64 :func:`prtusd.shmath.brdf.shade_indirect`
  plus :func:`prtusd.shmath.brdf.shade_reference` (every method);
- closed forms on frames of hand-made stages (:mod:`prtusd.testing.synthetic`:
  T1 = 0 gives the 0-bounce frame bit for bit; a constant indirect radiance
  E gives ``s·(1 + E)·K``);
- real bakes (``bake_stage(..., bounces=1)``) against the one-bounce
  Monte Carlo reference, the light scale, fragment and vertex shading,
  missing T1, and staleness after edits of the light and the materials.

Tolerances
----------
- PROBE_FLOAT32 = GLSL_SH + 256·2⁻²⁴ (tests/test_glossy.py's TP_FLOAT32):
  float32 sums of at most 238 triple-product entries or 25 T1·ρ products,
  each rounding 2⁻²⁴ relative, ρ from sh_eval within 1e-5; relative to the
  *absolute* scale of each term (Σ|C||L||T||ρ|, Σ|T1||ρ|, |T1_00|), not to
  the possibly cancelling result.
- HALF_T1 = 2⁻¹¹·4: RGBA16F rounds every coefficient by 2⁻¹¹ relative; the
  closed forms sum a few of them.
- Against the reference (sphere 0.25 above a 2-triangle floor, albedo 0.85,
  constant dome, bake B = 3, 32², 64 rays; reference 64 spp): errors are
  relative RMSE over 4×4-pixel block means of pixels fully on geometry
  (block means cut the reference's noise by 4 and keep PRT's bias).
  Measured: the 0-bounce frame is 7–9 % off the one-bounce reference
  (the missing bounce), the 1-bounce frame 1.1–1.3 %, of which the
  reference's own noise (its stderr over the blocks) is 1.0–1.1 %. Asserted:
  e1 < CLOSER·e0 with CLOSER = 0.3, e0 > BOUNCE_MATTERS = 0.04, and
  e1 ≤ √(noise² + PRT_BIAS²) with PRT_BIAS = 0.03 ("within a few percent").
- Light scale: a frame is float32 arithmetic linear in the scale; doubling it
  doubles every pixel to SCALE_FLOAT32 = 1e-5 relative of the frame's peak.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.methods import METHOD_NAMES
from prtusd.shmath import brdf, zonal
from prtusd.shmath import brdf as brdf_m
from prtusd.shmath import triple as triple_m
from prtusd.store.images import read_image
from prtusd.testing import meshes, synthetic
from prtusd.testing import stages as stagegen
from prtusd.testing.probe import shade_points
from prtusd.tools import check, inspect_table, inspection
from prtusd.usd import schema
from prtusd.usd.material import Material

BANDS = 3
K = BANDS * BANDS
GLSL_SH = 1e-5
PROBE_FLOAT32 = GLSL_SH + 256 * 2.0 ** -24
FLOAT32 = 1e-5
HALF_T1 = 2.0 ** -11 * 4
CLOSER = 0.3
BOUNCE_MATTERS = 0.04
PRT_BIAS = 0.03
SCALE_FLOAT32 = 1e-5
METHODS = METHOD_NAMES
SPHERE, FLOOR, DOME = "/World/Sphere", "/World/Floor", "/World/DomeLight"


pytestmark = pytest.mark.usefixtures("no_gl_error")


def render(stage, gl, report=None, **kw):
    """(frame, {path: prim id}, texture bytes) of one frame; the cosⁿ lobe of the float64 model
    (:mod:`prtusd.shmath.brdf`) unless ``lobe`` says otherwise."""
    with Renderer(stage, RenderSettings(**{"lobe": "phong", **kw}), report, gl=gl) as r:
        frame = r.render()
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
        nbytes = r.delegate.texture_bytes
    return frame, ids, nbytes


def interior(frame, prim_id=None):
    """Pixels fully covered by geometry (``prim_id``'s when given)."""
    full = frame.color[..., 3] == 1.0
    return full if prim_id is None else full & (frame.aovs["primId"][..., 0] == prim_id)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def edit(path: Path, fn) -> None:
    """Author ``fn(stage)`` on the root layer of ``path`` (an overlay) and save."""
    stage = Usd.Stage.Open(str(path))
    fn(stage)
    stage.GetRootLayer().Save()


def copy_overlay(overlay: Path, name: str) -> Path:
    """A second overlay beside ``overlay`` (same sublayer, same textures and bake record)."""
    out = overlay.with_name(name)
    shutil.copy(overlay, out)
    return out


def baked_sphere(folder: Path, *, environment=None, samples: int = 64) -> Path:
    """The accuracy scene: a sphere 0.25 above a 2-triangle floor, baked with T1 (B = 3, 32²)."""
    src = stagegen.sphere_over_plane(folder / "scene.usda", radius=0.5, height=0.75, half_size=1.5,
                                     segments=24, rings=12, sphere_color=(0.85, 0.85, 0.85),
                                     floor_color=(0.85, 0.85, 0.85), roughness=0.7, environment=environment)
    out = folder / "baked.usda"
    pipeline.bake_stage(str(src), str(out), bake.BakeSettings.fixed(resolution=32, samples=samples, bands=BANDS, bounces=1,
                                                          jobs=2))
    return out


@pytest.fixture(scope="module")
def baked(tmp_path_factory) -> Path:
    """Constant dome (read-only: tests that edit make a copy_overlay)."""
    return baked_sphere(tmp_path_factory.mktemp("bounce"))


@pytest.fixture(scope="module")
def sky_baked(tmp_path_factory, sky_exr) -> Path:
    """The same scene under the textured sky (a rotation or a new texture changes its light)."""
    return baked_sphere(tmp_path_factory.mktemp("bounce_sky"), environment=sky_exr, samples=16)


# ------------------------------------------------------------------ the GLSL at points

PROBE_MATERIALS = {
    "dielectric": Material(path=None, diffuse_color=np.array([0.6, 0.4, 0.2]), roughness=0.4),
    "half-metal": Material(path=None, diffuse_color=np.array([0.2, 0.5, 0.8]), roughness=0.7, metallic=0.5,
                           ior=1.8),
    "mirror": Material(path=None, diffuse_color=np.array([0.8, 0.8, 0.8]), roughness=0.0, metallic=1.0),
}


def abs_scale(L, T, T1, n, v, material, scale, method):
    """Per point and channel, the absolute size of every term Lo sums (module docs)."""
    albedo = np.asarray(material.diffuse_color, np.float64)
    direct_diffuse = np.abs(T) @ np.abs(L) / math.pi
    indirect_dc = scale * math.sqrt(4 * math.pi) / math.pi * np.abs(T1[:, 0, :])
    if method == "diffuse":
        return albedo * (direct_diffuse + indirect_dc)
    rho = brdf.lobe_sh(material, brdf.reflect(v, n), BANDS)
    t = triple_m.tripling(BANDS)
    triple = np.abs(T[:, t.j] * rho[:, t.k]) @ (np.abs(t.value)[:, None] * np.abs(L[t.i]))
    indirect_glossy = scale * np.einsum("nk,nkc->nc", np.abs(rho), np.abs(T1))
    return direct_diffuse + indirect_dc + triple + indirect_glossy


@pytest.mark.parametrize("name", list(PROBE_MATERIALS))
@pytest.mark.parametrize("method", METHODS)
def test_glsl_one_bounce_equals_the_float64_expression(gl, method, name):
    """prt_shade_bounce + prt_combine = shade_reference + shade_indirect (scale per channel), every method."""
    material = PROBE_MATERIALS[name]
    rng = np.random.default_rng(len(name) + 7 * len(method))
    n_points = 150
    L = rng.normal(size=(K, 3)) * 0.5
    L[0] += 4.0
    T = rng.normal(size=(n_points, K)) * 0.4
    T1 = rng.normal(size=(n_points, K, 3)) * 0.3
    T1[:, 0, :] = np.abs(T1[:, 0, :])
    normals = unit(rng.normal(size=(n_points, 3)))
    views = unit(rng.normal(size=(n_points, 3)))
    views *= np.sign(np.sum(normals * views, axis=1, keepdims=True))
    scale = np.array([1.5, 0.7, 2.25])
    out = shade_points(gl, L, T, normals, views, material, method=method, interreflection=T1, light_scale=scale,
                       lobe="phong")
    model = "diffuse" if method == "diffuse" else "full"
    if method == "diffuse":
        direct = np.asarray(material.diffuse_color) / math.pi * (T @ L)
    else:
        direct = brdf.shade_reference(L, T, normals, views, material)
    indirect = brdf_m.shade_indirect(T1, normals, views, material, scale=scale, model=model)
    bound = PROBE_FLOAT32 * abs_scale(L, T, T1, normals, views, material, scale, method) + 1e-7
    err = np.abs(out["lo"] - (direct + indirect))
    assert (err / bound).max() < 1.0, f"{(err / bound).max():.3g} of the bound"
    assert np.abs(indirect).max() > 100 * bound.max()             # the bounce is far above the tolerance
    # T1 = 0 leaves the direct shading bit for bit.
    plain = shade_points(gl, L, T, normals, views, material, lobe="phong", method=method)
    zero = shade_points(gl, L, T, normals, views, material, lobe="phong", method=method,
                        interreflection=np.zeros_like(T1), light_scale=scale)
    np.testing.assert_array_equal(zero["lo"], plain["lo"])


def test_shade_indirect_closed_forms():
    """The float64 expression itself: T1 of a constant indirect radiance E gives albedo·E (diffuse) and,
    for a rough metal seen along n (F = 1), E·Σ c_l z_l — the white furnace's S_B."""
    E = np.array([0.3, 0.6, 0.9])
    n = np.array([[0.0, 0.0, 1.0]])
    t1 = synthetic.constant_indirect(E, BANDS)(np.zeros((1, 3)), n)
    albedo = np.array([0.5, 0.6, 0.3])
    lambert = Material(path=None, diffuse_color=albedo, roughness=1.0)
    np.testing.assert_allclose(brdf_m.shade_indirect(t1, n, n, lambert, model="diffuse")[0], albedo * E, rtol=1e-12)
    metal = Material(path=None, diffuse_color=np.ones(3), roughness=1.0, metallic=1.0)
    s_b = (zonal.clamped_cosine_zonal(BANDS) * zonal.cosine_power_zonal(0.0, BANDS)).sum()
    np.testing.assert_allclose(brdf_m.shade_indirect(t1, n, n, metal, scale=2.0)[0], 2.0 * E * s_b, rtol=1e-12)


# ------------------------------------------------------------------ closed forms on frames

def top_down_floor(builder, *, material: dict, dome: dict):
    """A 2-triangle floor filling an orthographic top-down view (v = n everywhere)."""
    mat = builder.material("FloorMat", **material)
    builder.mesh("Floor", meshes.plane(2.0), material=mat)
    builder.dome(**dome)
    cam = builder.camera(eye=[0.0, 3.0, 0.0], target=[0.0, 0.0, 0.0], up=[0.0, 0.0, -1.0], focal_length=12.0,
                         aperture=(20.0, 20.0))
    UsdGeom.Camera(builder.stage.GetPrimAtPath(cam)).CreateProjectionAttr("orthographic")
    return builder.save()


@pytest.mark.parametrize("precision", ["float", "half"])
@pytest.mark.parametrize("shading", ["fragment", "vertex"])
@pytest.mark.parametrize("method", METHODS)
def test_constant_indirect_radiance(gl, stage_builder, stage_dir, method, shading, precision):
    """Unoccluded floor, constant dome of radiance s = intensity·color, T1 of a constant indirect radiance E
    per unit scale: Lo = s·(1 + E)·K, K = albedo (diffuse) or S_B (metal, roughness 1, F = 1, v = n)."""
    E = np.array([0.3, 0.6, 0.9])
    color, intensity = np.array([0.7, 1.1, 1.6]), 2.0
    s = intensity * color
    if method == "diffuse":
        material = dict(diffuse_color=(0.5, 0.6, 0.3))
        K_ = np.array([0.5, 0.6, 0.3])
    else:
        material = dict(diffuse_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=1.0)
        K_ = (zonal.clamped_cosine_zonal(BANDS) * zonal.cosine_power_zonal(0.0, BANDS)).sum()
    stage = top_down_floor(stage_builder("floor.usda"), material=material,
                           dome=dict(intensity=intensity, color=color.tolist()))
    baked_floor = synthetic.write_overlay(stage, stage_dir / "floor_baked.usda", {FLOOR: synthetic.unshadowed(BANDS)},
                                          interreflections={FLOOR: synthetic.constant_indirect(E, BANDS)},
                                          bands=BANDS, resolution=8, precision=precision)
    zero, ids, _ = render(baked_floor, gl, width=16, height=16, method=method, shading=shading, msaa=1)
    one, _, _ = render(baked_floor, gl, width=16, height=16, method=method, shading=shading, msaa=1, bounces=1,
                       texture_precision=precision)
    floor = interior(one, ids[FLOOR])
    assert floor.all()
    tol = (HALF_T1 if precision == "half" else 0.0) + FLOAT32
    np.testing.assert_allclose(zero.color[floor][:, :3], np.broadcast_to(s * K_, (floor.sum(), 3)), rtol=tol)
    np.testing.assert_allclose(one.color[floor][:, :3], np.broadcast_to(s * (1 + E) * K_, (floor.sum(), 3)),
                               rtol=tol)


@pytest.fixture(scope="module")
def zero_t1_stage(tmp_path_factory):
    """A sphere over the floor, hand-baked (shadowed floor, unshadowed sphere) with T1 = 0 on both."""
    folder = tmp_path_factory.mktemp("zero_t1")
    b = stagegen.StageBuilder(folder / "zero.usda")
    b.mesh("Floor", meshes.plane(2.0), material=b.material("FloorMat", roughness=0.4, metallic=0.5))
    b.mesh("Sphere", meshes.uv_sphere(0.5, segments=16, rings=8, st=True), translate=[0.0, 1.0, 0.0],
           material=b.material("SphereMat", diffuse_color=(0.8, 0.5, 0.2), roughness=0.6))
    b.dome(intensity=1.5)
    b.camera(eye=[0.0, 2.3, 3.9], target=[0.0, 0.5, 0.0])
    src = b.save()
    transfers = {FLOOR: synthetic.sphere_occluded([0.0, 1.0, 0.0], 0.5, BANDS, order=24),
                 SPHERE: synthetic.unshadowed(BANDS)}
    zeros = {p: synthetic.no_indirect(BANDS) for p in transfers}
    return synthetic.write_overlay(src, folder / "zero_baked.usda", transfers, interreflections=zeros,
                                   bands=BANDS, resolution=16)


@pytest.mark.parametrize("shading", ["fragment", "vertex"])
@pytest.mark.parametrize("method", METHODS)
def test_zero_interreflection_texture_gives_the_zero_bounce_frame(gl, zero_t1_stage, method, shading, recorder):
    zero, _, bytes0 = render(zero_t1_stage, gl, width=48, method=method, shading=shading)
    one, _, bytes1 = render(zero_t1_stage, gl, report=recorder, width=48, method=method, shading=shading,
                            bounces=1)
    np.testing.assert_array_equal(one.color, zero.color)
    assert one.unbounced_prims == [] and not any("inter-reflection" in w for w in recorder.warnings)
    # T1 is uploaded (and only with bounces=1): one RGBA layer of T1_00 for diffuse, 3·⌈k/4⌉ for TP/TPFL.
    layers = 1 if method == "diffuse" else 3 * ((K + 3) // 4)
    assert bytes1 - bytes0 == 2 * 16 * 16 * 4 * layers * 4        # two meshes, 16², RGBA32F


def test_missing_interreflection_file_is_a_clear_error(gl, tmp_path, zero_t1_stage):
    folder = tmp_path / "copy"
    shutil.copytree(zero_t1_stage.parent, folder)
    stage = folder / zero_t1_stage.name
    next(folder.glob("*.textures/World_Floor.interreflection.exr")).unlink()
    render(stage, gl, width=16, bounces=0)                       # bounces 0 never reads T1
    with pytest.raises(PrtError, match="inter-reflection texture .* does not exist .*--bounces 0"):
        render(stage, gl, width=16, bounces=1)


# ------------------------------------------------------------------ real bakes

def block_means(image, mask, b=4):
    """Means of b×b pixel blocks lying wholly inside ``mask``: (blocks, C)."""
    h, w = mask.shape
    h2, w2 = h // b * b, w // b * b
    inside = mask[:h2, :w2].reshape(h2 // b, b, w2 // b, b).all(axis=(1, 3))
    img = np.asarray(image, np.float64)[:h2, :w2].reshape(h2 // b, b, w2 // b, b, -1).mean(axis=(1, 3))
    return img[inside]


def rel(a, b):
    return float(np.sqrt(((a - b) ** 2).sum() / (b ** 2).sum()))


@pytest.mark.parametrize("method", ["diffuse", "tpfl"])
def test_one_bounce_is_closer_to_the_one_bounce_reference(gl, baked, method):
    """The issue's acceptance: against the one-bounce Monte Carlo reference (the same material model),
    the 1-bounce frame is clearly closer than the 0-bounce frame, and within a few percent (module docs)."""
    model = "diffuse" if method == "diffuse" else "full"
    ref = reference.render(str(baked), reference.ReferenceSettings(width=96, spp=64, bounces=1, model=model,
                                                                    background="black", jobs=2))
    frames = {b: render(baked, gl, width=96, method=method, bounces=b, background="black")[0] for b in (0, 1)}
    geo = interior(frames[0]) & (ref.alpha == 1.0)
    want = block_means(ref.color, geo)
    assert len(want) > 80                                        # enough blocks to measure with
    noise = float(np.sqrt((block_means(ref.stderr ** 2, geo) / 16).sum() / (want ** 2).sum()))
    e0, e1 = (rel(block_means(frames[b].color[..., :3], geo), want) for b in (0, 1))
    assert e0 > BOUNCE_MATTERS, f"the bounce should matter here: e0 = {e0:.4f}"
    assert e1 < CLOSER * e0, f"e1 = {e1:.4f} is not clearly below e0 = {e0:.4f}"
    assert e1 <= math.hypot(noise, PRT_BIAS), f"e1 = {e1:.4f}, reference noise {noise:.4f}"
    # per pixel too (noise included), the ordering holds
    pix = [rel(frames[b].color[geo][:, :3].astype(np.float64), ref.color[geo]) for b in (0, 1)]
    assert pix[1] < pix[0]
    for f in frames.values():
        assert np.all(np.isfinite(f.color))


def dome_edit(**attrs):
    def fn(stage):
        light = UsdLux.DomeLight(stage.GetPrimAtPath(DOME))
        for name, value in attrs.items():
            {"intensity": light.CreateIntensityAttr, "exposure": light.CreateExposureAttr,
             "color": light.CreateColorAttr}[name]().Set(value)
    return fn


def t1_states(stage):
    doc = inspection.inspect_stage(stage)
    return {m["path"]: (m["state"], m["prt"]["interreflection"]["state"], m["prt"]["interreflection"]["reason"])
            for m in doc["meshes"]}, doc


@pytest.mark.parametrize("method", METHODS)
def test_light_scale_rescales_the_indirect_and_keeps_t1_fresh(gl, baked, method):
    """Intensity ×2 doubles the frame (indirect part included); exposure +1 with colour (0.5, 1, 1.5)
    scales channel c by 2·colour_c. T1 (per unit scale) stays fresh and check passes."""
    frames = {}
    for name, change, factor in (("base", {}, np.ones(3)),
                                 ("double", dict(intensity=2.0), np.full(3, 2.0)),
                                 ("tint", dict(exposure=1.0, color=Gf.Vec3f(0.5, 1.0, 1.5)),
                                  np.array([1.0, 2.0, 3.0]))):
        stage = copy_overlay(baked, f"scale_{method}_{name}.usda")
        if change:
            edit(stage, dome_edit(**change))
        frames[name] = {b: render(stage, gl, width=48, method=method, bounces=b)[0] for b in (0, 1)}, factor
        states, doc = t1_states(stage)
        assert all(s == ("fresh", "fresh", None) for s in states.values()), states
        assert doc["interreflectionCounts"] == {"fresh": 2, "stale": 0, "missing": 0}
        assert check.check_stage(stage).exit_code == 0
    base = frames["base"][0]
    geo = interior(base[0])
    indirect = base[1].color[geo][:, :3] - base[0].color[geo][:, :3]
    assert indirect.mean() > 0.02 * base[1].color[geo][:, :3].mean()    # there is indirect light to scale
    for name in ("double", "tint"):
        got, factor = frames[name]
        peak = float(base[1].color[..., :3].max()) * factor.max()
        for b in (0, 1):
            np.testing.assert_allclose(got[b].color[..., :3], base[b].color[..., :3] * factor,
                                       atol=SCALE_FLOAT32 * peak)
        got_indirect = got[1].color[geo][:, :3] - got[0].color[geo][:, :3]
        np.testing.assert_allclose(got_indirect, indirect * factor, atol=2 * SCALE_FLOAT32 * peak)


@pytest.mark.parametrize("shading", ["fragment", "vertex"])
@pytest.mark.parametrize("method", METHODS)
def test_fragment_and_vertex_shading_with_a_bounce(gl, baked, method, shading):
    """Both shadings add light with bounces=1 (finite everywhere).

    The diffuse indirect is never negative per fragment (T1_00 ≥ 0, fetched at the centroid UV). Per vertex
    it may be, by 1e-3 at a few silhouette pixels: with MSAA the interpolated corner terms are evaluated at
    the pixel centre, which may lie outside the triangle (extrapolation; the 0-bounce terms do the same).
    Measured mean added light: 4.7 % (fragment) and 2.2 % (vertex) of the 0-bounce mean for diffuse.
    """
    zero, ids, _ = render(baked, gl, width=64, method=method, shading=shading)
    one, _, _ = render(baked, gl, width=64, method=method, shading=shading, bounces=1)
    assert np.all(np.isfinite(one.color))
    geo = interior(zero)
    added = one.color[geo][:, :3] - zero.color[geo][:, :3]
    assert added.mean() > 0.01 * zero.color[geo][:, :3].mean()
    if method == "diffuse" and shading == "fragment":
        assert added.min() >= -FLOAT32 * zero.color[..., :3].max()
    sphere = interior(zero, ids[SPHERE])
    assert (one.color[sphere][:, :3] - zero.color[sphere][:, :3]).mean() > 0.0


def test_vertex_shading_loses_the_floor_bounce_under_the_sphere(gl, baked):
    """The 2-triangle floor's corners see almost none of the sphere: per vertex the bounce light under it
    is interpolated away, per fragment it is there (the transfer-texture argument, for T1)."""
    out = {}
    for shading in ("fragment", "vertex"):
        zero, ids, _ = render(baked, gl, width=96, method="diffuse", shading=shading, msaa=1)
        one, _, _ = render(baked, gl, width=96, method="diffuse", shading=shading, msaa=1, bounces=1)
        out[shading] = (one.color[..., :3] - zero.color[..., :3]).sum(-1), zero
    floor = interior(out["fragment"][1], ids[FLOOR])
    below = out["fragment"][1].view.project(np.array([[0.0, 0.0, 0.0]]))[0].astype(int)   # under the sphere
    assert floor[below[1], below[0]]
    fragment_peak = out["fragment"][0][floor].max()
    assert out["fragment"][0][below[1], below[0]] > 0.5 * fragment_peak
    assert out["vertex"][0][floor].max() < 0.5 * fragment_peak


def test_mesh_without_t1_is_reported_and_gets_no_indirect_light(gl, baked, recorder):
    stage = copy_overlay(baked, "no_floor_t1.usda")
    edit(stage, lambda st: st.GetPrimAtPath(FLOOR).GetAttribute(schema.INTERREFLECTION_FILE).Set(Sdf.AssetPath("")))
    zero, ids, _ = render(stage, gl, width=64)
    one, _, _ = render(stage, gl, report=recorder, width=64, bounces=1)
    assert one.unbounced_prims == [FLOOR]
    assert any("no inter-reflection texture" in w and FLOOR in w and SPHERE not in w for w in recorder.warnings)
    floor, sphere = interior(zero, ids[FLOOR]), interior(zero, ids[SPHERE])
    np.testing.assert_array_equal(one.color[floor], zero.color[floor])
    assert (one.color[sphere][:, :3] - zero.color[sphere][:, :3]).mean() > 0.0
    res = CliRunner().invoke(main, ["render", str(stage), "-o", str(stage.with_suffix(".exr")), "--width", "32",
                                    "--bounces", "1", "--method", "tpfl"])
    assert res.exit_code == 0, res.output
    assert f"get no indirect light (bake with --bounces 1): {FLOOR}" in res.stderr
    assert np.all(np.isfinite(read_image(stage.with_suffix(".exr"))))


# ------------------------------------------------------------------ staleness

def rotate_dome(stage):
    UsdGeom.Xformable(stage.GetPrimAtPath(DOME)).AddRotateYOp().Set(40.0)


def retexture_dome(stage):
    folder = Path(stage.GetRootLayer().realPath).parent
    sky = meshes.write_latlong_exr(folder / "other_sky.exr",
                                     meshes.sky_image(16, 32, sun_dir=(-0.6, 0.4, 0.7), sun_radiance=20.0))
    UsdLux.DomeLight(stage.GetPrimAtPath(DOME)).GetTextureFileAttr().Set(Sdf.AssetPath(str(sky)))


def recolor_floor(stage):
    shader = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/FloorMat/PreviewSurface"))
    shader.GetInput("diffuseColor").Set(Gf.Vec3f(0.2, 0.5, 0.9))


def roughen_sphere(stage):
    UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/SphereMat/PreviewSurface")).GetInput("roughness").Set(0.2)


@pytest.mark.parametrize("change, reason", [
    (rotate_dome, "the dome's texture or transform changed"),
    (retexture_dome, "the dome's texture or transform changed"),
    (recolor_floor, "a material or material binding changed"),
    (roughen_sphere, "a material or material binding changed"),
], ids=["dome-rotation", "dome-texture", "material-colour", "material-roughness"])
def test_t1_goes_stale_while_t0_stays_fresh(sky_baked, change, reason):
    stage = copy_overlay(sky_baked, f"stale_{change.__name__}.usda")
    before, _ = t1_states(stage)
    assert all(s == ("fresh", "fresh", None) for s in before.values()), before
    edit(stage, change)
    after, doc = t1_states(stage)
    for path, (t0, t1, why) in after.items():
        assert t0 == "fresh" and t1 == "stale", (path, after[path])
        assert reason in why
    assert doc["counts"]["fresh"] == 2 and doc["interreflectionCounts"]["stale"] == 2
    assert "T1 stale: " in inspect_table.format_table(doc)
    result = check.check_stage(stage)
    assert result.exit_code == 1
    stale = [f for f in result.findings if f.validator == "prtusd:InterreflectionInputHash"]
    assert {f.path for f in stale} == {FLOOR, SPHERE} and all(reason in f.message for f in stale)
    assert not [f for f in result.findings if f.validator == "prtusd:TransferInputHash"]
    cli = CliRunner().invoke(main, ["check", str(stage)])
    assert cli.exit_code == 1 and "stale inter-reflection texture" in cli.stdout
    doc_cli = json.loads(CliRunner().invoke(main, ["inspect", str(stage), "--json"]).stdout)
    assert {m["prt"]["interreflection"]["state"] for m in doc_cli["meshes"]} == {"stale"}


def test_moving_a_mesh_makes_both_stale_and_check_reports_t0_alone(sky_baked):
    stage = copy_overlay(sky_baked, "moved.usda")

    def lift(st):
        op = UsdGeom.Xformable(st.GetPrimAtPath(SPHERE)).GetOrderedXformOps()[0]
        op.Set(op.Get() + Gf.Vec3d(0.0, 0.1, 0.0))
    edit(stage, lift)
    after, _ = t1_states(stage)
    assert after[SPHERE][:2] == ("stale", "stale") and "its transfer texture is stale" in after[SPHERE][2]
    # the floor's T0 sees the sphere (stale too); its T1 names it
    assert after[FLOOR][:2] == ("stale", "stale")
    result = check.check_stage(stage)
    assert result.exit_code == 1
    assert {f.path for f in result.findings if f.validator == "prtusd:TransferInputHash"} == {FLOOR, SPHERE}
    assert not [f for f in result.findings if f.validator == "prtusd:InterreflectionInputHash"]


def test_empty_or_missing_t1_is_reported(sky_baked):
    stage = copy_overlay(sky_baked, "broken_t1.usda")
    edit(stage, lambda st: st.GetPrimAtPath(SPHERE).GetAttribute(schema.INTERREFLECTION_INPUT_HASH).Set(""))
    edit(stage, lambda st: st.GetPrimAtPath(FLOOR).GetAttribute(schema.INTERREFLECTION_FILE).Set(
        Sdf.AssetPath("./nowhere.interreflection.exr")))
    after, doc = t1_states(stage)
    assert after[SPHERE][1] == "stale" and "inputHash is empty" in after[SPHERE][2]
    assert after[FLOOR][1] == "missing" and "not found" in after[FLOOR][2]
    assert doc["interreflectionCounts"] == {"fresh": 0, "stale": 1, "missing": 1}
