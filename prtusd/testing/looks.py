"""Material networks for test stages: textured UsdPreviewSurface inputs, constants, primvar readers.

Functions over a :class:`prtusd.testing.stages.StageBuilder` and a material it made
(:meth:`~prtusd.testing.stages.StageBuilder.material`): :func:`texture_input` connects an input to a
``UsdUVTexture`` (optionally through a ``UsdTransform2d``), :func:`surface_input` authors a constant
(``opacityThreshold``, ``emissiveColor``, …), :func:`primvar_color` feeds ``diffuseColor`` from a
``UsdPrimvarReader_float3``.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np
from pxr import Gf, Sdf, UsdShade


def texture_input(builder, material: str, name: str, file: str | os.PathLike, *, output: str = "rgb",
                  st_primvar: str = "st", source_color_space: str | None = None,
                  scale: Sequence[float] | None = None, bias: Sequence[float] | None = None,
                  wrap: str | None = None, transform: tuple | None = None) -> str:
    """Connect input ``name`` of ``material``'s UsdPreviewSurface to a new ``UsdUVTexture``
    (output ``output``: rgb, r, g, b or a) reading ``st_primvar``, through a ``UsdTransform2d``
    ``(scale2, rotation degrees, translation2)`` when ``transform`` is given; returns the texture."""
    tag = name[0].upper() + name[1:]
    sh = UsdShade.Shader(builder.stage.GetPrimAtPath(f"{material}/PreviewSurface"))
    rd = UsdShade.Shader.Define(builder.stage, f"{material}/{tag}Reader")
    rd.CreateIdAttr("UsdPrimvarReader_float2")
    rd.CreateInput("varname", Sdf.ValueTypeNames.String).Set(st_primvar)
    st_source = rd.ConnectableAPI()
    if transform is not None:
        xf = UsdShade.Shader.Define(builder.stage, f"{material}/{tag}Transform")
        xf.CreateIdAttr("UsdTransform2d")
        xf.CreateInput("in", Sdf.ValueTypeNames.Float2).ConnectToSource(st_source, "result")
        xf.CreateInput("scale", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(*map(float, transform[0])))
        xf.CreateInput("rotation", Sdf.ValueTypeNames.Float).Set(float(transform[1]))
        xf.CreateInput("translation", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(*map(float, transform[2])))
        st_source = xf.ConnectableAPI()
    tex = UsdShade.Shader.Define(builder.stage, f"{material}/{tag}Texture")
    tex.CreateIdAttr("UsdUVTexture")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(builder.asset_path(file)))
    tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st_source, "result")
    if source_color_space is not None:
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(source_color_space)
    if wrap is not None:
        tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(wrap)
        tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(wrap)
    for nm, val in (("scale", scale), ("bias", bias)):
        if val is not None:
            tex.CreateInput(nm, Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*map(float, val)))
    vector = name in ("diffuseColor", "emissiveColor", "normal")
    out_type = Sdf.ValueTypeNames.Float3 if output == "rgb" else Sdf.ValueTypeNames.Float
    tex.CreateOutput(output, out_type)
    in_type = {"normal": Sdf.ValueTypeNames.Normal3f}.get(
        name, Sdf.ValueTypeNames.Color3f if vector else Sdf.ValueTypeNames.Float)
    inp = sh.GetInput(name) or sh.CreateInput(name, in_type)
    inp.ConnectToSource(tex.ConnectableAPI(), output)
    return str(tex.GetPath())

def surface_input(builder, material: str, name: str, value, type_name=None) -> None:
    """Author a constant input of ``material``'s UsdPreviewSurface (e.g. ``opacityThreshold``,
    ``emissiveColor``, ``opacityMode``)."""
    sh = UsdShade.Shader(builder.stage.GetPrimAtPath(f"{material}/PreviewSurface"))
    if type_name is None:
        type_name = (Sdf.ValueTypeNames.Token if isinstance(value, str) else
                     Sdf.ValueTypeNames.Color3f if np.ndim(value) == 1 else Sdf.ValueTypeNames.Float)
    if type_name == Sdf.ValueTypeNames.Color3f:
        value = Gf.Vec3f(*map(float, value))
    sh.CreateInput(name, type_name).Set(value)

def primvar_color(builder, material: str, varname: str = "displayColor",
                  fallback: Sequence[float] | None = None) -> None:
    """Connect ``diffuseColor`` of ``material`` to a ``UsdPrimvarReader_float3`` of ``varname``."""
    sh = UsdShade.Shader(builder.stage.GetPrimAtPath(f"{material}/PreviewSurface"))
    rd = UsdShade.Shader.Define(builder.stage, f"{material}/ColorReader")
    rd.CreateIdAttr("UsdPrimvarReader_float3")
    rd.CreateInput("varname", Sdf.ValueTypeNames.String).Set(varname)
    if fallback is not None:
        rd.CreateInput("fallback", Sdf.ValueTypeNames.Float3).Set(Gf.Vec3f(*map(float, fallback)))
    rd.CreateOutput("result", Sdf.ValueTypeNames.Float3)
    sh.GetInput("diffuseColor").ConnectToSource(rd.ConnectableAPI(), "result")
