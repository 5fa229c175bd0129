"""MaterialX materials read onto prtusd's model, and colour textures read with straight alpha.

- A USD-encoded ``standard_surface`` (the ``mtlx`` render context) gives its
  base colour (``base · base_color``), metalness, roughness and IOR; an
  authored input the model has no place for (``coat``) is named once.
- An OpenPBR surface with nothing authored takes the node's defaults.
- A material prim that references a ``.mtlx`` document (usd-core cannot
  compose it: the prim stays typeless) is read through the MaterialX
  package; a red ball renders red, not the fallback grey.
- An image node on the base colour becomes the diffuse texture.
- A PNG whose alpha is 0 in stripes keeps its RGB there (OpenImageIO would
  associate alpha and read black).
"""

from __future__ import annotations

import MaterialX as mx
import numpy as np
import OpenImageIO as oiio
from pxr import Sdf, Usd, UsdShade

from prtusd.core.progress import RecordingReporter
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing.meshes import uv_sphere
from prtusd.testing.stages import StageBuilder
from prtusd.usd.material import UVTexture, load_albedo_texture
from prtusd.usd.stage import open_stage, read_scene

RED = (0.8, 0.1, 0.1)


def _ball_stage(path, bind):
    """A ball with a camera and a dome; ``bind(stage, mesh prim)`` authors and binds its material."""
    b = StageBuilder(path)
    mesh = b.mesh("Ball", uv_sphere(0.5, segments=24, rings=12), translate=(0.0, 0.5, 0.0))
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 0.5, 3.0), target=(0.0, 0.5, 0.0))
    bind(b.stage, b.stage.GetPrimAtPath(mesh))
    return b.save()


def _mtlx_material(stage, path, shader_id, inputs, image=None):
    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/Surface")
    shader.CreateIdAttr(shader_id)
    for name, (kind, value) in inputs.items():
        shader.CreateInput(name, kind).Set(value)
    if image is not None:
        tex = UsdShade.Shader.Define(stage, f"{path}/Image")
        tex.CreateIdAttr("ND_image_color3")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(str(image)))
        out = tex.CreateOutput("out", Sdf.ValueTypeNames.Color3f)
        shader.CreateInput("base_color", Sdf.ValueTypeNames.Color3f).ConnectToSource(out)
    surface = shader.CreateOutput("out", Sdf.ValueTypeNames.Token)
    material.CreateSurfaceOutput("mtlx").ConnectToSource(surface)
    return material


def _read(path):
    recorder = RecordingReporter()
    scene = read_scene(open_stage(str(path)), report=recorder)
    (mesh,) = scene.meshes
    return scene.materials[int(mesh.face_material[0])], recorder.warnings


def test_usd_encoded_standard_surface(tmp_path):
    def bind(stage, prim):
        mat = _mtlx_material(stage, "/World/Looks/Red", "ND_standard_surface_surfaceshader", {
            "base": (Sdf.ValueTypeNames.Float, 1.0), "base_color": (Sdf.ValueTypeNames.Color3f, RED),
            "metalness": (Sdf.ValueTypeNames.Float, 0.3), "specular_roughness": (Sdf.ValueTypeNames.Float, 0.25),
            "specular_IOR": (Sdf.ValueTypeNames.Float, 1.4), "coat": (Sdf.ValueTypeNames.Float, 0.5)})
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)
    material, warnings = _read(_ball_stage(tmp_path / "ss.usda", bind))
    np.testing.assert_allclose(material.diffuse_color, RED, rtol=1e-6)
    assert (material.metallic, material.roughness, material.ior) == (np.float32(0.3), np.float32(0.25),
                                                                     np.float32(1.4))
    assert material.source == "MaterialX standard_surface"
    assert [w for w in warnings if "coat" in w and "not mapped" in w]



def test_usd_encoded_preview_surface_clearcoat(tmp_path):
    """ND_UsdPreviewSurface's clearcoat and clearcoatRoughness map onto the material (not warned about)."""
    def bind(stage, prim):
        mat = _mtlx_material(stage, "/World/Looks/Coat", "ND_UsdPreviewSurface_surfaceshader", {
            "diffuseColor": (Sdf.ValueTypeNames.Color3f, RED), "clearcoat": (Sdf.ValueTypeNames.Float, 0.75),
            "clearcoatRoughness": (Sdf.ValueTypeNames.Float, 0.2)})
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)
    material, warnings = _read(_ball_stage(tmp_path / "coat.usda", bind))
    assert (material.clearcoat, material.clearcoat_roughness) == (np.float32(0.75), np.float32(0.2))
    assert not [w for w in warnings if "clearcoat" in w]

def test_open_pbr_defaults_and_image_base_colour(tmp_path):
    image = tmp_path / "checker.png"
    px = np.zeros((4, 4, 3), np.uint8)
    px[::2, ::2] = 255
    out = oiio.ImageOutput.create(str(image))
    out.open(str(image), oiio.ImageSpec(4, 4, 3, "uint8"))
    out.write_image(px)
    out.close()

    def bind(stage, prim):
        mat = _mtlx_material(stage, "/World/Looks/Pbr", "ND_open_pbr_surface_surfaceshader", {}, image=image)
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)
    material, _ = _read(_ball_stage(tmp_path / "pbr.usda", bind))
    assert material.source == "MaterialX open_pbr_surface"
    assert material.roughness == 0.3 and material.metallic == 0.0
    assert material.diffuse_texture is not None and material.diffuse_texture.file.endswith("checker.png")
    assert material.diffuse_texture.st_primvar == "st"


def test_a_referenced_mtlx_document_renders_red(tmp_path, gl):
    doc = mx.createDocument()
    node = doc.addNode("standard_surface", "SR_red", "surfaceshader")
    node.setInputValue("base", 1.0)
    node.setInputValue("base_color", mx.Color3(*RED))
    node.setInputValue("specular_roughness", 0.6)
    doc.addMaterialNode("M_red", node)
    mx.writeToXmlFile(doc, str(tmp_path / "looks.mtlx"))

    def bind(stage, prim):
        looks = stage.DefinePrim("/World/Looks/M_red")
        looks.GetReferences().AddReference("./looks.mtlx", "/MaterialX/Materials/M_red")
        UsdShade.MaterialBindingAPI.Apply(prim).GetDirectBindingRel().SetTargets([looks.GetPath()])
    path = _ball_stage(tmp_path / "ref.usda", bind)
    stage = Usd.Stage.Open(str(path))
    assert not stage.GetPrimAtPath("/World/Looks/M_red").IsA(UsdShade.Material)   # usd-core cannot compose it
    material, _ = _read(path)
    np.testing.assert_allclose(material.diffuse_color, RED, rtol=1e-6)
    assert material.roughness == np.float32(0.6)
    with Renderer(str(path), RenderSettings(width=96, height=54), None, gl=gl) as r:
        frame = r.render(None)
        ball = frame.aovs["primId"][..., 0] >= 0
    rgb = frame.color[..., :3][ball]
    assert ball.sum() > 200 and rgb[:, 0].mean() > 4 * rgb[:, 1].mean()


def test_colour_textures_keep_their_rgb_where_alpha_is_zero(tmp_path):
    path = tmp_path / "card.png"
    px = np.zeros((8, 8, 4), np.uint8)
    px[..., :3] = (51, 153, 230)
    px[:, ::2, 3] = 255                                     # alpha stripes: 255, 0, 255, 0, …
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(8, 8, 4, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)
    out.open(str(path), spec)
    out.write_image(px)
    out.close()
    texels = load_albedo_texture(UVTexture(file=str(path), source_color_space="raw"))
    np.testing.assert_allclose(texels[..., :3], np.broadcast_to(np.array([51, 153, 230]) / 255, (8, 8, 3)),
                               atol=1e-6)
    np.testing.assert_array_equal(texels[0, :, 3], np.tile([1.0, 0.0], 4))


def test_unauthored_inputs_take_the_nodes_defaults_and_an_ancestor_reference_is_found(tmp_path):
    """MaterialX 1.39's standard_surface: base 1, base_color 0.8 (read from the package's own node
    definition); a document referenced on /World/Looks and bound as /World/Looks/M_grey is found."""
    lib = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), lib)
    nodedef = lib.getNodeDef("ND_standard_surface_surfaceshader")
    expected = float(nodedef.getInput("base").getValue()) * np.array(tuple(nodedef.getInput("base_color").getValue()))
    doc = mx.createDocument()
    node = doc.addNode("standard_surface", "SR_grey", "surfaceshader")
    node.setInputValue("metalness", 0.5)
    doc.addMaterialNode("M_grey", node)
    mx.writeToXmlFile(doc, str(tmp_path / "grey.mtlx"))

    def bind(stage, prim):
        looks = stage.DefinePrim("/World/Looks")
        looks.GetReferences().AddReference("./grey.mtlx", "/MaterialX/Materials")
        UsdShade.MaterialBindingAPI.Apply(prim).GetDirectBindingRel().SetTargets(["/World/Looks/M_grey"])
    material, _ = _read(_ball_stage(tmp_path / "anc.usda", bind))
    np.testing.assert_allclose(material.diffuse_color, expected, rtol=1e-6)
    assert material.metallic == 0.5
