"""The bundled real-content stage ``stages/pbr.usda``: textured PBR, a cutout card, emission, MaterialX.

:func:`pbr_stage` writes the stage and everything it reads, generated in code (deterministic bytes):
8-bit PNG textures under ``textures/`` and a MaterialX document ``looks/ball.mtlx`` beside the stage.

- ``Floor``: tiles, a ``diffuseColor`` texture (sRGB), a ``roughness`` map (grout rough, tiles
  smoother, ``r`` channel, raw), a tangent-space ``normal`` map (bevelled tile edges, the spec's
  scale 2 / bias −1), all read through one ``UsdTransform2d`` (×3 repeat) of ``st``;
- ``Leaf``: a double-sided foliage card whose colour texture's alpha is a leaf silhouette
  (``opacity`` from ``a``, ``opacityThreshold`` 0.5);
- ``Lava``: an emissive patch (``emissiveColor`` texture, glowing cracks);
- ``Orb``: a metallic/roughness-mapped sphere (``metallic`` from ``b``, ``roughness`` from ``g`` of one
  packed texture, bands of metal and rough paint);
- ``RedBall``: a USD-encoded MaterialX ``standard_surface`` (the ``mtlx`` render context);
- ``BlueBall``: a material prim referencing ``looks/ball.mtlx`` (``/MaterialX/Materials/M_blue``);
- ``Painted``: a box whose ``diffuseColor`` comes from its ``displayColor`` primvar (per face);
- a ``DistantLight`` (the sun) and a ``DomeLight`` textured with the given latlong environment.
"""

from __future__ import annotations

import os
from pathlib import Path

import MaterialX as mx
import numpy as np
import OpenImageIO as oiio
from pxr import Gf, Sdf, UsdGeom, UsdShade, Vt

from prtusd.testing import looks
from prtusd.testing.meshes import box, plane, rigid, rot_y, uv_sphere
from prtusd.testing.stages import StageBuilder

#: Size of the generated textures (square).
TEX = 64


def _png(path: Path, pixels: np.ndarray) -> Path:
    """Write (H, W, C) floats in [0, 1] as an 8-bit PNG with straight alpha."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(w, h, c, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)
    out.open(str(path), spec)
    out.write_image(np.round(np.clip(pixels, 0.0, 1.0) * 255.0).astype(np.uint8))
    out.close()
    return path


def _grid(n: int = TEX) -> tuple[np.ndarray, np.ndarray]:
    """Texel-centre (s, t) in [0, 1), row 0 the image's top (t near 1)."""
    s = (np.arange(n) + 0.5) / n
    return np.meshgrid(s, 1.0 - s)


def _textures(folder: Path) -> dict[str, Path]:
    s, t = _grid()
    # Tiles: 4 × 4 per texture, grout lines 1/16 of a tile wide.
    fs, ft = (s * 4) % 1.0, (t * 4) % 1.0
    edge = np.minimum(np.minimum(fs, 1 - fs), np.minimum(ft, 1 - ft))
    grout = edge < 0.06
    checker = ((np.floor(s * 4) + np.floor(t * 4)) % 2)[..., None]
    tile_rgb = np.where(checker > 0, [0.75, 0.68, 0.55], [0.55, 0.42, 0.32])
    diffuse = np.where(grout[..., None], [0.25, 0.24, 0.22], tile_rgb)
    rough = np.where(grout, 0.95, 0.35 + 0.1 * checker[..., 0])
    # Bevel: the normal leans away from the tile's centre within 0.15 of its edge.
    bevel = np.clip((0.15 - edge) / 0.15, 0.0, 1.0) * ~grout
    nx = np.where(np.abs(fs - 0.5) > np.abs(ft - 0.5), np.sign(fs - 0.5), 0.0) * bevel * 0.5
    ny = np.where(np.abs(ft - 0.5) >= np.abs(fs - 0.5), np.sign(ft - 0.5), 0.0) * bevel * 0.5
    nz = np.sqrt(np.clip(1.0 - nx ** 2 - ny ** 2, 0.0, 1.0))
    normal = np.stack([nx, ny, nz], -1) * 0.5 + 0.5
    # The leaf: an ellipse-ish silhouette with a stem, green veined colour, alpha the mask.
    x, y = (s - 0.5) * 2.0, (t - 0.45) * 2.0
    leaf = (x / (0.55 * (1.0 - 0.4 * y))) ** 2 + (y / 0.8) ** 2 < 1.0
    stem = (np.abs(x) < 0.04) & (y < -0.6) & (y > -0.95)
    vein = np.abs(x) < 0.03
    leaf_rgb = np.where(vein[..., None], [0.45, 0.6, 0.2], [0.18, 0.45, 0.12])
    leaf_rgba = np.concatenate([leaf_rgb, (leaf | stem)[..., None].astype(float)], -1)
    # Lava: glowing cracks (a few sine ridges), dark crust elsewhere.
    ridge = np.abs(np.sin(7.0 * s + 3.0 * np.sin(5.0 * t)) * np.sin(6.0 * t + 2.0 * np.sin(4.0 * s)))
    glow = np.clip(1.0 - ridge / 0.18, 0.0, 1.0)[..., None]
    emission = glow * np.array([1.0, 0.35, 0.05])
    # The orb: horizontal bands, metal (b = 1) with smooth g, paint (b = 0) with rough g.
    band = (np.floor(t * 6) % 2)
    orb = np.stack([np.zeros_like(s), np.where(band > 0, 0.25, 0.8), band], -1)
    return {
        "tiles_diffuse": _png(folder / "tiles_diffuse.png", diffuse),
        "tiles_roughness": _png(folder / "tiles_roughness.png", rough[..., None]),
        "tiles_normal": _png(folder / "tiles_normal.png", normal),
        "leaf": _png(folder / "leaf.png", leaf_rgba),
        "lava_emission": _png(folder / "lava_emission.png", emission),
        "orb_mr": _png(folder / "orb_metal_rough.png", orb),
    }


def _mtlx_document(path: Path) -> Path:
    """A MaterialX document with one standard_surface material ``M_blue``."""
    doc = mx.createDocument()
    node = doc.addNode("standard_surface", "SR_blue", "surfaceshader")
    node.setInputValue("base", 1.0)
    node.setInputValue("base_color", mx.Color3(0.15, 0.3, 0.75))
    node.setInputValue("specular_roughness", 0.4)
    doc.addMaterialNode("M_blue", node)
    path.parent.mkdir(parents=True, exist_ok=True)
    mx.writeToXmlFile(doc, str(path))
    return path


def _usd_mtlx(b: StageBuilder, name: str) -> str:
    """A USD-encoded MaterialX standard_surface material (red, base 1, specular 0.5)."""
    path = f"{b.root}/Looks/{name}"
    mat = UsdShade.Material.Define(b.stage, path)
    sh = UsdShade.Shader.Define(b.stage, f"{path}/Surface")
    sh.CreateIdAttr("ND_standard_surface_surfaceshader")
    sh.CreateInput("base", Sdf.ValueTypeNames.Float).Set(1.0)
    sh.CreateInput("base_color", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.7, 0.3, 0.3))
    sh.CreateInput("specular_roughness", Sdf.ValueTypeNames.Float).Set(0.3)
    mat.CreateSurfaceOutput("mtlx").ConnectToSource(sh.CreateOutput("out", Sdf.ValueTypeNames.Token))
    return path


def pbr_stage(path: str | os.PathLike, *, environment: str | os.PathLike | None = None) -> list[Path]:
    """Write the stage (module docs) and its textures and document; returns every file written."""
    path = Path(path).absolute()
    tex = _textures(path.parent / "textures")
    doc = _mtlx_document(path.parent / "looks" / "ball.mtlx")
    b = StageBuilder(path, up_axis="Y", meters_per_unit=1.0)

    floor = b.material("Tiles", roughness=0.5)
    tiling = ((3.0, 3.0), 0.0, (0.0, 0.0))
    looks.texture_input(b, floor, "diffuseColor", tex["tiles_diffuse"], transform=tiling)
    looks.texture_input(b, floor, "roughness", tex["tiles_roughness"], output="r", source_color_space="raw",
                        transform=tiling)
    looks.texture_input(b, floor, "normal", tex["tiles_normal"], source_color_space="raw",
                        scale=(2, 2, 2, 1), bias=(-1, -1, -1, 0), transform=tiling)
    b.mesh("Floor", plane(3.0), material=floor)

    leaf = b.material("Leaf", diffuse_color=(0.2, 0.45, 0.12), roughness=0.6)
    looks.texture_input(b, leaf, "diffuseColor", tex["leaf"], wrap="clamp")
    looks.texture_input(b, leaf, "opacity", tex["leaf"], output="a", wrap="clamp")
    looks.surface_input(b, leaf, "opacityThreshold", 0.5)
    b.mesh("Leaf", plane(0.6, up_axis="Z"), material=leaf, double_sided=True,
           transform=rigid(rot_y(25.0), (-1.4, 0.62, 0.2)))

    lava = b.material("Lava", diffuse_color=(0.08, 0.06, 0.05), roughness=0.9)
    looks.texture_input(b, lava, "emissiveColor", tex["lava_emission"])
    b.mesh("Lava", plane(0.5, center=(1.6, 0.005, 1.2)), material=lava)

    orb = b.material("Orb", diffuse_color=(0.9, 0.75, 0.4), roughness=0.5)
    looks.texture_input(b, orb, "metallic", tex["orb_mr"], output="b", source_color_space="raw")
    looks.texture_input(b, orb, "roughness", tex["orb_mr"], output="g", source_color_space="raw")
    b.mesh("Orb", uv_sphere(0.45, segments=32, rings=16, st=True), material=orb, translate=(0.0, 0.45, 0.0))

    red = _usd_mtlx(b, "RedMtlx")
    b.mesh("RedBall", uv_sphere(0.3, segments=24, rings=12), material=red, translate=(-0.5, 0.3, 1.2))
    blue = b.stage.DefinePrim(f"{b.root}/Looks/M_blue")
    blue.GetReferences().AddReference("./looks/ball.mtlx", "/MaterialX/Materials/M_blue")
    ball = b.mesh("BlueBall", uv_sphere(0.3, segments=24, rings=12), translate=(0.9, 0.3, -0.6))
    UsdShade.MaterialBindingAPI.Apply(b.stage.GetPrimAtPath(ball)).GetDirectBindingRel().SetTargets(
        [blue.GetPath()])

    painted = b.material("Painted", diffuse_color=(0.5, 0.5, 0.5), roughness=0.7)
    looks.primvar_color(b, painted, "displayColor", fallback=(0.5, 0.5, 0.5))
    cube = b.mesh("Painted", box(0.25), material=painted, translate=(-0.9, 0.25, -0.9))
    pv = UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(cube)).CreatePrimvar(
        "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.uniform)
    pv.Set(Vt.Vec3fArray([Gf.Vec3f(*c) for c in ((0.8, 0.2, 0.2), (0.2, 0.7, 0.3), (0.2, 0.3, 0.8),
                                                 (0.8, 0.7, 0.2), (0.6, 0.3, 0.7), (0.3, 0.7, 0.7))]))

    b.dome(intensity=1.0, texture=environment)
    b.distant(intensity=2.5, angle=1.0, normalize=True, direction=(0.45, 0.75, 0.5))
    b.camera(eye=(0.3, 2.0, 4.6), target=(0.0, 0.35, 0.0))
    return [b.save(), *tex.values(), doc]

