"""The baked look as a preview-purpose material (``bake --preview``): authoring it and finding it again.

Each baked prim gets, in the overlay, an unlit ``UsdPreviewSurface``:
``emissiveColor`` from a ``UsdUVTexture`` of the baked outgoing diffuse
radiance (albedo × irradiance / π, linear half-float EXR, ``sourceColorSpace
raw``) read at the ``prtUV`` primvar (a ``UsdPrimvarReader_float2``),
``diffuseColor`` 0 and no specular (``useSpecularWorkflow`` 1,
``specularColor`` 0), so a viewer adds nothing when it lights it again. It
is bound with ``material:binding:preview`` (:data:`PURPOSE`): viewers that
draw the preview purpose (Storm/usdview) pick it, full renders keep the
original binding. GeomSubsets of family ``materialBind`` get the same
preview binding (a subset's own binding would win for its faces).

Layout: the materials live under the baked prim's root prim (the one a
reference through the defaultPrim carries along),
``/<root>/PrtPreview/P_<16 hex of the prim path's key>``; their
``customData["prt:preview"]`` records what the look was made from
(:data:`CUSTOM_KEY`: the prim, its T0 (and T1) input hashes and the light
and materials hashes of the bake), which ``prtusd check`` compares with
the stage (:func:`preview_of`).
"""

from __future__ import annotations

import json

from pxr import Sdf, Usd, UsdGeom, UsdShade

from prtusd.shmath.sampling import string_key

#: The binding purpose of the baked look.
PURPOSE = UsdShade.Tokens.preview
#: Name of the scope holding the preview materials under each root prim.
SCOPE = "PrtPreview"
#: customData key on a preview material: JSON of what it was made from.
CUSTOM_KEY = "prt:preview"


def material_path(prim_path: str) -> Sdf.Path:
    """Where the preview material of ``prim_path`` lives (module docs)."""
    path = Sdf.Path(prim_path)
    root = path.GetPrefixes()[0]
    return root.AppendChild(SCOPE).AppendChild(f"P_{string_key(prim_path):016x}")


def author_preview(stage: Usd.Stage, prim_path: str, texture_asset: str, uv_primvar: str, made_from: dict) -> None:
    """Author the preview material of ``prim_path`` on ``stage`` (edit target: the overlay) and bind it.

    ``texture_asset`` is the EXR's asset path as the layer should say it
    (``./OUT.textures/…``); ``made_from`` goes to ``customData["prt:preview"]``.
    """
    path = material_path(prim_path)
    scope = UsdGeom.Scope.Define(stage, path.GetParentPath())
    scope.GetPrim().SetMetadata("hidden", True)
    material = UsdShade.Material.Define(stage, path)
    material.GetPrim().SetCustomDataByKey(CUSTOM_KEY, json.dumps(made_from, sort_keys=True))
    reader = UsdShade.Shader.Define(stage, path.AppendChild("Coords"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set(uv_primvar)
    reader_out = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    texture = UsdShade.Shader.Define(stage, path.AppendChild("Look"))
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(texture_asset))
    texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("raw")
    for wrap in ("wrapS", "wrapT"):
        texture.CreateInput(wrap, Sdf.ValueTypeNames.Token).Set("clamp")
    texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader_out)
    rgb = texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    surface = UsdShade.Shader.Define(stage, path.AppendChild("Surface"))
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("emissiveColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((0.0, 0.0, 0.0))
    surface.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(1)
    surface.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set((0.0, 0.0, 0.0))
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    prim = stage.GetPrimAtPath(prim_path)
    targets = [prim] + [s.GetPrim() for s in UsdShade.MaterialBindingAPI(prim).GetMaterialBindSubsets()]
    for target in targets:
        UsdShade.MaterialBindingAPI.Apply(target).Bind(material, UsdShade.Tokens.fallbackStrength, PURPOSE)


def preview_of(prim: Usd.Prim) -> tuple[UsdShade.Material, dict] | None:
    """The prtusd preview material bound to ``prim`` for the preview purpose and what it was made from,
    or None (no preview binding, or one to a material that is not prtusd's)."""
    material, _rel = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial(PURPOSE)
    if not material:
        return None
    raw = material.GetPrim().GetCustomDataByKey(CUSTOM_KEY)
    if not isinstance(raw, str):
        return None
    try:
        return material, json.loads(raw)
    except ValueError:
        return None


def preview_texture(material: UsdShade.Material) -> Sdf.AssetPath | None:
    """The ``inputs:file`` of the preview material's texture (resolved when the stage resolves it)."""
    shader = UsdShade.Shader(material.GetPrim().GetChild("Look"))
    file = shader.GetInput("file") if shader else None
    return file.Get() if file else None
