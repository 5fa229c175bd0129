"""``bake --preview``: the baked look as a preview-purpose material, read back with plain ``pxr``.

The floating sphere over a floor is baked with ``--preview`` (T0, and T1 with
``--bounces 1``). With plain ``pxr``, ``ComputeBoundMaterial`` with the
preview purpose finds an unlit UsdPreviewSurface whose emissive texture,
read at the ``prtUV`` primvar, gives at known floor points (pixel centres
unprojected from the depth AOV) what ``render --method diffuse --sun prt``
draws there, shadow included, under a dome or a sun alone; the full-purpose binding is still the stage's own
material. ``check`` validates it (a dome made brighter makes the look
stale, and so does turning the prims together), ``package`` keeps it, a bake without ``--preview`` removes it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import OpenImageIO as oiio
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdLux, UsdShade

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath.texlookup import sample_st
from prtusd.testing.stages import sphere_over_plane

PRTUSD = [sys.executable, "-m", "prtusd"]
BAKE = ["--resolution", "64", "--samples", "64", "--bands", "3", "--preview"]


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("preview")
    sphere_over_plane(root / "scene.usda", radius=0.5, height=0.8, floor_color=(0.7, 0.6, 0.5))
    sun = Sdf.Layer.CreateNew(str(root / "sun.usda"))               # the dome off, a 5° sun on
    sun.subLayerPaths.append("./scene.usda")
    stage = Usd.Stage.Open(sun)
    UsdLux.DomeLight(stage.GetPrimAtPath("/World/DomeLight")).GetIntensityAttr().Set(0.0)
    light = UsdLux.DistantLight.Define(stage, "/World/Sun")
    light.CreateIntensityAttr(2.0)
    light.CreateAngleAttr(5.0)
    UsdGeom.Xformable(light).AddRotateXYZOp().Set((-50.0, 30.0, 0.0))
    sun.Save()
    for name, src, extra in (("b0", "scene", []), ("b1", "scene", ["--bounces", "1"]), ("bs", "sun", [])):
        got = run("bake", root / f"{src}.usda", "-o", root / f"{name}.usda", *BAKE, *extra, "--json")
        assert got.returncode == 0, got.stderr
    return root


def _floor_points(frame, view, mask):
    """World points of the pixel centres in ``mask`` (from the eye depth AOV)."""
    h, w = mask.shape
    rows, cols = np.nonzero(mask)
    ndc = np.stack([(cols + 0.5) / w * 2 - 1, 1 - (rows + 0.5) / h * 2, np.ones_like(rows, float),
                    np.ones_like(rows, float)], axis=1)
    far = ndc @ np.linalg.inv(view.view_proj).T
    far = far[:, :3] / far[:, 3:]
    dirs = far - view.eye
    depth = frame.aovs["depth"][rows, cols, 0]
    t = depth / (dirs @ view.forward)
    return view.eye + dirs * t[:, None], rows, cols


def _uv_on_floor(stage, points):
    """prtUV at world ``points`` of the 2-triangle floor (barycentric in x, z)."""
    prim = stage.GetPrimAtPath("/World/Floor")
    mesh = UsdGeom.Mesh(prim)
    pts = np.array(mesh.GetPointsAttr().Get(), float)
    idx = np.array(mesh.GetFaceVertexIndicesAttr().Get())
    uv = np.array(UsdGeom.PrimvarsAPI(prim).GetPrimvar("prtUV").Get(), float)   # faceVarying, per corner
    out = np.full((len(points), 2), np.nan)
    for tri in ((0, 1, 2), (3, 4, 5)):
        a, b, c = (pts[idx[i]][[0, 2]] for i in tri)
        m = np.array([b - a, c - a]).T
        lam = np.linalg.solve(m, (points[:, [0, 2]] - a).T).T
        bary = np.column_stack([1 - lam.sum(1), lam])
        inside = (bary >= -1e-9).all(1)
        out[inside] = bary[inside] @ uv[list(tri)]
    return out


@pytest.mark.parametrize("name,bounces", [("b0", 0), ("b1", 1), ("bs", 0)])
def test_the_preview_look_is_the_diffuse_render(baked, gl, name, bounces):
    stage = Usd.Stage.Open(str(baked / f"{name}.usda"))
    floor = stage.GetPrimAtPath("/World/Floor")
    binding = UsdShade.MaterialBindingAPI(floor)
    material, _ = binding.ComputeBoundMaterial(UsdShade.Tokens.preview)
    full, _ = binding.ComputeBoundMaterial(UsdShade.Tokens.full)
    assert material and full and str(full.GetPath()).endswith("/FloorMat")
    assert str(material.GetPath()).startswith("/World/PrtPreview/")
    surface = material.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    assert tuple(surface.GetInput("diffuseColor").Get()) == (0.0, 0.0, 0.0)
    assert surface.GetInput("useSpecularWorkflow").Get() == 1
    texture = surface.GetInput("emissiveColor").GetConnectedSources()[0][0].source
    shader = UsdShade.Shader(texture.GetPrim())
    assert shader.GetIdAttr().Get() == "UsdUVTexture"
    reader = UsdShade.Shader(shader.GetInput("st").GetConnectedSources()[0][0].source.GetPrim())
    assert reader.GetInput("varname").Get() == "prtUV"
    path = shader.GetInput("file").Get().resolvedPath
    image = oiio.ImageBuf(path).get_pixels(oiio.FLOAT)

    settings = RenderSettings(width=240, height=135, method="diffuse", bounces=bounces, msaa=1, aov="depth",
                              sun="prt")                           # a look holds the suns in SH, as --sun prt
    with Renderer(str(baked / f"{name}.usda"), settings, None, gl=gl) as r:
        frame = r.render(None)
        floor_id = next(m.prim_id for m in r.index.current.meshes if m.path == "/World/Floor")
    mask = (frame.aovs["primId"][..., 0] == floor_id)
    mask[:, :2] = mask[:, -2:] = mask[:2] = mask[-2:] = False
    points, rows, cols = _floor_points(frame, frame.view, mask)
    uv = _uv_on_floor(stage, points)
    ok = ~np.isnan(uv[:, 0])
    assert ok.mean() > 0.99 and ok.sum() > 2000
    look = sample_st(image, uv[ok])
    drawn = frame.color[rows[ok], cols[ok], :3]
    rel = np.abs(look - drawn).max(1) / drawn.max(1)
    assert np.median(rel) < 0.005 and np.quantile(rel, 0.99) < 0.03, (np.median(rel), np.quantile(rel, 0.99))
    assert drawn[:, 0].min() < 0.8 * drawn[:, 0].max()                # the sphere's shadow is in it


def test_turning_the_prims_together_makes_the_look_stale(baked):
    """T0 is frame-relative (still fresh when everything turns together); the look is not."""
    turned = Sdf.Layer.CreateNew(str(baked / "turned.usda"))
    turned.subLayerPaths.append("./b0.usda")
    stage = Usd.Stage.Open(turned)
    for path in ("/World/Floor", "/World/Sphere"):
        xf = UsdGeom.Xformable(stage.GetPrimAtPath(path))
        order = [o.GetOpName() for o in xf.GetOrderedXformOps()]
        op = xf.AddRotateYOp(opSuffix="turn")
        op.Set(90.0)
        xf.GetXformOpOrderAttr().Set([op.GetOpName(), *order])
    turned.Save()
    check = run("check", baked / "turned.usda")
    assert check.returncode == 1
    lines = [line for line in check.stdout.splitlines() if line.startswith("ERROR") and "[prtusd:" in line]
    assert {line.split()[1].rstrip(":") for line in lines} == {"/World/Floor", "/World/Sphere"}
    assert all("stale preview look" in line and "orientation to the lights" in line for line in lines)


def test_check_validates_package_keeps_and_a_plain_bake_removes_it(baked, tmp_path):
    assert run("check", baked / "b0.usda").returncode == 0
    brighter = Sdf.Layer.CreateNew(str(baked / "brighter.usda"))
    brighter.subLayerPaths.append("./b0.usda")
    spec = Sdf.CreatePrimInLayer(brighter, "/World/DomeLight")
    Sdf.AttributeSpec(spec, "inputs:intensity", Sdf.ValueTypeNames.Float).default = 2.0
    brighter.Save()
    check = run("check", baked / "brighter.usda")
    assert check.returncode == 1 and "preview" in check.stdout and "/World/Floor" in check.stdout
    usdz = tmp_path / "b0.usdz"
    assert run("package", baked / "b0.usda", "-o", usdz).returncode == 0
    names = zipfile.ZipFile(usdz).namelist()
    assert sum(".preview." in n for n in names) == 2
    packaged = Usd.Stage.Open(str(usdz))
    material, _ = UsdShade.MaterialBindingAPI(packaged.GetPrimAtPath("/World/Sphere")).ComputeBoundMaterial(
        UsdShade.Tokens.preview)
    assert material
    plain = run("bake", baked / "scene.usda", "-o", baked / "b0.usda", *BAKE[:-1], "--json")
    assert plain.returncode == 0, plain.stderr
    assert sum(".preview." in r for r in json.loads(plain.stdout)["removed"]) == 2
    assert not list((baked / "b0.textures").glob("*.preview.*"))
    stage = Usd.Stage.Open(str(baked / "b0.usda"))
    assert not UsdShade.MaterialBindingAPI(stage.GetPrimAtPath("/World/Floor")).ComputeBoundMaterial(
        UsdShade.Tokens.preview)[0].GetPath().pathString.startswith("/World/PrtPreview")
