"""GPU uploads of the delegate's textures: transfer and inter-reflection layers, albedo maps.

Texture arrays of SH layers are bilinear and clamped, rows uploaded
bottom-up (:func:`prtusd.render.packing.gl_rows`: the USD ``st``
convention, ``v = 0`` the image's bottom row), in the precision the render
asks for (``float`` f4 or ``half`` f2). Albedo maps are RGBA f4 with
mipmaps, repeating unless their wrap mode clamps; so are the other textured inputs
(:data:`INPUT_NAMES`, glsl/inputs.glsl), bound by :func:`bind_inputs` at ``UNIT_INPUTS + k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from prtusd.render.gpu import UNIT_EMISSION_BOUNCE, UNIT_INPUTS, UNIT_TRANSFER_BACK, set_uniform
from prtusd.render.packing import gl_rows
from prtusd.store.textures import read_sh_texture

#: The textured inputs of glsl/inputs.glsl, in its order (INPUT_ROUGHNESS 0 … INPUT_NORMAL 4).
INPUT_NAMES = ("roughness", "metallic", "opacity", "emissiveColor", "normal")
_CHANNEL = {"rgb": 0, "r": 1, "g": 2, "b": 3, "a": 4}


@dataclass
class TransferTexture:
    """A transfer (T0) or packed inter-reflection (T1) texture on the GPU.

    ``data`` is the CPU copy vertex shading samples: T0 as (H, W, k), T1 in
    the packed layout (H, W, 4·layers), float32 image rows.
    """

    texture: object                 # moderngl.TextureArray
    bands: int
    width: int
    height: int
    data: np.ndarray | None = None
    nbytes: int = 0


def upload_layers(ctx, data: np.ndarray, bands: int, keep: bool, dtype: str) -> TransferTexture:
    """(H, W, 4·layers) image rows → a bilinear, clamped RGBA texture array (rows bottom-up) of ``dtype``."""
    h, w = data.shape[:2]
    layers = data.shape[2] // 4
    arr = np.ascontiguousarray(np.moveaxis(gl_rows(data).reshape(h, w, layers, 4), 2, 0))
    payload = arr.astype(np.float16) if dtype == "f2" else arr
    texture = ctx.texture_array((w, h, layers), 4, payload.tobytes(), dtype=dtype)
    texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
    texture.repeat_x = False
    texture.repeat_y = False
    return TransferTexture(texture=texture, bands=bands, width=w, height=h, data=data if keep else None,
                           nbytes=payload.nbytes)


def emission_layers(path: str) -> np.ndarray:
    """T1's emitted term (``prt:interreflection:emissionFile``, one band) as (H, W, 4) image rows, rgb =
    E_00 of R, G, B: :func:`upload_layers`' input for glsl/interreflection.glsl's ``u_emission_bounce``."""
    tex = read_sh_texture(path, expect_kind="interreflection")
    rgba = np.zeros(tex.data.shape[:2] + (4,), np.float32)
    rgba[..., :3] = tex.data[:, :, 0, :]
    return rgba


def bind_sides(prog, back: TransferTexture | None, emission: TransferTexture | None, dummy, bounces: int) -> None:
    """A mesh's back-face T0 (glsl/transfer.glsl) and, with bounces, T1's emitted term: flags and units."""
    for flag, tex, unit, used in (("u_has_transfer_back", back, UNIT_TRANSFER_BACK, True),
                                  ("u_has_emission_bounce", emission, UNIT_EMISSION_BOUNCE, bounces)):
        if used:
            set_uniform(prog, flag, int(tex is not None))
            (tex.texture if tex is not None else dummy).use(location=unit)


def albedo_texture(ctx, rgba: np.ndarray, tex):
    """A material's (H, W, 4) linear albedo texels as a mipmapped texture with ``tex``'s wrap modes."""
    height, width = rgba.shape[:2]
    texture = ctx.texture((width, height), 4, gl_rows(rgba).tobytes(), dtype="f4")
    texture.build_mipmaps()
    texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    texture.repeat_x = tex.wrap_s not in ("clamp", "black")
    texture.repeat_y = tex.wrap_t not in ("clamp", "black")
    return texture


def st_rows(tex) -> tuple[np.ndarray, np.ndarray]:
    """The two rows (s, t) of a texture's ``UsdTransform2d`` st map (identity without one)."""
    m = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) if tex is None or tex.st_transform is None \
        else np.asarray(tex.st_transform, np.float64)
    return m[0].astype(np.float32), m[1].astype(np.float32)


def bind_inputs(prog, mat, textures: dict, dummy, albedo=None) -> None:
    """The uniforms and textures of glsl/inputs.glsl for material ``mat`` (``textures``: input → GL
    texture of the ones uploaded), its constants (emission, opacity, threshold, the primvar colour
    switch) and the ``UsdTransform2d`` of ``albedo``, its diffuse texture when bound."""
    albedo_s, albedo_t = st_rows(albedo)
    for name, value in (("u_albedo_st_s", albedo_s), ("u_albedo_st_t", albedo_t),
                        ("u_emissive_color", np.asarray(mat.emissive_color, np.float32))):
        if name in prog:
            prog[name].write(np.ascontiguousarray(value, np.float32).tobytes())
    for name, value in (("u_has_color_primvar", int(bool(mat.color_primvar))), ("u_opacity", float(mat.opacity)),
                        ("u_opacity_threshold", float(mat.opacity_threshold)),
                        ("u_opacity_transparent", int(getattr(mat, "opacity_mode", "transparent") != "presence"))):
        if name in prog:
            prog[name].value = value
    n = len(INPUT_NAMES)
    has, channel = np.zeros(n, np.int32), np.zeros(n, np.int32)
    scale, bias = np.ones((n, 4), np.float32), np.zeros((n, 4), np.float32)
    s_rows, t_rows = np.zeros((n, 3), np.float32), np.zeros((n, 3), np.float32)
    for k, name in enumerate(INPUT_NAMES):
        tex = mat.textures.get(name) if name in textures else None
        s_rows[k], t_rows[k] = st_rows(tex)
        if tex is not None:
            has[k], channel[k] = 1, _CHANNEL.get(tex.output, 0)
            scale[k], bias[k] = np.asarray(tex.scale, np.float32), np.asarray(tex.bias, np.float32)
        (textures[name] if tex is not None else dummy).use(location=UNIT_INPUTS + k)
    for uname, value in (("u_input_has", has), ("u_input_channel", channel), ("u_input_scale", scale),
                         ("u_input_bias", bias), ("u_input_st_s", s_rows), ("u_input_st_t", t_rows)):
        try:
            member = prog[uname]
        except KeyError:
            continue
        length = max(int(getattr(member, "array_length", 1)), 1)   # the compiler may trim the array
        member.write(np.ascontiguousarray(value[:length]).tobytes())
