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

:func:`prtusd.usd.mattable.material_table` packs them into per-material arrays (albedo,
dielectric F0, effective metallic, textures); the model is :mod:`prtusd.shmath.brdf`'s.
Textured inputs, primvar readers, cutouts, emission and the occlusion policy: docs/materials.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import OpenImageIO as oiio
from pxr import Usd, UsdGeom, UsdShade

from prtusd.shmath.color import srgb_decode
from prtusd.shmath.texlookup import sample_st
from prtusd.usd import assets, mtlx
from prtusd.usd.arealights import is_mesh_light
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
    decode = tex.source_color_space == "sRGB" or (   # the spec's auto: 8-bit with 3 or 4 channels
        tex.source_color_space == "auto" and spec.format == oiio.TypeDesc(oiio.UINT8) and c >= 3)
    if decode:
        rgba[..., :3] = srgb_decode(rgba[..., :3])
    return rgba


def texture_values(texels: np.ndarray, tex, st: np.ndarray) -> np.ndarray:
    """(N, 4) float64 ``texel · scale + bias`` at ``st`` (through the texture's ``UsdTransform2d``) with
    its wrap modes, filtered by :func:`prtusd.shmath.texlookup.sample_st`."""
    sampled = sample_st(texels, tex.st_of(st), wrap_s=tex.wrap_s not in ("clamp", "black"),
                        wrap_t=tex.wrap_t not in ("clamp", "black"))
    return sampled * np.asarray(tex.scale, np.float64) + np.asarray(tex.bias, np.float64)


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
    return sample_input(texels, tex, st, 3)


def sample_input(texels: np.ndarray, tex, st: np.ndarray, dims: int) -> np.ndarray:
    """A texture read as an input of ``dims`` components: (N, 3) for a colour or vector (``rgb``, or
    one channel broadcast), (N,) for a float (its channel; ``r`` when connected through ``rgb``)."""
    rgba = texture_values(texels, tex, st)
    channel = _CHANNELS.get(tex.output)
    if dims == 1:
        return rgba[:, 0 if channel is None else channel]
    if channel is None:
        return rgba[:, :3]
    return np.repeat(rgba[:, channel:channel + 1], 3, axis=1)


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
    st_transform: np.ndarray | None = None   # (2, 3) affine st map of a UsdTransform2d

    def st_of(self, st: np.ndarray) -> np.ndarray:
        """``st`` through the texture's ``UsdTransform2d`` (unchanged without one)."""
        if self.st_transform is None:
            return st
        m = np.asarray(self.st_transform, np.float64)
        return np.asarray(st, np.float64) @ m[:, :2].T + m[:, 2]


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
    clearcoat: float = 0.0             # the second (white) GGX lobe's weight
    clearcoat_roughness: float = 0.01
    opacity: float = 1.0
    source: str = "UsdPreviewSurface"  # UsdPreviewSurface | displayColor | default
    textures: dict = field(default_factory=dict)   # input → UVTexture: roughness, metallic, opacity, ...
    emissive_color: np.ndarray = field(default_factory=lambda: np.zeros(3))
    opacity_threshold: float = 0.0
    opacity_mode: str = "transparent"
    color_primvar: str | None = None   # diffuseColor from a UsdPrimvarReader's primvar (per corner)

    @property
    def st_primvar(self) -> str:
        """The ``st`` primvar of the material's textures (the diffuse texture's, else the first)."""
        for tex in (self.diffuse_texture, *self.textures.values()):
            if tex is not None:
                return tex.st_primvar
        return "st"

    @property
    def cutout(self) -> bool:
        """Masked: ``opacityThreshold > 0`` (rays and fragments below it pass)."""
        return self.opacity_threshold > 0.0

    @property
    def translucent(self) -> bool:
        """Partly transmitting: threshold 0 and an opacity below 1 (or from a texture)."""
        return self.opacity_threshold <= 0.0 and (self.opacity < 1.0 or "opacity" in self.textures)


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

    def color_primvars(self, raw: RawMesh, corner_face, face_material) -> dict[str, np.ndarray]:
        """{name: (C, 3) float32} per corner of the primvars a bound material's ``UsdPrimvarReader``
        feeds diffuseColor with (constant, uniform, vertex or faceVarying; an indexed one flattened).
        A material whose primvar the mesh lacks shows its reader's fallback."""
        out = {}
        api = UsdGeom.PrimvarsAPI(raw.prim)
        for idx in np.unique(face_material):
            name = self.list[int(idx)].color_primvar if 0 <= idx < len(self.list) else None
            if not name or name in out:
                continue
            pv = api.FindPrimvarWithInheritance(name)
            vals = primvar_values(pv, self.tc) if pv and pv.HasValue() else None
            if vals is None or vals.size == 0:
                continue
            flat = vals.reshape(len(vals), -1)
            if flat.shape[1] == 1:
                flat = np.repeat(flat, 3, axis=1)
            exp = expand_primvar(flat[:, :3], str(pv.GetInterpolation()), raw, corner_face,
                                 f"primvars:{name}", self.warn)
            if exp is not None:
                out[name] = exp.astype(np.float32)
        return out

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
        if is_mesh_light(raw.prim):
            out = self._without_emission(out)
        return out

    def _without_emission(self, faces: np.ndarray) -> np.ndarray:
        """A MeshLightAPI mesh is a light (:mod:`prtusd.usd.lights`): its materials' emissiveColor is
        not counted again as surface emission (a copy of each emitting material without it)."""
        out = faces.copy()
        for idx in np.unique(faces):
            mat = self.list[int(idx)]
            if not (np.any(np.asarray(mat.emissive_color) != 0.0) or "emissiveColor" in mat.textures):
                continue
            textures = {k: v for k, v in mat.textures.items() if k != "emissiveColor"}
            out[faces == idx] = self._add(("mesh light", int(idx)), lambda m=mat, t=textures: replace(
                m, emissive_color=np.zeros(3), textures=t))
        return out


def _value_source(inp, tc=Usd.TimeCode.Default()):
    """(value at ``tc``, None) or (None, (shader, output name)) for a shader input."""
    attrs = inp.GetValueProducingAttributes()
    if not attrs:
        return inp.Get(tc), None
    a = attrs[0]
    if UsdShade.Output.IsOutput(a):
        return None, (UsdShade.Shader(a.GetPrim()), UsdShade.Output(a).GetBaseName())
    return a.Get(tc), None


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
        value, src = _value_source(inp, tc)
        if src is not None:
            warn(f"input {name} of material {path} is connected to {src[0].GetPath()}; "
                 "only constant values are supported there yet, using the fallback.")
            return default
        return default if value is None else value

    for name, (attr, default) in _TEXTURABLE.items():
        value = _textured_input(shader, name, default, out, path, tc, warn)
        if attr:
            setattr(out, attr, np.array(value, np.float64) if name == "emissiveColor" else float(value))
    out.ior = float(constant("ior", 1.5))
    out.use_specular_workflow = bool(int(constant("useSpecularWorkflow", 0)))
    out.specular_color = np.array(constant("specularColor", (0.0, 0.0, 0.0)), dtype=np.float64)
    out.opacity_threshold = float(constant("opacityThreshold", 0.0))
    out.opacity_mode = str(constant("opacityMode", "transparent"))
    out.clearcoat = float(constant("clearcoat", 0.0))
    out.clearcoat_roughness = float(constant("clearcoatRoughness", 0.01))

    inp = shader.GetInput("diffuseColor")
    if not inp:
        return out
    value, src = _value_source(inp, tc)
    if src is None:
        if value is not None:
            out.diffuse_color = np.array(value, dtype=np.float64)
        return out
    tex_shader, output = src
    own = inp.GetAttr().Get(tc)
    varname = _primvar_reader(tex_shader)
    if varname is not None:
        out.color_primvar = varname
        fb = tex_shader.GetInput("fallback")
        fb_value = fb.Get(tc) if fb else None
        base = fb_value if fb_value is not None else own
        if base is not None:
            out.diffuse_color = np.broadcast_to(np.asarray(base, np.float64), (3,)).copy()
        return out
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


#: The inputs read through a texture besides diffuseColor: input → (Material attribute, default).
#: ``normal`` (tangent space) and ``occlusion`` have no constant attribute; occlusion is ignored by
#: PRT's methods, which bake visibility (docs/materials.md).
_TEXTURABLE = {"roughness": ("roughness", 0.5), "metallic": ("metallic", 0.0), "opacity": ("opacity", 1.0),
               "emissiveColor": ("emissive_color", (0.0, 0.0, 0.0)), "normal": (None, (0.0, 0.0, 1.0)),
               "occlusion": (None, 1.0)}


def _primvar_reader(shader) -> str | None:
    """The ``varname`` of a ``UsdPrimvarReader_*`` shader, else None."""
    if not (shader.GetShaderId() or "").startswith("UsdPrimvarReader"):
        return None
    vn = shader.GetInput("varname")
    value = _value_source(vn)[0] if vn else None
    return str(value) if value else None


def _textured_input(shader, name: str, default, out: Material, path: str, tc, warn):
    """A UsdPreviewSurface input's constant; a ``UsdUVTexture`` on it goes to ``out.textures`` and the
    constant returned is the texture's fallback (what shows where the file cannot be read)."""
    inp = shader.GetInput(name)
    if not inp:
        return default
    value, src = _value_source(inp, tc)
    if src is None:
        return default if value is None else value
    node, output = src
    if name == "occlusion":
        return default            # the policy: PRT bakes visibility; an occlusion map would count it twice
    if node.GetShaderId() != "UsdUVTexture":
        warn(f"input {name} of material {path} is connected to {node.GetPath()} "
             f"({node.GetShaderId() or 'no shader id'}); only UsdUVTexture is read there, using the constant.")
        own = inp.GetAttr().Get(tc)
        return default if own is None else own
    tex = _read_uv_texture(node, output, tc)
    channel = _CHANNELS.get(tex.output)
    fb = tex.fallback[:3] if channel is None else tex.fallback[channel]
    constant = fb if name in ("emissiveColor", "normal") else float(np.ravel(fb)[0])
    if tex.file:
        out.textures[name] = tex
    else:
        warn(f"texture of input {name} of material {path} ({node.GetPath()}) was not found; "
             f"using its fallback {np.round(constant, 4).tolist()}.")
    return constant


def _st_transform(shader, tc) -> np.ndarray | None:
    """The 2×3 affine map of a ``UsdTransform2d`` (scale, then rotation in degrees, then translation)."""
    def get(name, default):
        inp = shader.GetInput(name)
        value = _value_source(inp, tc)[0] if inp else None
        return default if value is None else value
    sx, sy = map(float, get("scale", (1.0, 1.0)))
    angle = np.radians(float(get("rotation", 0.0)))
    tx, ty = map(float, get("translation", (0.0, 0.0)))
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c * sx, -s * sy, tx], [s * sx, c * sy, ty]])



def _read_uv_texture(shader, output: str, tc) -> UVTexture:
    """A UsdUVTexture's inputs; ``file`` is '' when it does not resolve."""
    def get(name, default):
        inp = shader.GetInput(name)
        if not inp:
            return default
        value, src = _value_source(inp, tc)
        return default if (src is not None or value is None) else value

    asset = get("file", None)
    resolved = ""
    if asset is not None and assets.exists(assets.resolve(asset)):
        resolved = assets.shown(assets.resolve(asset))
    st_name, transform = "st", None
    st = shader.GetInput("st")
    src = _value_source(st)[1] if st else None
    if src is not None and src[0].GetShaderId() == "UsdTransform2d":
        transform = _st_transform(src[0], tc)
        inner = src[0].GetInput("in")
        src = _value_source(inner)[1] if inner else None
    if src is not None:
        st_name = _primvar_reader(src[0]) or st_name
    return UVTexture(
        file=resolved, st_primvar=st_name,
        wrap_s=str(get("wrapS", "useMetadata")), wrap_t=str(get("wrapT", "useMetadata")),
        scale=np.array(get("scale", (1.0, 1.0, 1.0, 1.0)), dtype=np.float64),
        bias=np.array(get("bias", (0.0, 0.0, 0.0, 0.0)), dtype=np.float64),
        source_color_space=str(get("sourceColorSpace", "auto")), output=str(output), st_transform=transform,
        fallback=np.array(get("fallback", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64))
