"""MaterialX materials: USD-encoded networks and referenced ``.mtlx`` documents, mapped onto prtusd's model.

Production assets carry MaterialX (``standard_surface``, OpenPBR) either
encoded in USD (shaders with ``info:id = "ND_standard_surface_surfaceshader"``
etc., reached through the ``mtlx`` render context) or in ``.mtlx`` files a
material prim references. usd-core has no usdMtlx plugin, so such a
reference does not compose: the bound prim is typeless and
``ComputeBoundMaterial`` returns nothing for it.

- **USD-encoded** (:func:`read_usd_network`): the surface source of the
  ``mtlx`` render context, tried before the universal one
  (:func:`mtlx_surface`); ``ND_standard_surface_surfaceshader``,
  ``ND_open_pbr_surface_surfaceshader`` and
  ``ND_UsdPreviewSurface_surfaceshader``, with constant inputs and
  ``ND_image_color3``/``ND_tiledimage_color3`` (and their ``color4``/``float``
  forms) on the base colour.
- **Referenced ``.mtlx``** (:func:`read_referenced_document`): the bound path
  from ``GetDirectBinding(purpose).GetMaterialPath()`` on the prim (and its
  ancestors); the reference list of that prim read from its prim stack, the
  asset resolved against the layer that authored it, opened with the
  MaterialX package, and the material at ``/MaterialX/Materials/<name>`` (the
  reference's target prim, else the prim's own name) mapped through its
  ``surfaceshader`` node.

The mapping (:data:`MAPS`): base colour (``base · base_color``;
``base_weight · base_color``), metalness, specular roughness, specular IOR,
opacity (the mean of a colour opacity), emission (``emission · emission_color``;
``emission_luminance · emission_color``, as radiance; ``emissiveColor``) and, on a
dielectric, a specular weight or tint (``specular · specular_color``: F0 scaled, through
the specular workflow), and ``ND_UsdPreviewSurface``'s ``clearcoat`` and
``clearcoatRoughness``, onto :class:`prtusd.usd.material.Material`.
Every other *authored* input (coat, sheen, subsurface, emission, …) is named
in one warning per material: what is not mapped changes the look, and the
user should know. Unauthored inputs take the node's defaults (MaterialX
1.39's node definitions: ``standard_surface`` ``base 1``/``base_color 0.8``,
``specular_roughness 0.2``; OpenPBR ``base_weight 1``/``base_color 0.8``,
``specular_roughness 0.3``).
"""

from __future__ import annotations

import os

import numpy as np
from pxr import Sdf, Usd, UsdShade

from prtusd.usd import assets

try:                                            # a dependency; a DCC's Python may lack it
    import MaterialX as mx
except ImportError:                             # pragma: no cover - exercised without the package only
    mx = None

#: Shader ids of USD-encoded MaterialX surfaces, by the map that reads them.
SURFACE_IDS = {"ND_standard_surface_surfaceshader": "standard_surface",
               "ND_open_pbr_surface_surfaceshader": "open_pbr_surface",
               "ND_UsdPreviewSurface_surfaceshader": "UsdPreviewSurface"}

#: Per surface kind: defaults of the inputs the model reads (MaterialX 1.39 node definitions).
DEFAULTS = {
    "standard_surface": {"base": 1.0, "base_color": (0.8, 0.8, 0.8), "metalness": 0.0,
                         "specular_roughness": 0.2, "specular_IOR": 1.5, "opacity": (1.0, 1.0, 1.0),
                         "specular": 1.0, "specular_color": (1.0, 1.0, 1.0), "emission": 0.0,
                         "emission_color": (1.0, 1.0, 1.0)},
    "open_pbr_surface": {"base_weight": 1.0, "base_color": (0.8, 0.8, 0.8), "base_metalness": 0.0,
                         "specular_roughness": 0.3, "specular_ior": 1.5, "geometry_opacity": 1.0,
                         "specular_weight": 1.0, "specular_color": (1.0, 1.0, 1.0), "emission_luminance": 0.0,
                         "emission_color": (1.0, 1.0, 1.0)},
    "UsdPreviewSurface": {"diffuseColor": (0.18, 0.18, 0.18), "metallic": 0.0, "roughness": 0.5,
                          "ior": 1.5, "opacity": 1.0, "emissiveColor": (0.0, 0.0, 0.0), "clearcoat": 0.0,
                          "clearcoatRoughness": 0.01},
}
#: Per surface kind: the model field each mapped input sets (``weight`` multiplies the base colour).
MAPS = {
    "standard_surface": {"color": "base_color", "weight": "base", "metallic": "metalness",
                         "roughness": "specular_roughness", "ior": "specular_IOR", "opacity": "opacity",
                         "specular": "specular", "specular_color": "specular_color",
                         "emission": "emission", "emission_color": "emission_color"},
    "open_pbr_surface": {"color": "base_color", "weight": "base_weight", "metallic": "base_metalness",
                         "roughness": "specular_roughness", "ior": "specular_ior", "opacity": "geometry_opacity",
                         "specular": "specular_weight", "specular_color": "specular_color",
                         "emission": "emission_luminance", "emission_color": "emission_color"},
    "UsdPreviewSurface": {"color": "diffuseColor", "weight": None, "metallic": "metallic",
                          "roughness": "roughness", "ior": "ior", "opacity": "opacity",
                          "specular": None, "specular_color": None, "emission": None,
                          "emission_color": "emissiveColor", "clearcoat": "clearcoat",
                          "clearcoat_roughness": "clearcoatRoughness"},
}
#: Image node categories (and USD ids' stems) read as a base-colour texture.
IMAGE_NODES = ("image", "tiledimage")


def mtlx_surface(material: UsdShade.Material) -> tuple[UsdShade.Shader, str] | None:
    """The ``mtlx`` render context's surface shader of ``material`` and its kind, or None."""
    output = material.GetSurfaceOutput("mtlx")
    if not output or not output.HasConnectedSource():
        return None
    try:
        shader = material.ComputeSurfaceSource("mtlx")[0]
    except Exception:  # noqa: BLE001 - USD versions whose overload takes a list of contexts
        shader = material.ComputeSurfaceSource(["mtlx"])[0]
    if not shader:
        return None
    kind = SURFACE_IDS.get(shader.GetShaderId() or "")
    return (shader, kind) if kind else None


def _mean(value) -> float:
    return float(np.mean(np.asarray(value, dtype=np.float64)))


def map_inputs(kind: str, values: dict, texture, path: str, authored: set, warn, new_material):
    """The :class:`~prtusd.usd.material.Material` of a MaterialX surface (module docs)."""
    spec, got = MAPS[kind], {**DEFAULTS[kind], **values}
    out = new_material(path)
    weight = float(got[spec["weight"]]) if spec["weight"] else 1.0
    out.diffuse_color = weight * np.broadcast_to(np.asarray(got[spec["color"]], np.float64), (3,)).copy()
    out.metallic = float(got[spec["metallic"]])
    out.roughness = float(got[spec["roughness"]])
    out.ior = float(got[spec["ior"]])
    out.opacity = _mean(got[spec["opacity"]])
    if spec.get("clearcoat"):                  # ND_UsdPreviewSurface's (the layered coats of the others differ)
        out.clearcoat = float(got[spec["clearcoat"]])
        out.clearcoat_roughness = float(got[spec["clearcoat_roughness"]])
    emission = float(got[spec["emission"]]) if spec["emission"] else 1.0
    out.emissive_color = emission * np.broadcast_to(np.asarray(got[spec["emission_color"]], np.float64), (3,))
    if spec["specular"] and out.metallic == 0.0:
        # A specular weight or tint: F0 = weight · tint · F0(ior) through the specular workflow (metal 0).
        tint = float(got[spec["specular"]]) * np.broadcast_to(np.asarray(got[spec["specular_color"]], np.float64),
                                                                (3,))
        if not np.allclose(tint, 1.0):
            f0 = ((out.ior - 1.0) / (out.ior + 1.0)) ** 2 if out.ior + 1.0 != 0.0 else 1.0
            out.use_specular_workflow, out.specular_color = True, tint * f0
    out.source = f"MaterialX {kind}"
    if texture is not None:
        texture.scale = np.array([weight, weight, weight, 1.0])
        out.diffuse_texture = texture
    unmapped = sorted(authored - {v for v in spec.values() if v})
    if unmapped:
        warn(f"material {path} ({kind}): {', '.join(unmapped)} not mapped onto prtusd's material model "
             "(base colour, metalness, roughness, IOR, opacity, emission, specular weight); ignored.")
    return out


# ------------------------------------------------------------------ USD-encoded networks

def read_usd_network(shader: UsdShade.Shader, kind: str, path: str, tc, warn, read_texture, new_material):
    """Map a USD-encoded MaterialX surface; ``read_texture(image_shader, output, tc)`` reads an image node
    as a :class:`~prtusd.usd.material.UVTexture`."""
    values, authored, texture = {}, set(), None
    color_input = MAPS[kind]["color"]
    for inp in shader.GetInputs():
        name = inp.GetBaseName()
        attrs = inp.GetValueProducingAttributes()
        source = attrs[0] if attrs else None
        if source is not None and UsdShade.Output.IsOutput(source):
            node = UsdShade.Shader(source.GetPrim())
            node_id = node.GetShaderId() or ""
            if name == color_input and any(node_id.startswith(f"ND_{c}_") for c in IMAGE_NODES):
                texture = read_texture(node, UsdShade.Output(source).GetBaseName(), tc)
                texture.st_primvar = _texcoord_primvar(node) or texture.st_primvar
                authored.add(name)
                continue
            warn(f"input {name} of material {path} is connected to {node.GetPath()} ({node_id}); "
                 "only constants and image nodes on the base colour are read, using the default.")
            continue
        value = source.Get(tc) if source is not None else inp.Get(tc)
        if value is not None and (inp.GetAttr().HasAuthoredValue() or source is not None):
            values[name] = value
            authored.add(name)
    if texture is not None and not texture.file:
        texture = None
    return map_inputs(kind, values, texture, path, authored, warn, new_material)


def _texcoord_primvar(image: UsdShade.Shader) -> str | None:
    """The primvar an image node's ``texcoord`` reads (``ND_texcoord_vector2`` is ``st``; a
    ``geompropvalue`` names its own)."""
    inp = image.GetInput("texcoord")
    attrs = inp.GetValueProducingAttributes() if inp else []
    if not attrs or not UsdShade.Output.IsOutput(attrs[0]):
        return None
    reader = UsdShade.Shader(attrs[0].GetPrim())
    if (reader.GetShaderId() or "").startswith("ND_geompropvalue"):
        geom = reader.GetInput("geomprop")
        return str(geom.Get()) if geom and geom.Get() else None
    return "st"


# ------------------------------------------------------------------ referenced .mtlx documents

def bound_path(prim: Usd.Prim, purpose=UsdShade.Tokens.full) -> Sdf.Path | None:
    """The material path a prim (or its nearest ancestor) binds directly, for ``purpose`` then all-purpose,
    whatever the target's type (a ``.mtlx`` reference leaves it typeless)."""
    while prim and not prim.IsPseudoRoot():
        api = UsdShade.MaterialBindingAPI(prim)
        for which in (purpose, UsdShade.Tokens.allPurpose):
            path = api.GetDirectBinding(which).GetMaterialPath()
            if not path.isEmpty:
                return path
        prim = prim.GetParent()
    return None


def referenced_material(stage: Usd.Stage, path: Sdf.Path):
    """(prim holding a ``.mtlx`` reference, material name) for a bound ``path`` that is no Material: the prim
    itself when it exists, else its nearest existing ancestor (``def "Looks" (references =
    @looks.mtlx@</MaterialX/Materials>)`` bound as ``/Looks/M_red``: the name is what is left of the path)."""
    at = Sdf.Path(path)
    while not at.isEmpty and at != Sdf.Path.absoluteRootPath:
        prim = stage.GetPrimAtPath(at)
        if prim:
            found = mtlx_reference(prim)
            if found is None:
                return None
            file, name = found
            rest = Sdf.Path(path).MakeRelativePath(at)
            return prim, (file, str(rest).split("/")[-1] if str(rest) not in ("", ".") else name)
        at = at.GetParentPath()
    return None


def mtlx_reference(prim: Usd.Prim) -> tuple[str, str] | None:
    """(resolved ``.mtlx`` file, material name) of the first ``.mtlx`` reference in ``prim``'s prim stack (or
    an ancestor's), resolved against the layer that authored it; None without one."""
    while prim and not prim.IsPseudoRoot():
        for spec in prim.GetPrimStack():
            for ref in spec.referenceList.GetAddedOrExplicitItems():
                if not ref.assetPath.lower().endswith(".mtlx"):
                    continue
                anchored = spec.layer.ComputeAbsolutePath(ref.assetPath)
                resolved = assets.resolve(anchored) or anchored
                name = ref.primPath.name if not ref.primPath.isEmpty else prim.GetName()
                return str(resolved), name
        prim = prim.GetParent()
    return None


def read_referenced_document(prim: Usd.Prim, path: str, warn, new_material, texture_from_file, found=None):
    """The material of a typeless prim that references a ``.mtlx`` document (module docs), or None;
    ``found`` is :func:`referenced_material`'s (file, name) when already looked up."""
    found = found or mtlx_reference(prim)
    if found is None:
        return None
    file, name = found
    if mx is None:
        warn(f"material {path} references {file}, but the MaterialX package is not installed "
             "(pip install MaterialX); shaded as 0.18 grey.")
        return None
    if not assets.exists(file):
        warn(f"material {path} references {file}, which does not resolve; shaded as 0.18 grey.")
        return None
    doc = mx.createDocument()
    try:
        mx.readFromXmlFile(doc, assets.local_file(file))
    except Exception as exc:  # noqa: BLE001 - MaterialX raises its own exception types
        warn(f"material {path}: cannot read {file} ({exc}); shaded as 0.18 grey.")
        return None
    node = doc.getNode(name)
    if node is None or node.getType() != "material":
        warn(f"material {path}: {file} has no material {name!r}; shaded as 0.18 grey.")
        return None
    shaders = [s for s in mx.getShaderNodes(node) if s.getCategory() in MAPS]
    if not shaders:
        kinds = ", ".join(sorted({s.getCategory() for s in mx.getShaderNodes(node)})) or "none"
        warn(f"material {path}: {name} in {file} has no standard_surface, open_pbr_surface or "
             f"UsdPreviewSurface shader ({kinds}); shaded as 0.18 grey.")
        return None
    shader = shaders[0]
    kind = shader.getCategory()
    values, authored, texture = {}, set(), None
    for inp in shader.getInputs():
        name_ = inp.getName()
        authored.add(name_)
        upstream = inp.getConnectedNode()
        if upstream is not None:
            if name_ == MAPS[kind]["color"] and upstream.getCategory() in IMAGE_NODES:
                image = upstream.getInput("file")
                if image is not None and image.getValueString():
                    local = os.path.join(os.path.dirname(file), image.getResolvedValueString())
                    texture = texture_from_file(local)
                continue
            warn(f"input {name_} of material {path} ({file}) is connected to a {upstream.getCategory()} "
                 "node; only constants and image nodes on the base colour are read, using the default.")
            continue
        value = inp.getValue()
        if value is not None:
            values[name_] = tuple(value) if hasattr(value, "__len__") and not isinstance(value, str) else value
    return map_inputs(kind, values, texture, path, authored, warn, new_material)
