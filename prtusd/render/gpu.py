"""GPU plumbing the delegate, the passes and the probe share: binding points, block packing, uniforms.

- Binding points, texture and image units (``BINDING_*``, ``UNIT_*``, ``IMAGE_*``): defined
  here once; every shader gets them as ``#define``s
  (:func:`shader_constants`, injected by :mod:`prtusd.render.shaders`).
- :func:`light_block_bytes` packs the std140 ``LightSH`` uniform block from
  (k, 3) light coefficients and the world → prim rotation (:func:`light_block_size`
  is its size; :func:`light_blocks_bytes` packs many, one per prim, at a
  stride: the per-prim light table of :mod:`prtusd.render.primlight`);
  :func:`pack_vec4` pads (N, k) coefficients to vec4s, the packed transfer
  layout of the per-corner storage buffers.
- :func:`mat_bytes` turns a numpy column-vector matrix (the package's
  convention, :mod:`prtusd.usd.xform`) into GL's column-major float32
  bytes; :func:`set_uniform` sets a uniform only if the compiler kept it.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath.sh import bands_of

BINDING_LIGHT_BLOCK = 0             #: uniform block LightSH (bound per draw: the prim's range of the light table)
BINDING_METHOD_BLOCK = 1            #: TPFL: uniform block TpflMatrix (per draw); TP: storage buffer Tripling
BINDING_CORNER_TRANSFER = 0         #: storage: per-corner transfer (vertex shading)
BINDING_CORNER_INTERREFLECTION = 2  #: storage: per-corner T1 (vertex shading, BOUNCES 1)
UNIT_TRANSFER = 0                   #: sampler2DArray: transfer texture, SH_VEC4 RGBA layers
UNIT_ALBEDO = 1                     #: sampler2D: diffuseColor texture
UNIT_ENV = 2                        #: sampler2D: the dome's latlong image (background)
UNIT_MS_NORMAL = 4                  #: resolve pass: multisampled normal
UNIT_MS_PRIM = 5                    #: resolve pass: multisampled prim id
UNIT_MS_DEPTH = 6                   #: resolve pass: multisampled depth
UNIT_INTERREFLECTION = 7            #: sampler2DArray: T1, T1_LAYERS RGBA layers (BOUNCES 1)
UNIT_SUN_SHADOW = 8                 #: sampler2DShadow[SUN_SHADOWS]: the sharp suns' shadow maps (8 onward)
UNIT_SUN_DEPTH = 12                 #: sampler2D[SUN_SHADOWS]: the same maps, no compare (blocker search)
UNIT_DEBUG = 16                     #: sampler2D: a debug view's per-mesh map (render/debugviews.py)
UNIT_TPFL_TEXTURE = 17              #: sampler2DArray: texture-space TPFL's u (render/texspace.py)
IMAGE_TPFL_TEXTURE = 0              #: image2DArray: the u texture its compute shader writes (image unit)
UNIT_INPUTS = 20                    #: sampler2D[5]: textured roughness, metallic, opacity, emission, normal
UNIT_EMISSION_BOUNCE = 3            #: sampler2DArray: T1's emitted term, 1 RGBA layer (BOUNCES 1)
UNIT_TRANSFER_BACK = 19             #: sampler2DArray: a two-sided open mesh's back-face T0 (as UNIT_TRANSFER)
UNIT_LOBE_TABLE = 18                #: sampler2DArray: the GGX lobe table (render/glossy.py, LOBE_GGX 1)


def shader_constants() -> dict[str, int]:
    """Every binding point and texture unit above, by name: the ``#define``s every shader gets."""
    return {name: value for name, value in globals().items()
            if name.startswith(("BINDING_", "UNIT_", "IMAGE_")) and isinstance(value, int)}


def mat_bytes(m: np.ndarray) -> bytes:
    """A numpy (column-vector) matrix as GL column-major float32 bytes."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float32).T).tobytes()


def light_block_bytes(light: np.ndarray, scale=None, to_prim=None) -> bytes:
    """The std140 ``LightSH`` block of glsl/common.glsl for (k, 3) light coefficients.

    ``light_sh[k]`` (RGB per coefficient, w unused), then ``light_packed``:
    per channel, the coefficients four to a vec4, zero-padded; then
    ``light_scale``: the dome's ``intensity·2^exposure·color`` (RGB, default
    1), what T1 (stored per unit scale) is multiplied by; then
    ``light_to_prim[3]``: the rows of ``Rᵀ`` (world → the prim's frame, xyz;
    w unused), identity by default. ``light`` is the light *in that frame*.
    """
    return light_blocks_bytes(np.asarray(light)[None], scale, None if to_prim is None else np.asarray(to_prim)[None])


def light_blocks_bytes(lights: np.ndarray, scale=None, to_prim=None, stride: int | None = None,
                       glossy: np.ndarray | None = None) -> bytes:
    """N ``LightSH`` blocks (:func:`light_block_bytes`), block n at byte ``n·stride`` (zero-padded).

    ``lights`` (N, k, 3), ``to_prim`` (N, 3, 3) or None (identity);
    ``stride`` defaults to :func:`light_block_size` (it must be at least that
    and a multiple of 16). ``glossy`` (N, k, 3): the glossy term's light
    (``light_sh``) where it differs from the diffuse term's (``light_packed``,
    ``lights``); default ``lights``.
    """
    lights = np.asarray(lights, dtype=np.float32)
    n, k = lights.shape[:2]
    vec4s = (k + 3) // 4
    size = light_block_size(bands_of(k))
    stride = size if stride is None else int(stride)
    per_coeff = np.zeros((n, k, 4), dtype=np.float32)
    per_coeff[..., :3] = lights if glossy is None else np.asarray(glossy, dtype=np.float32)
    packed = np.zeros((n, 3, 4 * vec4s), dtype=np.float32)
    packed[..., :k] = np.swapaxes(lights, 1, 2)
    tail = np.zeros((n, 4, 4), dtype=np.float32)
    tail[:, 0, :3] = np.broadcast_to(np.asarray(1.0 if scale is None else scale, dtype=np.float32), (3,))
    tail[:, 1:, :3] = np.eye(3, dtype=np.float32) if to_prim is None else np.asarray(to_prim, dtype=np.float32)
    out = np.zeros((n, stride // 4), dtype=np.float32)
    out[:, :size // 4] = np.concatenate([per_coeff.reshape(n, -1), packed.reshape(n, -1), tail.reshape(n, -1)], 1)
    return out.tobytes()


def light_block_size(bands: int) -> int:
    """Bytes of the ``LightSH`` block at ``bands`` bands."""
    k = bands * bands
    return 16 * (k + 3 * ((k + 3) // 4) + 1 + 3)


def aligned(size: int, alignment: int) -> int:
    """``size`` rounded up to a multiple of ``alignment`` (a per-draw uniform range's stride)."""
    alignment = max(int(alignment), 16)
    return -(-int(size) // alignment) * alignment


def pack_vec4(coeffs: np.ndarray) -> np.ndarray:
    """(N, k) → (N, 4·ceil(k/4)) float32, zero-padded: the packed transfer layout."""
    n, k = coeffs.shape
    out = np.zeros((n, 4 * ((k + 3) // 4)), dtype=np.float32)
    out[:, :k] = coeffs
    return out


def set_uniform(prog, name: str, value) -> None:
    """Set ``name`` if the program kept it (the compiler drops unused uniforms)."""
    try:
        member = prog[name]
    except KeyError:
        return
    if isinstance(value, np.ndarray):
        data = np.ascontiguousarray(value, dtype=np.float32).tobytes()
        size = getattr(member, "array_length", 0) * 4 * max(getattr(member, "dimension", 1), 1)
        # a float array the compiler trimmed to the elements a program reads (a debug view's T_00 alone)
        member.write(data[:size] if 0 < size < len(data) and getattr(member, "dimension", 1) == 1 else data)
    else:
        member.value = value
