"""The sun's sharp path: a DistantLight's direct term by shadow map, the sky and the bounce by PRT.

Closed forms (an unoccluded plane under a sun at elevation β: Lo = ρ/π·E·sin β,
and the glossy methods' F·E·sin β·ρ(r·l)), the shadow where the reference puts
it, the default path within 5 % of the reference on the sun-and-sky stage
(the tolerance adds the reference's own measured noise in quadrature), a stage
without a sun rendered identically whatever ``--sun`` says, T1's light scale
kept, and ``render --json`` / ``inspect --json`` naming each sun's path.
Docs: docs/lights.md, :mod:`prtusd.render.shadow`.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Sdf, Usd, UsdGeom

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.glossy import glossy_material
from prtusd.render.shadow import AUTO_MAX_ANGLE_DEG, light_frame, sky_lights, sun_path_of
from prtusd.shmath import lighting
from prtusd.testing import meshes
from prtusd.usd.stage import read_scene

pytestmark = pytest.mark.usefixtures("no_gl_error")

FLOAT32 = 2e-5          # float32 products and GLSL sums of a few terms


def sun_direction(beta: float, azimuth: float = 0.3) -> np.ndarray:
    return np.array([math.cos(beta) * math.cos(azimuth), math.sin(beta), math.cos(beta) * math.sin(azimuth)])


def floor_stage(builder, *, sun: dict | None = None, dome: dict | None = None, material: dict | None = None):
    """A floor filling an orthographic top-down view (v = n = +Y), lit by the lights given."""
    mat = builder.material("FloorMat", **(material or dict(diffuse_color=(0.6, 0.6, 0.6),
                                                           specular_color=(0.0, 0.0, 0.0))))
    builder.mesh("Floor", meshes.plane(2.0), material=mat)
    if sun is not None:
        builder.distant(**sun)
    if dome is not None:
        builder.dome(**dome)
    cam = builder.camera(eye=[0.0, 3.0, 0.0], target=[0.0, 0.0, 0.0], up=[0.0, 0.0, -1.0], focal_length=12.0,
                         aperture=(20.0, 20.0))
    UsdGeom.Camera(builder.stage.GetPrimAtPath(cam)).CreateProjectionAttr("orthographic")
    return builder.save()


def sphere_floor(builder, *, sun: dict | None, sky=None, albedo: float = 0.8):
    """The benchmark's stage (benchmarks/sun.py): a sphere (r 1) 0.25 above a 2-triangle floor."""
    mat = builder.material("Grey", diffuse_color=(albedo,) * 3, specular_color=(0.0, 0.0, 0.0), roughness=1.0)
    builder.mesh("Floor", meshes.plane(4.0), material=mat)
    builder.mesh("Sphere", meshes.uv_sphere(1.0, segments=32, rings=16), material=mat, translate=(0.0, 1.25, 0.0))
    if sun is not None:
        builder.distant(**sun)
    if sky is not None:
        builder.dome(texture=sky)
    builder.camera(eye=(0.0, 3.2, 7.5), target=(0.0, 0.9, 0.0))
    return builder.save()


def rel_rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2)))


# ------------------------------------------------------------------ closed forms


@pytest.mark.parametrize("beta_deg,angle,normalize,shading", [(45.0, 1.0, True, "fragment"),
                                                             (12.0, 0.53, False, "fragment"),
                                                             (70.0, 0.0, False, "vertex")])
def test_unoccluded_plane_is_exact(gl, stage_builder, beta_deg, angle, normalize, shading):
    """Lo = ρ/π·E·sin β on every covered pixel (no bake: the SH light without the sun is zero)."""
    beta, rho, intensity = math.radians(beta_deg), 0.6, 3.0
    path = floor_stage(stage_builder("plane.usda"),
                       sun=dict(intensity=intensity, angle=angle, normalize=normalize, direction=sun_direction(beta)))
    E = intensity if normalize or angle == 0.0 else intensity * math.pi * math.sin(math.radians(angle / 2)) ** 2
    with Renderer(path, RenderSettings(width=24, height=24, msaa=1, shading=shading), None, gl=gl) as r:
        frame = r.render()
    lo = frame.color[..., :3][frame.color[..., 3] == 1.0]
    assert lo.shape[0] > 400
    np.testing.assert_allclose(lo, rho / math.pi * E * math.sin(beta), rtol=FLOAT32)
    assert frame.suns["lights"] == {"/World/Sun": "sharp"}


@pytest.mark.parametrize("method", ["tp", "tpfl"])
def test_glossy_methods_compose_the_sun_as_the_prt_terms(gl, stage_builder, method):
    """(1−F)·ρ/π·E·sin β + F·E·sin β·max(0, ρ_B(r·l)), r = n (v = n), ρ_B the lobe's SH series."""
    beta, rho, E, bands = math.radians(50.0), 0.5, 2.0, 5
    material = dict(diffuse_color=(rho,) * 3, roughness=0.4, ior=1.5)
    path = floor_stage(stage_builder("glossy.usda"), material=material,
                       sun=dict(intensity=E, angle=0.0, direction=sun_direction(beta)))
    with Renderer(path, RenderSettings(width=16, height=16, msaa=1, method=method, bands=bands, lobe="phong"), None,
                  gl=gl) as r:
        frame = r.render()
        mat = r.delegate.materials[0].material
    g = glossy_material(mat, bands)
    F = np.asarray(g.f0_dielectric, np.float64)           # Schlick at n·v = 1
    x = math.sin(beta)                                      # r·l
    p = np.polynomial.legendre.legval(x, np.eye(bands))     # P_l(x), l < bands
    lobe = max(float(np.sum(np.asarray(g.lobe_factors, np.float64) * (2 * np.arange(bands) + 1) / (4 * math.pi)
                            * p)), 0.0)
    assert lobe > 0.05
    want = (1 - F) * rho / math.pi * E * x + F * E * x * lobe
    lo = frame.color[..., :3][frame.color[..., 3] == 1.0]
    assert lo.shape[0] > 150
    np.testing.assert_allclose(lo, np.broadcast_to(want, lo.shape), rtol=1e-4)


def test_light_frame_holds_the_box():
    """Every corner of the scene box maps into the map's [0, 1]² and depth [0, 1], nearer the source lower."""
    bounds = np.array([[-4.0, -0.1, -4.0], [4.0, 2.3, 4.0]])
    d = sun_direction(0.7)
    clip, lookup, texel, span = light_frame(d, bounds, 512)
    corners = np.array([[x, y, z, 1.0] for x in bounds[:, 0] for y in bounds[:, 1] for z in bounds[:, 2]])
    q = corners @ lookup.T
    assert np.all(q[:, :3] > 0) and np.all(q[:, :3] < 1)
    assert q[:, 2][np.argmax(corners[:, :3] @ d)] == q[:, 2].min()
    np.testing.assert_allclose(corners @ clip.T, q * [2, 2, 2, 1] - [1, 1, 1, 0], atol=1e-12)
    assert texel * 512 < 1.01 * np.linalg.norm(bounds[1] - bounds[0]) and span > 0


# ------------------------------------------------------------------ against the reference


def test_shadow_is_where_the_reference_puts_it(gl, stage_builder):
    """Sun only (no SH light): floor pixels in the reference's umbra are black, lit ones ρ/π·E·n·l."""
    E, beta = 5.0, math.radians(45.0)
    d = sun_direction(beta, azimuth=-1.0)
    path = sphere_floor(stage_builder("sun_only.usda"), sun=dict(intensity=E, angle=1.0, normalize=True,
                                                                   direction=d))
    kw = dict(width=96, height=54, background="black")
    ref = reference.render(path, reference.ReferenceSettings(spp=4, jobs=2, model="diffuse", **kw))
    with Renderer(path, RenderSettings(msaa=1, **kw), None, gl=gl) as r:
        frame = r.render()
    img, R = frame.color[..., 1].astype(np.float64), ref.color[..., 1].astype(np.float64)
    unocc = 0.8 / math.pi * E * (frame.aovs["normal"].astype(np.float64) @ d)
    floor = (frame.aovs["normal"][..., 1] > 0.999) & (frame.color[..., 3] == 1.0) & (ref.alpha == 1.0)
    pad = np.pad(R / np.where(floor, unocc, 1.0), 1, constant_values=0.5)
    win = np.stack([pad[i:i + R.shape[0], j:j + R.shape[1]] for i in range(3) for j in range(3)])
    umbra = floor & np.all(win < 1e-6, axis=0)          # the reference's visibility 0 here and around
    lit = floor & np.all(win > 0.98, axis=0)
    assert umbra.sum() > 80 and lit.sum() > 1000
    assert np.all(img[umbra] < 1e-3 * unocc[umbra])
    np.testing.assert_allclose(img[lit], unocc[lit], rtol=FLOAT32)
    np.testing.assert_allclose(R[lit], unocc[lit], rtol=0.01)   # the reference's disk: n·l over ±0.5°
    # The two shadows cover the same floor pixels but for their rims.
    ours, theirs = floor & (img < 0.5 * unocc), floor & (R < 0.5 * unocc)
    assert (ours & theirs).sum() / (ours | theirs).sum() > 0.9


def test_default_path_within_five_percent_of_the_reference(gl, stage_builder, stage_dir, sky_exr):
    """Sun + sky, bake 48², 64 rays, 5 bands: ``auto`` (sharp) within √(5 %² + noise²) of the reference
    (the render's own 5 % and the reference's measured noise, independent, add in quadrature); the PRT
    path misses that and errs more than twice as much (the band-limited disk's smudged shadow)."""
    d = sun_direction(math.radians(45.0), azimuth=-1.0)
    path = sphere_floor(stage_builder("sun_sky.usda"), sun=dict(intensity=6.0, angle=1.0, normalize=True,
                                                                  direction=d), sky=sky_exr)
    out = stage_dir / "sun_sky_baked.usda"
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=48, samples=64, bands=5, jobs=2))
    kw = dict(width=64, height=36, background="black")
    ref = reference.render(path, reference.ReferenceSettings(spp=128, jobs=2, model="diffuse", **kw))
    R = ref.color.astype(np.float64)
    noise = float(np.sqrt(np.sum(ref.stderr.astype(np.float64) ** 2) / np.sum(R ** 2)))
    assert noise < 0.05
    errors = {}
    for sun in ("auto", "prt"):
        with Renderer(out, RenderSettings(sun=sun, **kw), None, gl=gl) as r:
            frame = r.render()
        errors[sun] = rel_rmse(frame.color[..., :3].astype(np.float64), R)
    tolerance = math.hypot(0.05, noise)
    assert errors["auto"] < tolerance, (errors, noise)           # measured 0.044 (noise 0.029)
    assert errors["prt"] > tolerance and errors["prt"] > 2 * errors["auto"], (errors, noise)   # 0.119


# ------------------------------------------------------------------ no sun, T1's light, the choice


def test_stage_without_a_sun_renders_the_same_whatever_the_option(gl, stage_builder, sky_exr):
    path = sphere_floor(stage_builder("sky_only.usda"), sun=None, sky=sky_exr)
    images = []
    for sun in ("auto", "prt", "sharp"):
        with Renderer(path, RenderSettings(width=48, height=27, sun=sun), None, gl=gl) as r:
            frame = r.render()
            assert r.delegate.sun_shadows == 0 and "SUN_SHADOWS" not in r.delegate.defines
        assert frame.suns == {"option": sun, "lights": {}, "shadowMapSize": None}
        assert frame.timings.shadow == 0.0
        images.append(frame.color)
    assert np.array_equal(images[0], images[1]) and np.array_equal(images[0], images[2])


def test_t0_light_drops_the_sharp_sun_and_t1_keeps_its_scale(gl, stage_builder, sky_exr):
    """Sun + dome: T0's SH is the dome's alone, the scale T1 is multiplied by the set's (1); sun alone: SH 0,
    the scale the sun's (T1 of a one-sun bake is per unit of it)."""
    sun = dict(intensity=4.0, angle=1.0, direction=sun_direction(0.8), color=(1.0, 0.5, 0.25))
    both = read_scene(floor_stage(stage_builder("both.usda"), sun=sun, dome=dict(texture=sky_exr)))
    dome_only = lighting.light_coefficients(both.lights.domes[0], 4)
    with Renderer(floor_stage(stage_builder("both.usda"), sun=sun, dome=dict(texture=sky_exr)),
                  RenderSettings(width=8, height=8, bands=4), None, gl=gl) as r:
        r.render()
        np.testing.assert_allclose(r.delegate.light_sh, dome_only, rtol=1e-12)
        np.testing.assert_array_equal(r.delegate.light_scale, both.lights.scale)
    alone = read_scene(floor_stage(stage_builder("alone.usda"), sun=sun))
    sky = sky_lights(alone.lights, alone.lights.distant)
    assert sky.lights == [] and np.array_equal(sky.scale, alone.lights.scale)
    np.testing.assert_array_equal(lighting.light_coefficients(sky, 3), np.zeros((9, 3)))
    np.testing.assert_allclose(sky.scale, [4.0, 2.0, 1.0])


def test_shadow_enable_false_lights_through_occluders_on_the_sharp_path(gl, stage_builder):
    """``inputs:shadow:enable = false``: the floor under the sphere is as lit as the open floor (the sun's
    term alone: no dome), where the default casts the sphere's shadow."""
    frames = {}
    for casts in (True, False):
        path = sphere_floor(stage_builder(f"casts_{casts}.usda"),
                            sun=dict(intensity=2.0, angle=1.0, direction=sun_direction(math.radians(80.0))))
        if not casts:
            stage = Usd.Stage.Open(str(path))
            stage.GetPrimAtPath("/World/Sun").CreateAttribute("inputs:shadow:enable",
                                                              Sdf.ValueTypeNames.Bool).Set(False)
            stage.GetRootLayer().Save()
        with Renderer(str(path), RenderSettings(width=96, height=54, msaa=1), None, gl=gl) as r:
            frame = r.render()
            floor = next(m.prim_id for m in r.index.current.meshes if m.path == "/World/Floor")
        frames[casts] = (frame.color[..., 0], frame.aovs["primId"][..., 0] == floor)
    lit, mask = frames[False]
    shaded, _ = frames[True]
    assert mask.sum() > 500
    assert np.ptp(lit[mask]) < 1e-3 * lit[mask].max()                 # one radiance over the whole floor
    assert shaded[mask].min() < 0.2 * lit[mask].max()                  # the default: the sphere's shadow


def test_auto_rule_and_bad_option(stage_builder):
    alone = read_scene(floor_stage(stage_builder("small.usda"), sun=dict(angle=AUTO_MAX_ANGLE_DEG)))
    wide = read_scene(floor_stage(stage_builder("wide.usda"), sun=dict(angle=AUTO_MAX_ANGLE_DEG + 1)))
    assert sun_path_of(alone.lights.distant[0]) == "sharp" and sun_path_of(wide.lights.distant[0]) == "prt"
    assert sun_path_of(wide.lights.distant[0], "sharp") == "sharp"
    with pytest.raises(PrtError, match="sun path"):
        RenderSettings(sun="shadow").validate()


def test_render_json_and_inspect_say_the_path(stage_builder, stage_dir):
    path = floor_stage(stage_builder("cli.usda"), sun=dict(intensity=2.0, angle=1.0, direction=sun_direction(0.9)))
    runner = CliRunner()
    for option, want in (("auto", "sharp"), ("prt", "prt")):
        result = runner.invoke(main, ["render", str(path), "-o", str(stage_dir / f"{option}.exr"), "--width", "8",
                                      "--height", "8", "--sun", option, "--json", "--quiet"])
        assert result.exit_code == 0, result.output
        doc = json.loads(result.stdout)
        assert doc["sun"]["option"] == option and doc["sun"]["lights"] == {"/World/Sun": want}
        assert doc["sun"]["shadowMapSize"] == (2048 if want == "sharp" else None)
    result = runner.invoke(main, ["inspect", str(path), "--json", "--quiet"])
    assert result.exit_code == 0, result.output
    sun = [light for light in json.loads(result.stdout)["otherLights"] if light["path"] == "/World/Sun"]
    assert sun == [{"path": "/World/Sun", "type": "DistantLight", "supported": True, "sunPath": "sharp"}]
    table = runner.invoke(main, ["inspect", str(path), "--quiet"]).output
    assert "/World/Sun  DistantLight (sun by the sharp path)" in table
