"""Area lights (Sphere, Disk, Rect, Cylinder, mesh): reading, closed forms, the reference's NEE, the glossy SH.

Closed forms, per light kind:

- a small sphere far away is a distant light of the same solid angle (its
  SH is the cap of half-angle asin(r/d), and the surface quadrature agrees);
- a plane's irradiance on the axis of a disk light, ``E = π L R²/(h² + R²)``,
  through the quadrature, through the SH (band-limited, within a few %) and
  through the reference's next-event estimate (within its standard error);
- a rect light's solid angle on its axis, ``Ω = 4 atan(ab / (h √(a²+b²+h²)))``,
  and the plane's irradiance under it (the parallel-rectangle form factor);
- a cylinder seen broadside from far away subtends ``2 r ℓ / d²``;
- a MeshLightAPI quad is the RectLight of the same geometry;
- ``normalize`` divides by the world emitting area (transform scale included);
- shaping warns only where it changes something; a close prim is warned about;
- ``specular`` 0: the glossy SH is 0 and the diffuse one unchanged; rendered,
  a metallic prim goes black and a diffuse render does not change.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pxr import Gf, Sdf, UsdLux, UsdShade

from prtusd import reference
from prtusd.reference.arealights import Emitter
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath import arealight, lighting, zonal
from prtusd.store import lighthash
from prtusd.testing import meshes
from prtusd.testing.arealights import area_light
from prtusd.tools import inspection
from prtusd.usd.lights import DistantLight, is_mesh_light
from prtusd.usd.stage import open_stage, read_scene

MC_SIGMAS = 5.0


def floor_stage(b, **light):
    """A 2×2 floor at y = 0 (Y up) under one area light facing down (kind and inputs in ``light``)."""
    b.mesh("Floor", meshes.plane(1.0), material=b.material("Grey", diffuse_color=(0.5, 0.5, 0.5),
                                                              specular_color=(0, 0, 0), roughness=1.0))
    kind = light.pop("kind")
    area_light(b, kind, "Light", facing=(0.0, -1.0, 0.0), **light)
    b.camera(eye=(0.0, 3.0, 3.0), target=(0.0, 0.0, 0.0))
    return b.save()


def only_light(path):
    scene = read_scene(path)
    (light,) = scene.lights.area
    return scene, light


def irradiance(sh_rgb: np.ndarray, normal) -> float:
    """E(n) = Σ L_i T_i with T the unshadowed clamped cosine (channel 0)."""
    bands = int(round(math.sqrt(sh_rgb.shape[0])))
    return float(zonal.unshadowed_transfer(np.asarray(normal, float)[None], bands)[0].astype(float) @ sh_rgb[:, 0])


def test_small_sphere_far_away_is_a_distant_light(stage_builder):
    r, d, L = 0.05, 40.0, 2.0
    path = floor_stage(stage_builder(), kind="SphereLight", translate=(0.0, d, 0.0), radius=r, intensity=L)
    _, light = only_light(path)
    sh = lighting.light_coefficients(light, 6, at=np.zeros(3))
    alpha = math.asin(r / d)
    sun = DistantLight(path="s", direction=np.array([0.0, 1.0, 0.0]), angle_deg=math.degrees(2 * alpha),
                       scale=np.full(3, L))
    want = lighting.light_coefficients(sun, 6)
    np.testing.assert_allclose(sh, want, rtol=1e-6, atol=1e-15)      # inputs:radius is a float
    # The surface quadrature (what a non-uniformly scaled sphere uses) agrees with the exact cap.
    omega, dw = arealight.element_solid_angles(light, np.zeros(3))
    assert dw.sum() == pytest.approx(2 * math.pi * (1 - math.cos(alpha)), rel=2e-3)
    assert arealight.solid_angle(light, np.zeros(3)) == pytest.approx(sun.solid_angle, rel=1e-6)


def test_disk_light_irradiance_on_its_axis(stage_builder):
    R, h, L = 0.5, 2.0, 3.0
    path = floor_stage(stage_builder(), kind="DiskLight", translate=(0.0, h, 0.0), radius=R, intensity=L)
    _, light = only_light(path)
    E = math.pi * L * R * R / (h * h + R * R)
    omega, dw = arealight.element_solid_angles(light, np.zeros(3))
    assert L * np.sum(dw * omega[:, 1]) == pytest.approx(E, rel=1e-3)
    # SH: band-limited (the clamped cosine's bands), a few % at 5 bands for a 28° disk.
    assert irradiance(lighting.light_coefficients(light, 5, at=np.zeros(3)), (0, 1, 0)) == pytest.approx(E, rel=0.03)
    # The reference's next-event estimate, n = +Y at the origin.
    n = 20000
    u = np.random.default_rng(1).random((n, 2))
    dirs, dist, weight = Emitter(light).sample(u, np.zeros((n, 3)))
    est = weight[:, 0] * np.maximum(dirs[:, 1], 0.0)
    assert np.all(dist > 0) and abs(est.mean() - E) <= MC_SIGMAS * est.std() / math.sqrt(n)
    # One-sided: the floor behind the disk (the light above, facing up) gets nothing.
    up = floor_stage(stage_builder("up.usda"), kind="DiskLight", translate=(0.0, h, 0.0), radius=R)
    _, back = only_light(up)
    back.to_world = back.to_world @ np.diag([1.0, -1.0, -1.0, 1.0])
    assert np.all(lighting.light_coefficients(back, 3, at=np.zeros(3)) == 0.0)


def rect_form_factor(a: float, b: float, h: float) -> float:
    """Point on the axis of a parallel 2a × 2b rectangle at height h: F = (2/π)[X/√(1+X²) atan(Y/√(1+X²)) + …]."""
    X, Y = a / h, b / h
    return 2.0 / math.pi * (X / math.sqrt(1 + X * X) * math.atan(Y / math.sqrt(1 + X * X))
                            + Y / math.sqrt(1 + Y * Y) * math.atan(X / math.sqrt(1 + Y * Y)))


def test_rect_light_solid_angle_and_irradiance(stage_builder):
    w, hgt, h, L = 1.2, 0.6, 1.5, 2.0
    path = floor_stage(stage_builder(), kind="RectLight", translate=(0.0, h, 0.0), width=w, height=hgt,
                       intensity=L)
    _, light = only_light(path)
    a, b = w / 2, hgt / 2
    assert arealight.solid_angle(light, np.zeros(3)) == pytest.approx(
        4 * math.atan(a * b / (h * math.sqrt(a * a + b * b + h * h))), rel=1e-3)
    E = math.pi * L * rect_form_factor(a, b, h)
    omega, dw = arealight.element_solid_angles(light, np.zeros(3))
    assert L * np.sum(dw * omega[:, 1]) == pytest.approx(E, rel=1e-3)
    assert irradiance(lighting.light_coefficients(light, 5, at=np.zeros(3)), (0, 1, 0)) == pytest.approx(E, rel=0.03)


def test_cylinder_far_away_subtends_its_silhouette(stage_builder):
    r, length, d = 0.1, 2.0, 60.0
    path = floor_stage(stage_builder(), kind="CylinderLight", translate=(0.0, d, 0.0), radius=r, length=length)
    _, light = only_light(path)
    assert arealight.solid_angle(light, np.zeros(3)) * d * d == pytest.approx(2 * r * length, rel=2e-3)
    assert light.area == pytest.approx(2 * math.pi * r * length, rel=1e-6)       # float inputs


def test_normalize_divides_by_the_world_area(stage_builder):
    path = floor_stage(stage_builder(), kind="RectLight", translate=(0.0, 3.0, 0.0), width=1.0, height=0.5,
                       intensity=8.0, normalize=True, scale=(2.0, 2.0, 1.0))
    _, light = only_light(path)
    assert light.area == pytest.approx(4 * 0.5, rel=1e-9)
    np.testing.assert_allclose(light.radiance(), 8.0 / 2.0, rtol=1e-6)


def test_mesh_light_is_the_rect_of_its_geometry(stage_builder):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    # A 1 × 0.5 quad at y = 2 whose normal (counter-clockwise winding) points down.
    data = meshes.MeshData(points=np.array([[-0.5, 2, -0.25], [0.5, 2, -0.25], [0.5, 2, 0.25], [-0.5, 2, 0.25]]),
                           face_vertex_counts=np.array([4]), face_vertex_indices=np.array([0, 1, 2, 3]))
    lamp = b.mesh("Lamp", data)
    prim = b.stage.GetPrimAtPath(lamp)
    UsdLux.MeshLightAPI.Apply(prim)
    UsdLux.LightAPI(prim).CreateIntensityAttr(3.0)
    mat = UsdShade.Material.Define(b.stage, "/World/Looks/Glow")
    shader = UsdShade.Shader.Define(b.stage, "/World/Looks/Glow/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("emissiveColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(1.0, 0.5, 0.25))
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)
    rect = area_light(b, "RectLight", "Rect", translate=(0.0, 2.0, 0.0), facing=(0.0, -1.0, 0.0), width=1.0,
                      height=0.5, intensity=3.0)
    b.stage.GetPrimAtPath(rect).GetAttribute("inputs:intensity").Set(3.0)
    path = b.save()
    stage = open_stage(path)
    assert is_mesh_light(stage.GetPrimAtPath(lamp)) and not is_mesh_light(stage.GetPrimAtPath("/World/Floor"))
    scene = read_scene(stage)
    mesh_light, rect_light = sorted(scene.lights.area, key=lambda x: x.shape)
    assert mesh_light.shape == "mesh" and [m.path for m in scene.meshes].count(lamp) == 1   # geometry once
    np.testing.assert_allclose(mesh_light.scale, [3.0, 1.5, 0.75])       # materialGlowTintsLight
    p = np.array([0.1, 0.0, 0.05])
    got = lighting.light_coefficients(mesh_light, 4, at=p)[:, 0]
    want = lighting.light_coefficients(rect_light, 4, at=p)[:, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-3 * np.abs(want).max())
    # Above the quad (behind its emitting side) nothing; both ways once doubleSided.
    above = np.array([0.0, 3.0, 0.0])
    assert np.all(lighting.light_coefficients(mesh_light, 3, at=above) == 0.0)
    mesh_light.two_sided = True
    assert lighting.light_coefficients(mesh_light, 3, at=above)[0, 0] > 0.0
    # materialSyncMode independent: inputs:color alone (no tint).
    UsdLux.LightAPI(stage.GetPrimAtPath(lamp)).CreateMaterialSyncModeAttr("independent")
    (untinted,) = [x for x in read_scene(stage).lights.area if x.shape == "mesh"]
    np.testing.assert_allclose(untinted.scale, [3.0, 3.0, 3.0])


@pytest.mark.parametrize("kind,cone,warned", [("RectLight", 90.0, False), ("DiskLight", 60.0, True),
                                              ("SphereLight", 90.0, True), ("SphereLight", None, False)])
def test_shaping_warns_only_where_it_changes_something(stage_builder, kind, cone, warned):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    path = area_light(b, kind, "Light", translate=(0.0, 5.0, 0.0), facing=(0.0, -1.0, 0.0))
    prim = b.stage.GetPrimAtPath(path)
    if cone is not None:
        UsdLux.ShapingAPI.Apply(prim).CreateShapingConeAngleAttr(cone)
        UsdLux.ShapingAPI(prim).CreateShapingFocusAttr(0.0)
    scene = read_scene(b.save())
    assert any("shaping:cone:angle" in w for w in scene.warnings) == warned, scene.warnings


def test_a_close_light_is_warned_about_and_inspected(stage_builder):
    path = floor_stage(stage_builder(), kind="RectLight", translate=(0.0, 0.8, 0.0), width=1.0, height=1.0)
    scene = read_scene(path)
    assert any("is close to /World/Floor" in w for w in scene.warnings)
    (doc,) = [x for x in inspection.inspect_stage(path)["otherLights"] if x["type"] == "RectLight"]
    assert doc["supported"] and doc["closePrims"][0]["prim"] == "/World/Floor"
    far = read_scene(floor_stage(stage_builder("far.usda"), kind="RectLight", translate=(0.0, 20.0, 0.0)))
    assert not any("is close" in w for w in far.warnings)


def test_t1_hash_follows_the_area_light(stage_builder):
    path = floor_stage(stage_builder(), kind="SphereLight", translate=(0.0, 3.0, 0.0), radius=0.2)
    scene = read_scene(path)
    light = scene.lights.area[0]
    before = lighthash.light_distribution_hash(scene.lights)
    light.to_world = light.to_world.copy()
    light.to_world[0, 3] += 0.5
    assert lighthash.light_distribution_hash(scene.lights) != before


def glossy_stage(b, specular: float, metallic: float):
    b.mesh("Ball", meshes.uv_sphere(0.5, segments=24, rings=12),
           material=b.material("M", diffuse_color=(0.6, 0.6, 0.6), roughness=0.4, metallic=metallic))
    area_light(b, "SphereLight", "Lamp", translate=(2.0, 3.0, 4.0), radius=0.5, intensity=4.0, specular=specular)
    b.dome(intensity=0.5, name="Sky")
    b.stage.GetPrimAtPath("/World/Sky").CreateAttribute("inputs:specular", Sdf.ValueTypeNames.Float).Set(specular)
    b.camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0))
    return b.save()


def test_specular_zero_leaves_the_diffuse_light_and_zeroes_the_glossy(stage_builder, gl):
    scene = read_scene(glossy_stage(stage_builder("s0.usda"), 0.0, 1.0))
    assert lighting.has_specular_split(scene.lights)
    assert np.all(lighting.light_coefficients(scene.lights, 4, term="specular") == 0.0)
    one = read_scene(glossy_stage(stage_builder("s1.usda"), 1.0, 1.0))
    np.testing.assert_array_equal(lighting.light_coefficients(scene.lights, 4),
                                  lighting.light_coefficients(one.lights, 4))
    kw = dict(width=24, height=24, bands=4, background="black")
    frames = {}
    for spec in (0.0, 1.0):
        for metallic, method in ((1.0, "tp"), (1.0, "tpfl"), (0.0, "diffuse")):
            path = glossy_stage(stage_builder(f"g{spec}{metallic}{method}.usda"), spec, metallic)
            with Renderer(path, RenderSettings(method=method, **kw), gl=gl) as r:
                frames[spec, method] = r.render().color[..., :3].astype(np.float64)
    for method in ("tp", "tpfl"):
        assert frames[1.0, method].max() > 0.05 and np.all(frames[0.0, method] == 0.0), method
    np.testing.assert_array_equal(frames[0.0, "diffuse"], frames[1.0, "diffuse"])


def test_renderer_lights_each_prim_from_its_centre(stage_builder, gl):
    """An unbaked floor (unshadowed SH irradiance) under a disk light: every floor pixel is ρ/π·E(centre), E the
    SH irradiance of the light at the floor's box centre; moving the floor moves that point."""
    rho, bands = 0.5, 5
    kw = dict(width=32, height=32, bands=bands, method="diffuse", background="black")
    got = []
    for shift in (0.0, 1.5):
        b = stage_builder(f"floor{shift}.usda")
        b.mesh("Floor", meshes.plane(1.0), translate=(shift, 0.0, 0.0),
               material=b.material("Grey", diffuse_color=(rho,) * 3, specular_color=(0, 0, 0), roughness=1.0))
        area_light(b, "DiskLight", "Light", translate=(0.0, 2.0, 0.0), facing=(0.0, -1.0, 0.0), radius=0.5,
                   intensity=3.0)
        b.camera(eye=(shift, 3.0, 0.01), target=(shift, 0.0, 0.0))
        path = b.save()
        light = read_scene(path).lights.area[0]
        want = rho / math.pi * irradiance(lighting.light_coefficients(light, bands, at=(shift, 0.0, 0.0)), (0, 1, 0))
        with Renderer(path, RenderSettings(**kw), gl=gl) as r:
            frame = r.render()
        covered = frame.color[..., 3] == 1.0
        px = frame.color[..., 0][covered].astype(np.float64)
        assert covered.sum() > 100
        np.testing.assert_allclose(px, want, rtol=2e-5)
        got.append(want)
    assert got[1] < 0.8 * got[0]              # the shifted floor's centre sees the disk lower and farther


def test_reference_samples_the_disk_and_stops_short_of_it(stage_builder):
    """``prtusd reference`` on a floor patch on the disk's axis: ρ/π·E within its standard error; a ceiling
    above the light (hit by an unbounded shadow ray) does not shadow it; a blocker below it does."""
    R, h, L, rho = 0.5, 2.0, 3.0, 0.5
    E = math.pi * L * R * R / (h * h + R * R)
    kw = dict(width=6, height=6, spp=32, jobs=2, model="diffuse", background="black")
    out = {}
    for blocker in ("ceiling", "below"):
        b = stage_builder(f"ref_{blocker}.usda")
        b.mesh("Floor", meshes.plane(1.0), material=b.material("Grey", diffuse_color=(rho,) * 3,
                                                                  specular_color=(0, 0, 0), roughness=1.0))
        b.mesh("Blocker", meshes.plane(3.0), translate=(0.0, 3.0 if blocker == "ceiling" else 1.0, 0.0))
        area_light(b, "DiskLight", "Light", translate=(0.0, h, 0.0), facing=(0.0, -1.0, 0.0), radius=R, intensity=L)
        b.camera(eye=(0.0, 0.5, 0.001), target=(0.0, 0.0, 0.0), focal_length=2000.0)   # a ~1 mm patch
        img = reference.render(b.save(), reference.ReferenceSettings(**kw))
        m = img.color.reshape(-1, 3).astype(np.float64)
        se = np.sqrt(np.sum(img.stderr.reshape(-1, 3).astype(np.float64) ** 2, axis=0)) / m.shape[0]
        out[blocker] = (m.mean(0), se)
    mean, se = out["ceiling"]
    want = rho / math.pi * E
    assert np.all(np.abs(mean - want) <= MC_SIGMAS * se + 1e-6 * want), (mean, want, se)
    assert np.all(out["below"][0] == 0.0)
