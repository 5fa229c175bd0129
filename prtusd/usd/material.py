"""Materials: UsdPreviewSurface inputs, their diffuseColor textures, bindings and the per-material table.

Reading (for :func:`prtusd.usd.stage.read_scene`): :class:`MaterialBindings`
resolves each mesh's bound material per face (the mesh's binding, then its
``materialBind`` GeomSubsets; without one a ``displayColor`` material, else
the shared :data:`DEFAULT_GREY` ``default``), deduplicated into
``Scene.materials``; a :class:`Material` holds the UsdPreviewSurface
constants prtusd shades with and, when ``diffuseColor`` is connected to a
``UsdUVTexture`` whose file resolves, that texture (:class:`UVTexture`).
Other connections and textures on other inputs are warned about and read
as constants.

diffuseColor textures (what the renderer does, and what the bake's T1 and
the reference sample on the CPU: :func:`load_albedo_texture`,
:func:`sample_albedo`) are read with straight (unassociated) alpha, so a
PNG's RGB is as stored where its alpha is 0: ``albedo = texel · scale + bias`` (rgb, or one of
r, g, b, a broadcast) with the texel linear: decoded from sRGB when
``sourceColorSpace`` is ``sRGB``, or ``auto`` and the file is 8-bit; one
channel is grey, two are grey + alpha. Sampled bilinearly at ``st`` ((0, 0)
the image's lower-left, :func:`prtusd.shmath.texlookup.sample_st`) with
``repeat`` wrapping unless ``wrapS``/``wrapT`` is ``clamp`` or ``black``
(both clamp to the edge, as the renderer does); the ``st`` primvar is the
one the texture's ``UsdPrimvarReader`` names, else ``st``. Files are
resolved and read through USD's asset resolver (:mod:`prtusd.usd.assets`),
so a texture inside a ``.usdz`` reads as one on disk.

:func:`material_table` packs them into per-material arrays (albedo,
dielectric F0, effective metallic, textures); the model is :mod:`prtusd.shmath.brdf`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import OpenImageIO as oiio
from pxr import UsdGeom, UsdShade

from prtusd.core.progress import ensure
from prtusd.shmath.brdf import effective_metallic, fresnel_f0_dielectric
from prtusd.shmath.color import srgb_decode
from prtusd.shmath.texlookup import sample_st
from prtusd.usd import assets, mtlx
from prtusd.usd.mesh import RawMesh, expand_primvar, primvar_values

#: ``output`` names a diffuseColor texture may be read through, and the RGBA channel each picks.
_CHANNELS = {"rgb": None, "r": 0, "g": 1, "b": 2, "a": 3}


# --------------------------------------------------------------------------
# diffuseColor textures


def load_albedo_texture(tex) -> np.ndarray | None:
    """The linear RGBA texels of a ``UsdUVTexture`` on diffuseColor (module docs).

    Parameters
    ----------
    tex : prtusd.usd.material.UVTexture

    Returns
    -------
    (H, W, 4) float32 or None
        Row 0 is the image's top row; None when the file cannot be read.
    """
    if not tex.file or not assets.exists(tex.file):
        return None
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)     # straight alpha: RGB as stored where alpha is 0
    buf = oiio.ImageBuf(assets.local_file(tex.file), 0, 0, config)
    pixels = buf.get_pixels(oiio.FLOAT) if not buf.has_error else None
    if pixels is None:
        return None
    spec = buf.spec()
    img = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    rgba = np.zeros((spec.height, spec.width, 4), dtype=np.float32)
    c = spec.nchannels
    if c == 1:
        rgba[..., :3] = img[..., :1]
        rgba[..., 3] = 1.0
    elif c == 2:
        rgba[..., :3] = img[..., :1]
        rgba[..., 3] = img[..., 1]
    else:
        rgba[..., :3] = img[..., :3]
        rgba[..., 3] = img[..., 3] if c > 3 else 1.0
    decode = tex.source_color_space == "sRGB" or (
        tex.source_color_space == "auto" and spec.format == oiio.TypeDesc(oiio.UINT8))
    if decode:
        rgba[..., :3] = srgb_decode(rgba[..., :3])
    return rgba


def sample_albedo(texels: np.ndarray, tex, st: np.ndarray) -> np.ndarray:
    """Bilinear albedo at ``st`` with the texture's wrap, scale, bias and output.

    Parameters
    ----------
    texels : (H, W, 4) array
        :func:`load_albedo_texture` (row 0 = top).
    tex : prtusd.usd.material.UVTexture
    st : (N, 2) array
        USD texture coordinates, (0, 0) the lower-left of the image.

    Returns
    -------
    (N, 3) float64
    """
    sampled = sample_st(texels, st, wrap_s=tex.wrap_s not in ("clamp", "black"),
                        wrap_t=tex.wrap_t not in ("clamp", "black"))
    rgba = sampled * np.asarray(tex.scale, np.float64) + np.asarray(tex.bias, np.float64)
    channel = _CHANNELS.get(tex.output)
    if channel is None:
        return rgba[:, :3]
    return np.repeat(rgba[:, channel:channel + 1], 3, axis=1)


@dataclass
class MaterialTable:
    """Per-material arrays for vectorized shading (index = ``Scene.materials`` index).

    ``albedo`` (m, 3) constant diffuseColor, ``f0`` (m, 3) dielectric F0,
    ``metallic`` (m,) effective metallic, ``textures`` {index: (UVTexture,
    (H, W, 4) texels)} for readable diffuseColor textures. An empty material
    list gives one 0.18-grey dielectric entry.
    """

    albedo: np.ndarray
    f0: np.ndarray
    metallic: np.ndarray
    textures: dict


def material_table(materials, report=None, *, fallback: str = "using its constant diffuseColor") -> MaterialTable:
    """The :class:`MaterialTable` of ``materials``; unreadable textures are warned about."""
    report = ensure(report)
    materials = list(materials or [])
    m = max(len(materials), 1)
    table = MaterialTable(np.full((m, 3), 0.18), np.full((m, 3), 0.04), np.zeros(m), {})
    for i, mat in enumerate(materials):
        table.albedo[i] = np.broadcast_to(np.asarray(mat.diffuse_color, np.float64), (3,))
        table.f0[i] = fresnel_f0_dielectric(mat)
        table.metallic[i] = effective_metallic(mat)
        tex = mat.diffuse_texture
        if tex is not None:
            texels = load_albedo_texture(tex)
            if texels is None:
                report.warn(f"material {mat.path}: cannot read diffuseColor texture {tex.file}; {fallback}.")
            else:
                table.textures[i] = (tex, texels)
    return table

#: Albedo of meshes with neither a bound material nor displayColor.
DEFAULT_GREY = 0.18


@dataclass
class UVTexture:
    """A ``UsdUVTexture`` connected to a material input."""

    file: str                      # resolved path (absolute; ``pkg.usdz[tex.png]`` inside a package)
    st_primvar: str = "st"         # primvar read by the UsdPrimvarReader feeding st
    wrap_s: str = "useMetadata"
    wrap_t: str = "useMetadata"
    scale: np.ndarray = field(default_factory=lambda: np.ones(4))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(4))
    source_color_space: str = "auto"  # auto | raw | sRGB
    output: str = "rgb"            # rgb | r | g | b | a
    fallback: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))


@dataclass
class Material:
    """The parts of ``UsdPreviewSurface`` prtusd shades with.

    Inputs are the authored constants (or the UsdPreviewSurface defaults).
    When ``diffuseColor`` is connected to a ``UsdUVTexture`` whose file
    resolves, ``diffuse_texture`` records it and ``diffuse_color`` holds the
    constant to use where the texture is unavailable: the texture's authored
    ``fallback`` rgb, else the value authored on ``diffuseColor`` itself,
    else 0.18. A missing file gives ``diffuse_texture=None``, that constant
    and a warning. Textures on other inputs are warned about and ignored.
    """

    path: str | None               # material prim path; None for fallbacks
    diffuse_color: np.ndarray = field(default_factory=lambda: np.full(3, 0.18))
    diffuse_texture: UVTexture | None = None
    roughness: float = 0.5
    metallic: float = 0.0
    ior: float = 1.5
    use_specular_workflow: bool = False
    specular_color: np.ndarray = field(default_factory=lambda: np.zeros(3))
    opacity: float = 1.0
    source: str = "UsdPreviewSurface"  # UsdPreviewSurface | displayColor | default


# -- materials ---------------------------------------------------------------


class MaterialBindings:
    """Scene.materials, deduplicated, plus the per-face lookup."""

    def __init__(self, tc, warn) -> None:
        self.tc, self.warn = tc, warn
        self.list: list[Material] = []
        self._index: dict[object, int] = {}

    def _add(self, key, make) -> int:
        if key not in self._index:
            self._index[key] = len(self.list)
            self.list.append(make())
        return self._index[key]

    def _bound(self, prim) -> int | None:
        mat, _rel = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial(
            UsdShade.Tokens.full)
        if not mat:
            return self._typeless(prim)
        path = str(mat.GetPath())
        return self._add(path, lambda: _read_material(mat, self.tc, self.warn))

    def _typeless(self, prim) -> int | None:
        """A binding to a prim that is no Material: a ``.mtlx`` reference usd-core cannot compose
        (:func:`prtusd.usd.mtlx.read_referenced_document`)."""
        path = mtlx.bound_path(prim)
        if path is None:
            return None
        target = prim.GetStage().GetPrimAtPath(path)
        if target and target.IsA(UsdShade.Material):
            return None
        key = ("mtlx", str(path))
        if key not in self._index:
            found = mtlx.referenced_material(prim.GetStage(), path)
            if found is None:
                self.warn(f"mesh {prim.GetPath()} is bound to {path}, which is no material (and no .mtlx "
                          "reference reaches it); shaded as its fallback.")
                return None
            read = mtlx.read_referenced_document(found[0], str(path), self.warn, Material, _texture_from_file,
                                                 found=found[1])
            if read is None:
                return None
            self._index[key] = len(self.list)
            self.list.append(read)
        return self._index[key]

    def _fallback(self, raw: RawMesh, corner_face) -> int:
        pv = UsdGeom.PrimvarsAPI(raw.prim).FindPrimvarWithInheritance("displayColor")
        if pv and pv.HasValue():
            vals = primvar_values(pv, self.tc)
            if vals is not None and len(vals):
                exp = expand_primvar(vals.reshape(-1, 3), str(pv.GetInterpolation()), raw, corner_face,
                              "primvars:displayColor", self.warn)
                if exp is not None:
                    color = exp.mean(0)
                    key = ("displayColor", tuple(np.round(color, 6)))
                    return self._add(key, lambda: Material(
                        path=None, diffuse_color=color, source="displayColor"))
        return self._add(("default",), lambda: Material(
            path=None, diffuse_color=np.full(3, DEFAULT_GREY), source="default"))

    def for_mesh(self, raw: RawMesh, corner_face) -> np.ndarray:
        """(F,) int32 material index per face: mesh binding, then subsets."""
        n_faces = len(raw.counts)
        mesh_mat = self._bound(raw.prim)
        if mesh_mat is None:
            mesh_mat = self._fallback(raw, corner_face)
        out = np.full(n_faces, mesh_mat, dtype=np.int32)
        api = UsdShade.MaterialBindingAPI(raw.prim)
        for sub in api.GetMaterialBindSubsets():
            if sub.GetElementTypeAttr().Get() != UsdGeom.Tokens.face:
                continue
            idx = self._bound(sub.GetPrim())
            if idx is None:
                continue
            faces = np.asarray(sub.GetIndicesAttr().Get(self.tc) or [], dtype=np.int64)
            bad = (faces < 0) | (faces >= n_faces)
            if bad.any():
                self.warn(f"GeomSubset {sub.GetPath()} has face indices out of range; "
                          "those are ignored.")
                faces = faces[~bad]
            out[faces] = idx
        return out


def _value_source(inp):
    """(value, None) or (None, (shader, output name)) for a shader input."""
    attrs = inp.GetValueProducingAttributes()
    if not attrs:
        return inp.Get(), None
    a = attrs[0]
    if UsdShade.Output.IsOutput(a):
        return None, (UsdShade.Shader(a.GetPrim()), UsdShade.Output(a).GetBaseName())
    return a.Get(), None


def _texture_from_file(file: str) -> UVTexture:
    """A base-colour image of a ``.mtlx`` document as a texture read at ``st`` (file empty when unresolved)."""
    resolved = assets.resolve(file) or file
    return UVTexture(file=assets.shown(resolved) if assets.exists(resolved) else "", st_primvar="st")


def _read_material(mat, tc, warn) -> Material:
    """A UsdShadeMaterial's surface: the ``mtlx`` render context's MaterialX surface
    (:mod:`prtusd.usd.mtlx`), else the universal UsdPreviewSurface inputs."""
    path = str(mat.GetPath())
    found = mtlx.mtlx_surface(mat)
    if found is not None:
        return mtlx.read_usd_network(found[0], found[1], path, tc, warn, _read_uv_texture, Material)
    out = Material(path=path)
    shader = mat.ComputeSurfaceSource()[0]
    if not shader or shader.GetShaderId() != "UsdPreviewSurface":
        warn(f"material {path} has no UsdPreviewSurface surface; shaded as 0.18 grey.")
        out.source = "default"
        return out

    def constant(name, default):
        inp = shader.GetInput(name)
        if not inp:
            return default
        value, src = _value_source(inp)
        if src is not None:
            warn(f"input {name} of material {path} is connected to {src[0].GetPath()}; "
                 "only constant values are supported there yet, using the fallback.")
            return default
        return default if value is None else value

    out.roughness = float(constant("roughness", 0.5))
    out.metallic = float(constant("metallic", 0.0))
    out.ior = float(constant("ior", 1.5))
    out.opacity = float(constant("opacity", 1.0))
    out.use_specular_workflow = bool(int(constant("useSpecularWorkflow", 0)))
    out.specular_color = np.array(constant("specularColor", (0.0, 0.0, 0.0)), dtype=np.float64)
    if float(constant("clearcoat", 0.0)) > 0.0:
        warn(f"material {path}: clearcoat is not shaded (no second lobe yet); rendered without it.")

    inp = shader.GetInput("diffuseColor")
    if not inp:
        return out
    value, src = _value_source(inp)
    if src is None:
        if value is not None:
            out.diffuse_color = np.array(value, dtype=np.float64)
        return out
    tex_shader, output = src
    own = inp.GetAttr().Get(tc)
    if tex_shader.GetShaderId() != "UsdUVTexture":
        warn(f"diffuseColor of material {path} is connected to a "
             f"{tex_shader.GetShaderId() or 'non-UsdUVTexture'} shader, not supported yet; "
             "using the constant.")
        if own is not None:
            out.diffuse_color = np.array(own, dtype=np.float64)
        return out
    tex = _read_uv_texture(tex_shader, output, tc)
    base = tex.fallback[:3] if tex_shader.GetInput("fallback") and \
        tex_shader.GetInput("fallback").GetAttr().HasAuthoredValue() else \
        (np.array(own, dtype=np.float64) if own is not None else np.full(3, DEFAULT_GREY))
    out.diffuse_color = np.array(base, dtype=np.float64)
    if tex.file:
        out.diffuse_texture = tex
    else:
        file_inp = tex_shader.GetInput("file")
        asset = file_inp.Get(tc) if file_inp else None
        shown = asset.path if asset is not None else ""
        warn(f"texture {shown or '(none)'} of material {path} ({tex_shader.GetPath()}) was not "
             f"found; using the constant diffuseColor {tuple(np.round(out.diffuse_color, 4))}.")
    return out


def _read_uv_texture(shader, output: str, tc) -> UVTexture:
    """A UsdUVTexture's inputs; ``file`` is '' when it does not resolve."""
    def get(name, default):
        inp = shader.GetInput(name)
        if not inp:
            return default
        value, src = _value_source(inp)
        return default if (src is not None or value is None) else value

    asset = get("file", None)
    resolved = ""
    if asset is not None and assets.exists(assets.resolve(asset)):
        resolved = assets.shown(assets.resolve(asset))
    st_name = "st"
    st = shader.GetInput("st")
    if st:
        _v, src = _value_source(st)
        if src is not None and src[0].GetShaderId() and \
                src[0].GetShaderId().startswith("UsdPrimvarReader"):
            vn = src[0].GetInput("varname")
            if vn:
                v, _s = _value_source(vn)
                if v:
                    st_name = str(v)
    return UVTexture(
        file=resolved, st_primvar=st_name,
        wrap_s=str(get("wrapS", "useMetadata")), wrap_t=str(get("wrapT", "useMetadata")),
        scale=np.array(get("scale", (1.0, 1.0, 1.0, 1.0)), dtype=np.float64),
        bias=np.array(get("bias", (0.0, 0.0, 0.0, 0.0)), dtype=np.float64),
        source_color_space=str(get("sourceColorSpace", "auto")), output=str(output),
        fallback=np.array(get("fallback", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64))
