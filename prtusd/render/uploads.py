"""GPU uploads of the delegate's textures: transfer and inter-reflection layers, albedo maps.

Texture arrays of SH layers are bilinear and clamped, rows uploaded
bottom-up (:func:`prtusd.render.packing.gl_rows`: the USD ``st``
convention, ``v = 0`` the image's bottom row), in the precision the render
asks for (``float`` f4 or ``half`` f2). Albedo maps are RGBA f4 with
mipmaps, repeating unless their wrap mode clamps.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from prtusd.render.packing import gl_rows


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


def albedo_texture(ctx, rgba: np.ndarray, tex):
    """A material's (H, W, 4) linear albedo texels as a mipmapped texture with ``tex``'s wrap modes."""
    height, width = rgba.shape[:2]
    texture = ctx.texture((width, height), 4, gl_rows(rgba).tobytes(), dtype="f4")
    texture.build_mipmaps()
    texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    texture.repeat_x = tex.wrap_s not in ("clamp", "black")
    texture.repeat_y = tex.wrap_t not in ("clamp", "black")
    return texture
