"""Textured UsdPreviewSurface inputs, primvar readers, cutouts and emission (docs/materials.md).

- Reading: roughness, metallic, opacity, emissiveColor and normal from ``UsdUVTexture`` (single-channel
  outputs, ``UsdTransform2d``, the reader's primvar), ``opacityThreshold``, ``diffuseColor`` from a
  ``UsdPrimvarReader_float3`` at every interpolation; occlusion ignored without a warning.
- Each textured input changes what is drawn or traced where a constant would not: a half/half texture
  gives two different values where the constant gives one (renderer and reference agree).
- Cutouts: the bake's visibility passes the cut texels (the shadow ratio equals the opaque coverage),
  the renderer discards them, and the card's pixels match the reference.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import OpenImageIO as oiio
import pytest
from pxr import Gf, Sdf, UsdGeom, UsdLux, UsdShade, Vt

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.core.progress import RecordingReporter
from prtusd.geometry.raytrace import Tracer
from prtusd.reference.integrator import Integrator
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath.sampling import cosine_directions
from prtusd.store.provenance import OcclusionIndex
from prtusd.testing import looks
from prtusd.testing.meshes import MeshData, plane, uv_sphere
from prtusd.usd.mattable import material_table
from prtusd.usd.material import Material
from prtusd.usd.mtlx import map_inputs
from prtusd.usd.stage import open_stage, read_scene

STRIPES = 16        #: alternating opaque / clear columns of the cutout card (coverage 1/2)


def write_image(path, pixels: np.ndarray) -> str:
    """An 8-bit image (H, W, C) in [0, 1]; row 0 the top."""
    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(w, h, c, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)      # straight alpha as given (no un-premultiply)
    out.open(str(path), spec)
    out.write_image(np.round(np.clip(pixels, 0, 1) * 255).astype(np.uint8))
    out.close()
    return str(path)


def halves(path, left, right, channels: int = 4) -> str:
    """A 2×2 image: the left column ``left``, the right ``right`` (per channel)."""
    px = np.zeros((2, 2, channels))
    px[:, 0], px[:, 1] = left, right
    return write_image(path, px)


def stripes(path, count: int = STRIPES) -> str:
    """RGBA: white, alpha alternating 1, 0 over ``count`` columns (1 row)."""
    px = np.ones((1, count, 4))
    px[0, :, 3] = np.arange(count) % 2 == 0
    return write_image(path, px)


def _floor_view(b, material, *, dome=1.0, half=1.0):
    b.mesh("Floor", plane(half), material=material)
    if dome is not None:
        b.dome(intensity=dome)
    b.camera(eye=(0.0, 3.0, 0.001), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0))
    return b


def _halves_of(frame_or_img, width):
    img = frame_or_img
    h = img.shape[0]
    band = img[h // 3: 2 * h // 3]
    return band[:, width // 8: width // 4].reshape(-1, img.shape[-1]), \
        band[:, 3 * width // 4: 7 * width // 8].reshape(-1, img.shape[-1])


# ------------------------------------------------------------------ reading


def test_textured_inputs_transform_and_primvar_reader_are_read(stage_builder, stage_dir):
    b = stage_builder("read.usda")
    mat = b.material("Pbr", diffuse_color=(0.5, 0.5, 0.5))
    tex = halves(stage_dir / "orm.png", (1.0, 0.2, 0.0, 1.0), (0.0, 0.9, 1.0, 0.5))
    looks.texture_input(b, mat, "roughness", tex, output="g", source_color_space="raw")
    looks.texture_input(b, mat, "metallic", tex, output="b", source_color_space="raw", transform=((2, 2), 90, (0.5, 0)))
    looks.texture_input(b, mat, "opacity", tex, output="a")
    looks.texture_input(b, mat, "emissiveColor", tex)
    looks.texture_input(b, mat, "normal", tex, scale=(2, 2, 2, 1), bias=(-1, -1, -1, 0), source_color_space="raw")
    looks.texture_input(b, mat, "occlusion", tex, output="r")
    looks.surface_input(b, mat, "opacityThreshold", 0.3)
    b.dome(intensity=1.0)
    col = b.material("Col", diffuse_color=(0.1, 0.2, 0.3))
    looks.primvar_color(b, col, "displayColor")
    b.mesh("A", plane(1.0), material=mat)
    for interp, values in (("constant", [(1, 0, 0)]), ("uniform", [(0, 1, 0), (0, 0, 1)]),
                           ("vertex", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)]),
                           ("faceVarying", [(i / 6, 0, 0) for i in range(6)])):
        b.mesh(f"C_{interp}", plane(1.0, center=(3, 0, 0)), material=col)
        pv = UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(f"{b.root}/C_{interp}")).CreatePrimvar(
            "displayColor", Sdf.ValueTypeNames.Color3fArray, interp)
        pv.Set(Vt.Vec3fArray([tuple(map(float, v)) for v in values]))
    recorder = RecordingReporter()
    scene = read_scene(open_stage(str(b.save())), report=recorder)
    assert not recorder.warnings, recorder.warnings                  # occlusion: ignored by policy, silently
    pbr = next(m for m in scene.materials if m.path and m.path.endswith("Pbr"))
    assert set(pbr.textures) == {"roughness", "metallic", "opacity", "emissiveColor", "normal"}
    assert pbr.textures["roughness"].output == "g" and pbr.opacity_threshold == pytest.approx(0.3)
    np.testing.assert_allclose(pbr.textures["metallic"].st_of(np.array([[0.25, 0.0]])), [[0.5, 0.5]], atol=1e-6)
    table = material_table(scene.materials)
    mi = scene.materials.index(pbr)
    st = np.array([[0.25, 0.5], [0.75, 0.5]])                        # the left, the right column
    np.testing.assert_allclose(table.values(np.array([mi, mi]), st, "roughness"), [0.2, 0.9], atol=2e-3)
    np.testing.assert_allclose(table.values(np.array([mi, mi]), st, "opacity"), [1.0, 0.5], atol=3e-3)
    emission = table.values(np.array([mi, mi]), st, "emission")
    np.testing.assert_allclose(emission[0], [1.0, 0.2 ** 2.2, 0.0], atol=0.02)   # 8-bit RGBA: sRGB decoded
    by_path = {m.path.rsplit("/", 1)[-1]: m for m in scene.meshes}
    expect = {"constant": np.tile([1, 0, 0], (6, 1)),
              "uniform": np.array([(0, 1, 0)] * 3 + [(0, 0, 1)] * 3),
              "vertex": np.array([(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0), (0, 0, 1), (1, 1, 1)]),
              "faceVarying": np.array([(i / 6, 0, 0) for i in range(6)])}
    for interp, want in expect.items():
        np.testing.assert_allclose(by_path[f"C_{interp}"].primvars["displayColor"], want, atol=1e-6)


# ------------------------------------------------------------------ each textured input, drawn


@pytest.mark.parametrize("name", ["emissiveColor", "metallic", "diffuseColor-primvar", "opacity-cutout"])
def test_each_textured_input_splits_the_floor_as_the_reference(gl, stage_builder, stage_dir, name):
    """A floor whose input is a half/half texture (or a per-vertex primvar): its two halves differ as
    the reference says; read as its constant both halves would be equal."""
    b = stage_builder(f"{name}.usda")
    mat = b.material("M", diffuse_color=(0.5, 0.5, 0.5), roughness=0.6)
    dome = 1.0
    if name == "emissiveColor":
        looks.texture_input(b, mat, name, halves(stage_dir / "e.png", (1, 0.5, 0, 1), (0, 0, 0, 1)), wrap="clamp")
        dome = 0.0
    elif name == "metallic":    # a sun off the mirror direction: the metal half is dark, the dielectric lit
        b.distant(intensity=3.0, angle=1.0, normalize=True, direction=(0.6, 0.8, 0.0))
        dome = 0.0
        looks.texture_input(b, mat, name, halves(stage_dir / "m.png", 0.0, 1.0, 1), output="r", wrap="clamp")
    elif name == "opacity-cutout":
        looks.texture_input(b, mat, "opacity", halves(stage_dir / "o.png", (1, 1, 1, 1), (1, 1, 1, 0)), output="a", wrap="clamp")
        looks.surface_input(b, mat, "opacityThreshold", 0.5)
    else:
        looks.primvar_color(b, mat, "displayColor")
    _floor_view(b, mat, dome=dome)
    if name == "diffuseColor-primvar":
        pv = UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(f"{b.root}/Floor")).CreatePrimvar(
            "displayColor", Sdf.ValueTypeNames.Color3fArray, "vertex")
        pv.Set(Vt.Vec3fArray([(0.9, 0.1, 0.1), (0.1, 0.1, 0.9), (0.1, 0.1, 0.9), (0.9, 0.1, 0.1)]))
    path = b.save()
    kw = dict(width=48, height=48, background="black")
    ref = reference.render(path, reference.ReferenceSettings(spp=16, jobs=2, lobe="phong", **kw))   # TP's lobe
    with Renderer(path, RenderSettings(method="tp", **kw), None, gl=gl) as r:
        frame = r.render()
    ours = _halves_of(frame.color[..., :3].astype(np.float64), 48)
    theirs = _halves_of(ref.color[..., :3].astype(np.float64), 48)
    left, right = ours[0].mean(0), ours[1].mean(0)
    np.testing.assert_allclose(left, theirs[0].mean(0), rtol=0.08, atol=0.01)
    np.testing.assert_allclose(right, theirs[1].mean(0), rtol=0.08, atol=0.01)
    assert np.abs(left - right).max() > 0.05 + 0.1 * np.abs(left).max()     # the halves differ
    if name == "opacity-cutout":
        assert np.all(ours[1] == 0.0) and np.all(theirs[1] == 0.0)         # cut: the black background


def test_textured_roughness_reaches_the_reference_brdf(stage_builder, stage_dir):
    """The reference's GGX takes α = roughness² per point from the texture (0.2 left, 0.9 right)."""
    b = stage_builder("rough.usda")
    mat = b.material("M", roughness=0.5)
    looks.texture_input(b, mat, "roughness", halves(stage_dir / "r.png", 0.2, 0.9, 1), output="r")
    path = _floor_view(b, mat).save()
    scene = read_scene(open_stage(str(path)))
    integ = Integrator(scene, reference.ReferenceSettings(spp=1), RecordingReporter())
    dirs = np.tile([0.0, -1.0, 0.0], (2, 1))
    hits = integ.intersect(np.array([[-0.5, 1, 0], [0.5, 1, 0]], np.float32), dirs)
    surf = integ.surface(hits, np.ones(2, bool), dirs)
    np.testing.assert_allclose(surf.brdf.alpha, np.array([0.2, 0.9]) ** 2, rtol=0.02)


# ------------------------------------------------------------------ cutouts


def _card_stage(b, card_png, *, threshold, sky=None):
    """A floor, a striped card standing over it (facing the camera on +z) and a sphere behind it."""
    mat = b.material("Card", diffuse_color=(0.8, 0.8, 0.8))
    looks.texture_input(b, mat, "opacity", card_png, output="a", wrap="clamp")
    looks.texture_input(b, mat, "diffuseColor", card_png, wrap="clamp")
    looks.surface_input(b, mat, "opacityThreshold", float(threshold))
    floor = b.material("Floor", diffuse_color=(0.6, 0.6, 0.6))
    ball = b.material("Ball", diffuse_color=(0.7, 0.3, 0.3))
    b.mesh("Floor", plane(2.0), material=floor)
    b.mesh("Card", plane(0.5, up_axis="Z", center=(0.0, 0.75, 0.0)), material=mat)
    b.mesh("Ball", uv_sphere(0.35, segments=24, rings=12), material=ball, translate=(0.2, 0.35, -0.8))
    b.dome(intensity=1.0, texture=sky) if sky is not None else b.dome(intensity=1.0)
    b.camera(eye=(0.0, 0.8, 2.6), target=(0.0, 0.6, 0.0))
    return b.save()



def test_cut_card_shadow_ratio_is_its_coverage(stage_builder, stage_dir):
    """Occlusion over a floor patch under the card, by the bake's visibility (cosine-weighted rays of
    :meth:`Tracer.occluded`): striped / opaque equals the coverage 1/2 within ±0.02."""
    png = stripes(stage_dir / "stripes.png")
    occ = {}
    for kind, threshold in (("striped", 0.5), ("opaque", 0.0)):
        scene = read_scene(open_stage(str(_card_stage(stage_builder(f"{kind}.usda"), png, threshold=threshold))))
        tracer = Tracer(scene)
        assert (tracer.cut is not None) == (threshold > 0)
        gx, gz = np.meshgrid(np.linspace(-0.3, 0.3, 7), np.linspace(0.05, 0.35, 4))
        pts = np.stack([gx.ravel(), np.full(gx.size, 1e-3), gz.ravel()], 1)
        n = 4096
        u = np.random.default_rng(3).random((1, n, 2))
        dirs = cosine_directions(u, np.array([[0.0, 1.0, 0.0]]))[0].astype(np.float32)   # about +y
        origins = np.repeat(pts, n, axis=0).astype(np.float32)
        hit = tracer.occluded(origins, np.tile(dirs, (len(pts), 1)))
        ball_free = ~Tracer(_without_card(scene)).occluded(origins, np.tile(dirs, (len(pts), 1)))
        occ[kind] = float((hit & ball_free).mean())
    assert occ["opaque"] > 0.1
    assert abs(occ["striped"] / occ["opaque"] - 0.5) < 0.02, occ


def _without_card(scene):
    return replace(scene, meshes=[m for m in scene.meshes if not m.path.endswith("Card")])


def test_cut_card_pixels_match_the_reference(gl, stage_builder, stage_dir, sky_exr):
    """Bake (T0 through the cut texels), render (cut fragments discarded) and the reference (rays
    through the cut texels): the card's pixels within 8 % relative RMSE."""
    png = stripes(stage_dir / "stripes.png", 6)     # stripes several pixels wide (MSAA edges are 4 samples)
    path = _card_stage(stage_builder("card.usda"), png, threshold=0.5, sky=sky_exr)
    out = stage_dir / "card_baked.usda"
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=48, samples=64, bands=5, jobs=2))
    kw = dict(width=80, height=60, background="black")
    ref = reference.render(path, reference.ReferenceSettings(spp=512, jobs=2, model="diffuse", **kw))
    with Renderer(out, RenderSettings(method="diffuse", **kw), None, gl=gl) as r:
        frame = r.render()
    opaque = _card_stage(stage_builder("card_opaque.usda"), png, threshold=0.0, sky=sky_exr)
    with Renderer(opaque, RenderSettings(method="diffuse", **kw), None, gl=gl) as r:
        whole = r.render()
    scene = read_scene(open_stage(str(path)))
    card_id = [m.path for m in scene.meshes].index(f"{scene.meshes[0].path.rsplit('/', 1)[0]}/Card")
    silhouette = whole.aovs["primId"][..., 0] == card_id
    shown = frame.aovs["primId"][..., 0] == card_id
    assert silhouette.sum() > 300 and 0.3 < shown.sum() / silhouette.sum() < 0.7   # the stripes are cut
    a = frame.color[..., :3].astype(np.float64)[silhouette]
    b = ref.color[..., :3].astype(np.float64)[silhouette]
    err = math.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2))
    noise = math.sqrt(np.sum(ref.stderr.astype(np.float64)[silhouette] ** 2) / np.sum(b ** 2))
    assert noise < 0.04                  # measured 0.035: the 8 % below is mostly PRT's own error
    assert err < 0.08, (err, noise)


def test_a_mesh_light_is_not_counted_again_as_emission(stage_builder):
    """The same emissive material on a MeshLightAPI mesh (a light) emits nothing as a surface."""
    b = stage_builder("meshlight.usda")
    mat = b.material("Glow", diffuse_color=(0.5, 0.5, 0.5))
    looks.surface_input(b, mat, "emissiveColor", (2.0, 1.0, 0.5))
    b.mesh("Surface", plane(1.0), material=mat)
    light = b.mesh("Lamp", plane(1.0, center=(3, 0, 0)), material=mat)
    UsdLux.MeshLightAPI.Apply(b.stage.GetPrimAtPath(light))
    b.dome(intensity=1.0)
    scene = read_scene(open_stage(str(b.save())))
    emitted = {m.path.rsplit("/", 1)[-1]: scene.materials[int(m.face_material[0])].emissive_color
               for m in scene.meshes}
    np.testing.assert_allclose(emitted["Surface"], [2.0, 1.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(emitted["Lamp"], 0.0)


def test_a_changed_cutout_changes_the_geometry_the_bake_hashes(stage_builder, stage_dir):
    """The occlusion index's geometry hash of the card (what every reaching prim's T0 hash holds) folds
    in its cutout: threshold and opacity texture; the floor's is untouched."""
    hashes = {}
    cases = (("a", stripes(stage_dir / "s16.png"), 0.5), ("b", stripes(stage_dir / "s6.png", 6), 0.5),
             ("c", stripes(stage_dir / "s16.png"), 0.0))
    for name, png, threshold in cases:
        index = OcclusionIndex(read_scene(open_stage(str(_card_stage(stage_builder(f"{name}.usda"), png,
                                                                              threshold=threshold)))))
        hashes[name] = {p.rsplit("/", 1)[-1]: h for p, h in index.geometry.items()}
    assert len({h["Card"] for h in hashes.values()}) == 3
    assert len({h["Floor"] for h in hashes.values()}) == 1


# ------------------------------------------------------------------ MaterialX against the reference


def _ball(b, bind):
    mesh = b.mesh("Ball", uv_sphere(0.5, segments=32, rings=16), translate=(0.0, 0.5, 0.0))
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 0.5, 1.6), target=(0.0, 0.5, 0.0))
    bind(b, b.stage.GetPrimAtPath(mesh))
    return b.save()


def test_a_standard_surface_ball_matches_the_reference_as_its_preview_surface_twin(gl, stage_builder):
    """base 1, base_color (0.7, 0.3, 0.3), specular 0 (F0 = 0 through the specular workflow), emission
    read: the ball's pixels within 4 % relative RMSE of the reference with TP's cosⁿ lobe, as the
    UsdPreviewSurface ball (both measured 2-3 %; against the GGX reference both miss by the same 8.8 %, the
    glossy lobe's approximation at the rim, not the mapping)."""
    def mtlx(b, prim):
        mat = UsdShade.Material.Define(b.stage, "/World/Looks/Ss")
        sh = UsdShade.Shader.Define(b.stage, "/World/Looks/Ss/Surface")
        sh.CreateIdAttr("ND_standard_surface_surfaceshader")
        sh.CreateInput("base", Sdf.ValueTypeNames.Float).Set(1.0)
        sh.CreateInput("base_color", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.7, 0.3, 0.3))
        sh.CreateInput("specular", Sdf.ValueTypeNames.Float).Set(0.0)
        mat.CreateSurfaceOutput("mtlx").ConnectToSource(sh.CreateOutput("out", Sdf.ValueTypeNames.Token))
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)

    def preview(b, prim):
        mat = b.material("Ups", diffuse_color=(0.7, 0.3, 0.3), roughness=0.2, specular_color=(0.0, 0.0, 0.0))
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(UsdShade.Material(b.stage.GetPrimAtPath(mat)))

    kw = dict(width=64, height=64, background="black")
    errors = {}
    for name, bind in (("mtlx", mtlx), ("preview", preview)):
        path = _ball(stage_builder(f"{name}.usda"), bind)
        scene = read_scene(open_stage(str(path)))
        m = scene.materials[int(scene.meshes[0].face_material[0])]
        assert m.use_specular_workflow and np.allclose(m.specular_color, 0.0), name
        ref = reference.render(path, reference.ReferenceSettings(spp=384, jobs=2, lobe="phong", **kw))
        with Renderer(path, RenderSettings(method="tp", **kw), None, gl=gl) as r:
            frame = r.render()
        ball = (frame.aovs["primId"][..., 0] >= 0) & (ref.alpha == 1.0)
        a, b = frame.color[..., :3].astype(np.float64)[ball], ref.color[..., :3].astype(np.float64)[ball]
        errors[name] = math.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2))
        noise = math.sqrt(np.sum(ref.stderr.astype(np.float64)[ball] ** 2) / np.sum(b ** 2))
        assert ball.sum() > 1000 and noise < 0.02
    assert max(errors.values()) < 0.04, errors


def test_materialx_emission_and_specular_weight_are_mapped():
    warned = []
    out = map_inputs("standard_surface", {"emission": 2.0, "emission_color": (1.0, 0.5, 0.25), "specular": 0.5},
                     None, "/M", {"emission", "emission_color", "specular"}, warned.append, lambda p: Material(path=p))
    np.testing.assert_allclose(out.emissive_color, [2.0, 1.0, 0.5])
    np.testing.assert_allclose(out.specular_color, 0.5 * 0.04)
    assert not warned
