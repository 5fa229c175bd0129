"""The light set: DistantLight (UsdLux) on the PRT path and in the reference, several lights at once.

Closed forms:

- the cap's zonal coefficients against Gauss–Legendre quadrature of
  ∫ P_l over the cap, and its rotated SH against :func:`prtusd.shmath.sh.project_function`;
- the irradiance of an unoccluded plane under a disk of half-angle α whose
  centre is at elevation β ≥ α: ``E = L·π·sin²α·sin β``; through bake T0 ×
  light SH it is the band-limited ``Σ_l z_l^cap z_l^cos P_l(sin β)`` (Funk–Hecke),
  within a few % of E; through ``prtusd reference`` E itself, and the
  horizon-clipped closed form (Snyder) for a disk straddling the horizon;
- the renderer clamps SH ringing below the horizon at 0;
- ``normalize`` on/off and angle 0 (illuminance ``intensity·2^exposure``);
- several lights add (in SH, and in the reference sample for sample);
- colour temperature, exposure and ``diffuse`` scale the light;
- the white fallback dome only without any light;
- T1's light hash covers every light of the set (a rotated sun is stale).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss, legval
from pxr import Gf, UsdGeom, UsdLux

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.core.errors import PrtError
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath import lighting, sh, zonal
from prtusd.shmath.cap import cap_integrals, cap_zonal, distant_coefficients
from prtusd.store import lighthash, provenance
from prtusd.testing import meshes
from prtusd.usd.lights import DistantLight, LightSet
from prtusd.tools import inspection
from prtusd.usd.stage import open_stage, read_scene

SUN = "/World/Sun"
FLOOR = "/World/Floor"
# float32 textures and GLSL sums of a few dozen terms.
FLOAT32 = 2e-5
MC_SIGMAS = 5.0


def cap_integrals_by_quadrature(alpha: float, bands: int) -> np.ndarray:
    t = math.cos(alpha)
    x, w = leggauss(64)                          # exact for the degree < 128 polynomials P_l
    xx, ww = 0.5 * (1 - t) * x + 0.5 * (1 + t), 0.5 * (1 - t) * w
    return np.array([np.sum(ww * legval(xx, [0] * l + [1])) for l in range(bands)])


def band_limited_irradiance(alpha: float, beta: float, bands: int) -> float:
    """Σ_l z_l^cap z_l^cos P_l(cos θ): the irradiance PRT computes from B bands of both (radiance 1)."""
    cos_t = math.sin(beta)
    p = np.array([legval(cos_t, [0] * l + [1]) for l in range(bands)])
    return float(np.sum(cap_zonal(alpha, bands) * zonal.clamped_cosine_zonal(bands) * p))


def sun_direction(beta: float, azimuth: float = 0.3) -> np.ndarray:
    return np.array([math.cos(beta) * math.cos(azimuth), math.sin(beta), math.cos(beta) * math.sin(azimuth)])


def floor_stage(builder, *, sun: dict | None = None, dome: dict | None = None, albedo=(1.0, 1.0, 1.0)):
    """A floor filling an orthographic top-down view (v = n), lit by the lights given."""
    mat = builder.material("FloorMat", diffuse_color=albedo, specular_color=(0.0, 0.0, 0.0))
    builder.mesh("Floor", meshes.plane(2.0), material=mat)
    if sun is not None:
        builder.distant(**sun)
    if dome is not None:
        builder.dome(**dome)
    cam = builder.camera(eye=[0.0, 3.0, 0.0], target=[0.0, 0.0, 0.0], up=[0.0, 0.0, -1.0], focal_length=12.0,
                         aperture=(20.0, 20.0))
    UsdGeom.Camera(builder.stage.GetPrimAtPath(cam)).CreateProjectionAttr("orthographic")
    return builder.save()


# ------------------------------------------------------------------ the cap in SH


@pytest.mark.parametrize("alpha_deg", [0.25, 0.5, 5.0, 30.0, 89.0, 150.0])
def test_cap_zonal_is_exact(alpha_deg):
    a = math.radians(alpha_deg)
    exact = cap_integrals_by_quadrature(a, 10)
    # ∫P_l over a 0.25° cap is ~1e-5: the quadrature's own nodes lose ~1e-16/1e-5 relative.
    np.testing.assert_allclose(cap_integrals(a, 10), exact, rtol=1e-9, atol=1e-15)
    l = np.arange(10)
    np.testing.assert_allclose(cap_zonal(a, 10), 2 * math.pi * np.sqrt((2 * l + 1) / (4 * math.pi)) * exact,
                               rtol=1e-9, atol=1e-15)


def test_cap_sh_matches_projection_and_delta_limit():
    """A 40° cap about a tilted axis against brute-force projection; a normalized cap → the delta light."""
    d = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    a = math.radians(40.0)
    got = distant_coefficients(d, a, 4)
    # The indicator is discontinuous: a fine product grid converges as its cell size (~2e-3 here).
    want = sh.project_function(lambda w: (w @ d >= math.cos(a)).astype(float), 4, n_theta=200)
    np.testing.assert_allclose(got, want, atol=3e-3)
    delta = np.sqrt((2 * np.arange(6) + 1) / (4 * math.pi))
    np.testing.assert_allclose(cap_zonal(1e-4, 6, normalized=True), delta, rtol=1e-7)
    assert np.array_equal(cap_zonal(0.0, 6, normalized=True), delta)
    # A Hann window keeps the mean and tapers the rest.
    w = distant_coefficients(d, a, 4, window_kind="hann")
    assert w[0] == pytest.approx(got[0], rel=1e-15) and np.abs(w[9:]).max() < np.abs(got[9:]).max()


# ------------------------------------------------------------------ reading


def test_distant_light_inputs_and_conventions(stage_builder):
    b = stage_builder("sun.usda")
    d = sun_direction(math.radians(50.0))
    path = floor_stage(b, sun=dict(intensity=3.0, exposure=1.5, angle=2.0, direction=d, color_temperature=4000.0,
                                   diffuse=0.5))
    scene = read_scene(path)
    (sun,) = scene.lights.distant
    assert not scene.lights.domes and scene.dome.path is None and np.all(scene.dome.scale == 0)
    blackbody = np.array(UsdLux.BlackbodyTemperatureAsRgb(4000.0))
    np.testing.assert_allclose(sun.scale, 3.0 * 2 ** 1.5 * blackbody * 0.5, rtol=1e-7)
    np.testing.assert_allclose(sun.direction, d, atol=1e-7)          # the source toward +Z of the light
    assert sun.half_angle == pytest.approx(math.radians(1.0))
    assert not any("default environment" in w for w in scene.warnings)   # a sun is a light: no fallback
    s1 = math.sin(math.radians(1.0)) ** 2
    np.testing.assert_allclose(sun.illuminance(), sun.scale * math.pi * s1, rtol=1e-12)
    np.testing.assert_allclose(sun.radiance(), sun.scale)
    on = DistantLight(path="x", direction=d, angle_deg=2.0, scale=sun.scale, normalize=True)
    np.testing.assert_allclose(on.illuminance(), sun.scale)
    np.testing.assert_allclose(on.radiance() * math.pi * s1, sun.scale, rtol=1e-12)
    for normalize in (False, True):
        delta = DistantLight(path="x", direction=d, angle_deg=0.0, scale=sun.scale, normalize=normalize)
        assert delta.radiance() is None
        np.testing.assert_allclose(delta.illuminance(), sun.scale)
        # SH of a delta of illuminance E: E·y_lm(d), whatever normalize says.
        np.testing.assert_allclose(lighting.light_coefficients(delta, 3)[:, 0],
                                   sun.scale[0] * sh.eval_basis(d[None], 3)[0], rtol=1e-12)
    # normalize on: the SH light's irradiance at normal incidence tends to E with the bands.
    n_inc = DistantLight(path="x", direction=np.array([0.0, 0.0, 1.0]), angle_deg=2.0, scale=np.ones(3),
                         normalize=True)
    big = 16
    e = np.sum(lighting.light_coefficients(n_inc, big)[:, 0] * zonal.unshadowed_transfer(np.array([[0, 0, 1.0]]),
                                                                                          big)[0])
    assert e == pytest.approx(np.sum(cap_zonal(math.radians(1.0), big, normalized=True)
                                     * zonal.clamped_cosine_zonal(big)), rel=1e-6)   # float32 transfer
    assert e == pytest.approx(1.0, rel=1e-2)


def test_angle_limits_and_warnings(stage_builder):
    b = stage_builder("wide.usda")
    path = floor_stage(b, sun=dict(angle=250.0, specular=0.25, **{"shadow:enable": False}))
    scene = read_scene(path)
    assert scene.lights.distant[0].angle_deg == 180.0
    text = " ".join(scene.warnings)
    assert "clamped to 180" in text and "shadow:enable" in text
    assert "inputs:specular" not in text          # honoured: the glossy term's own SH (tests/test_arealights.py)
    negative = floor_stage(stage_builder("neg.usda"), sun=dict(angle=-1.0))
    with pytest.raises(PrtError, match="inputs:angle -1 must be"):
        read_scene(negative)


def test_fallback_dome_only_without_any_light(stage_builder):
    none = read_scene(floor_stage(stage_builder("none.usda")))
    assert none.lights.is_default and none.dome.is_default and any("default environment" in w for w in none.warnings)
    both = read_scene(floor_stage(stage_builder("both.usda"), sun=dict(), dome=dict(intensity=0.5)))
    assert not both.lights.is_default and [light.kind for light in both.lights.lights] == ["dome", "distant"]
    assert both.dome.path == "/World/DomeLight" and not any("default environment" in w for w in both.warnings)


def test_several_lights_add_in_sh(stage_builder, sky_exr):
    b = stage_builder("three.usda")
    floor_stage(b, sun=dict(intensity=2.0, angle=5.0, direction=sun_direction(0.7)), dome=dict(texture=sky_exr))
    b.distant(name="Moon", intensity=0.5, angle=0.0, direction=(0.0, 1.0, 0.0), normalize=True)
    b.dome(name="Fill", intensity=0.25)
    scene = read_scene(b.save())
    lights = scene.lights
    assert len(lights.domes) == 2 and len(lights.distant) == 2
    total = lighting.light_coefficients(lights, 4)
    parts = sum(lighting.light_coefficients(light, 4) for light in lights.lights)
    np.testing.assert_allclose(total, parts, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(lights.scale, np.ones(3))
    np.testing.assert_allclose(lighting.light_coefficients(lights, 4, unit=True), total)
    one = LightSet([lights.distant[0]])
    np.testing.assert_allclose(one.scale * lighting.light_coefficients(one, 4, unit=True),
                               lighting.light_coefficients(one, 4), rtol=1e-12)


# ------------------------------------------------------------------ the plane's irradiance


@pytest.mark.parametrize("alpha_deg,beta_deg", [(0.5, 60.0), (20.0, 35.0)])
def test_plane_irradiance_through_bake_and_render(gl, stage_builder, stage_dir, alpha_deg, beta_deg):
    """Unoccluded floor, albedo ρ: Lo = ρ/π·L·Σ_l z_cap z_cos P_l (T0 × light SH), near ρ/π·E."""
    a, beta = math.radians(alpha_deg), math.radians(beta_deg)
    L, rho, bands = 2.0, 0.6, 5
    path = floor_stage(stage_builder("plane.usda"), albedo=(rho, rho, rho),
                       sun=dict(intensity=L, angle=2 * alpha_deg, direction=sun_direction(beta)))
    out = stage_dir / "plane_baked.usda"
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=8, samples=16, bands=bands, jobs=2))
    with Renderer(out, RenderSettings(width=12, height=12, msaa=1, sun="prt"), None, gl=gl) as r:
        frame = r.render()
    lo = frame.color[..., :3][frame.color[..., 3] == 1.0]
    assert lo.shape[0] > 100
    want = rho / math.pi * L * band_limited_irradiance(a, beta, bands)
    np.testing.assert_allclose(lo, want, rtol=FLOAT32 * 10)
    exact = rho / math.pi * L * math.pi * math.sin(a) ** 2 * math.sin(beta)
    assert abs(want / exact - 1) < 0.03         # 5 bands of the clamped cosine: a few % (docs/lights.md)


def test_ringing_below_the_horizon_is_clamped_at_zero(gl, stage_builder, stage_dir):
    """A sun 30° below the floor: 5 bands ring to −1.2 % of the peak irradiance there; the frame is 0, not less."""
    beta, bands = math.radians(-30.0), 5
    assert band_limited_irradiance(math.radians(0.5), beta, bands) < -0.01 * math.pi * math.sin(math.radians(0.5)) ** 2
    path = floor_stage(stage_builder("below.usda"), sun=dict(intensity=1.0, angle=1.0, normalize=True,
                                                              direction=sun_direction(beta)))
    out = stage_dir / "below_baked.usda"
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=8, samples=16, bands=bands, jobs=2))
    with Renderer(out, RenderSettings(width=8, height=8, msaa=1, background="black", sun="prt"), None,
                  gl=gl) as r:
        frame = r.render()
    covered = frame.color[..., 3] == 1.0
    assert covered.sum() > 30 and np.all(frame.color[..., :3][covered] == 0.0)


@pytest.mark.parametrize("alpha_deg,normalize", [(0.5, False), (10.0, True), (0.0, False)])
def test_plane_irradiance_through_reference(stage_builder, alpha_deg, normalize):
    """Lo = ρ/π·E·sin β, E = L·π sin²α (normalize off), the intensity (on, or angle 0); shadow rays unblocked."""
    beta, intensity, rho = math.radians(40.0), 3.0, 0.5
    path = floor_stage(stage_builder("ref.usda"), albedo=(rho, rho, rho),
                       sun=dict(intensity=intensity, angle=2 * alpha_deg, normalize=normalize,
                                direction=sun_direction(beta)))
    img = reference.render(path, reference.ReferenceSettings(width=8, height=8, spp=16, jobs=2, model="diffuse",
                                                             background="black"))
    a = math.radians(alpha_deg)
    E = intensity if (normalize or alpha_deg == 0) else intensity * math.pi * math.sin(a) ** 2
    want = rho / math.pi * E * math.sin(beta)
    m = img.color.reshape(-1, 3).astype(np.float64)
    se = np.sqrt(np.sum(img.stderr.reshape(-1, 3).astype(np.float64) ** 2, axis=0)) / m.shape[0]
    assert np.all(np.abs(m.mean(0) - want) <= MC_SIGMAS * se + 1e-6 * want), (m.mean(0), want, se)


def straddling_irradiance(alpha: float, beta: float) -> float:
    """Irradiance of a radiance-1 cap of half-angle α whose centre is β above the plane, horizon-clipped
    (Snyder 1996; the form of Lagarde and de Rousiers 2014, eq. 17, with h = 1/sin α)."""
    w = 0.5 * math.pi - beta
    if w <= 0.5 * math.pi - alpha:
        return math.pi * math.sin(alpha) ** 2 * math.cos(w)
    x = 1.0 / math.tan(alpha)
    y = -x / math.tan(w)
    s = math.sqrt(max(0.0, 1.0 - y * y))
    return (math.sin(alpha) ** 2 * (math.cos(w) * math.acos(y) - x * math.sin(w) * s)
            + math.atan(math.sin(w) * s / x))


def test_reference_clips_the_disk_at_the_horizon(stage_builder):
    """A 40° disk centred 5° above the floor: the part below the horizon adds nothing."""
    alpha, beta, rho = math.radians(20.0), math.radians(5.0), 1.0
    assert straddling_irradiance(alpha, 0.0) == pytest.approx(alpha - math.sin(alpha) * math.cos(alpha), rel=1e-12)
    path = floor_stage(stage_builder("straddle.usda"), albedo=(rho, rho, rho),
                       sun=dict(intensity=1.0, angle=40.0, direction=sun_direction(beta)))
    img = reference.render(path, reference.ReferenceSettings(width=8, height=8, spp=128, jobs=2, model="diffuse",
                                                             background="black"))
    m = img.color.reshape(-1, 3).astype(np.float64)
    se = np.sqrt(np.sum(img.stderr.reshape(-1, 3).astype(np.float64) ** 2, axis=0)) / m.shape[0]
    want = rho / math.pi * straddling_irradiance(alpha, beta)
    unclipped = rho * math.sin(alpha) ** 2 * math.sin(beta)        # what ignoring the horizon would give
    assert np.all(MC_SIGMAS * se < 0.5 * abs(want - unclipped)), (se, want, unclipped)   # the test can tell
    assert np.all(np.abs(m.mean(0) - want) <= MC_SIGMAS * se), (m.mean(0), want, se)


def test_reference_lights_add(stage_builder, sky_exr):
    """Dome + sun = dome alone + sun alone, sample for sample (each light its own random stream)."""
    kw = dict(width=8, height=8, spp=4, jobs=2, background="black")
    sun = dict(intensity=20000.0, angle=1.0, direction=sun_direction(0.9))
    both = reference.render(floor_stage(stage_builder("both.usda"), sun=sun, dome=dict(texture=sky_exr)),
                            reference.ReferenceSettings(**kw))
    dome = reference.render(floor_stage(stage_builder("dome.usda"), dome=dict(texture=sky_exr)),
                            reference.ReferenceSettings(**kw))
    alone = reference.render(floor_stage(stage_builder("sun.usda"), sun=sun), reference.ReferenceSettings(**kw))
    assert alone.color[..., :3].min() > 0
    np.testing.assert_allclose(both.color[..., :3], dome.color[..., :3] + alone.color[..., :3], rtol=1e-5)


# ------------------------------------------------------------------ T1's light hash


def test_light_set_hash_covers_every_light(stage_builder):
    b = stage_builder("hash.usda")
    floor_stage(b, sun=dict(intensity=2.0, direction=sun_direction(0.8)), dome=dict(intensity=0.5))
    scene = read_scene(b.save())
    lights, floor = scene.lights, scene.meshes[0]
    dome = lights.domes[0]
    # One dome alone hashes as it always has (old bakes stay fresh).
    assert lighthash.light_distribution_hash(LightSet([dome])) == provenance.digest(
        "dome", "constant", np.asarray(dome.to_world, np.float64))
    h = lighthash.light_distribution_hash(lights)
    img, frame = lighthash.light_image_hash(lights), lighthash.light_frame_hash(lights, floor)
    sun = lights.distant[0]
    turned = DistantLight(sun.path, sun_direction(0.5), sun.angle_deg, sun.scale, sun.normalize)
    brighter = DistantLight(sun.path, sun.direction, sun.angle_deg, 2 * sun.scale, sun.normalize)
    for other in (turned, brighter):
        assert lighthash.light_distribution_hash(LightSet([dome, other])) != h
    assert lighthash.light_frame_hash(LightSet([dome, turned]), floor) != frame
    assert lighthash.light_image_hash(LightSet([dome, turned])) == img
    assert lighthash.light_image_hash(LightSet([dome, brighter])) != img
    # A sun alone: its intensity is T1's scale, not part of the hash; its direction is.
    assert lighthash.light_distribution_hash(LightSet([brighter])) == lighthash.light_distribution_hash(
        LightSet([sun]))
    assert lighthash.light_distribution_hash(LightSet([turned])) != lighthash.light_distribution_hash(
        LightSet([sun]))


def test_rotating_the_sun_makes_t1_stale(gl, stage_builder, stage_dir, recorder):
    b = stage_builder("bounce.usda")
    floor_stage(b, sun=dict(intensity=20000.0, angle=1.0, direction=sun_direction(0.9)), dome=dict(intensity=0.3))
    b.mesh("Box", meshes.box(0.3), translate=(0.0, 0.5, 0.0), material=None)
    src = b.save()
    out = stage_dir / "bounce_baked.usda"
    pipeline.bake_stage(str(src), str(out), bake.BakeSettings.fixed(resolution=32, samples=16, bands=3, bounces=1,
                                                                    jobs=2))
    def t1_states(stage):
        return {m["path"]: (m["prt"]["interreflection"]["state"], m["prt"]["interreflection"]["reason"])
                for m in inspection.inspect_stage(stage)["meshes"]}

    assert {s for s, _ in t1_states(out).values()} == {"fresh"}
    stage = open_stage(out)
    xf = UsdGeom.Xformable(stage.GetPrimAtPath(SUN))
    xf.GetOrderedXformOps()[0].Set(Gf.Rotation(Gf.Vec3d(0, 0, 1), Gf.Vec3d(*sun_direction(0.4))).GetQuat())
    stage.GetRootLayer().Export(str(stage_dir / "turned.usda"))
    after = t1_states(stage_dir / "turned.usda")
    assert {s for s, _ in after.values()} == {"stale"}, after
    assert all("a light was added, removed or turned" in why for _, why in after.values())
    # The render reports it: T1 judged at render time is stale.
    with Renderer(stage_dir / "turned.usda", RenderSettings(width=8, height=8, msaa=1, bounces=1), recorder,
                  gl=gl) as r:
        r.render()
    assert any("stale" in w and "inter-reflection" in w for w in recorder.warnings), recorder.warnings
