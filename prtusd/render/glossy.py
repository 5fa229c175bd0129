"""CPU side of glossy PRT (TP, TPFL): lobe and Fresnel uniforms, the GGX lobe table, the tripling and TPFL buffers.

Two lobes (``lobe``, :data:`prtusd.render.methods.LOBES`; the shaders' ``LOBE_GGX``), both packed
here for the GPU from :mod:`prtusd.shmath` so the renderer and the reference
cannot drift. Per material the dielectric F0 and the effective metallic;
per fragment ``F0 = lerp(F0_dielectric, albedo, m)`` and ``F = Schlick(F0, n·v)``.

``ggx`` (default): UsdPreviewSurface's GGX (:mod:`prtusd.shmath.ggx`), the
split m-complete lobe of :mod:`prtusd.shmath.ggx_table` read per fragment
from the table texture (:func:`lobe_table_texels`) at (roughness, n·v):
``ρ_A,lm = Σ_{j≤l} w_A,lj·y_lm(d_j)``, ρ_B alike, d_j the table's nested
axes in the n–r plane (the whole B-band projection, no zonal fit), and

    Lo = (1−m)(1−F)·albedo/π·Σ_i L_i T_i + F0·Σ_ijk C_ijk L_i T_j ρ_A,k + Σ_ijk C_ijk L_i T_j ρ_B,k

(Fresnel at h·v inside the lobe). ``phong``: :mod:`prtusd.shmath.brdf`'s
normalized cosⁿ lobe about ``r = reflect(−v, n)``, per material its zonal
coefficients (exact closed form, optionally windowed),
``ρ_lm = √(4π/(2l+1))·z_l·y_lm(r)`` and

    Lo = (1−m)(1−F)·albedo/π·Σ_i L_i T_i + F·Σ_ijk C_ijk L_i T_j ρ_k.

The GGX lobe table (``u_lobe_table``, ``UNIT_LOBE_TABLE``)
-----------------------------------------------------------
A ``sampler2DArray`` RGBA32F of M × R texels (n·v nodes × roughness
nodes of :func:`prtusd.shmath.ggx_table.grid`, uniform in √μ and in
roughness) and ``⌈2W/4⌉`` layers, W = B(B+1)/2, holding for the shaders'
B bands the 2W weights ``w_A,lj`` then ``w_B,lj`` (l < B, j ≤ l, at
``l(l+1)/2 + j``), value v at layer v // 4, channel v % 4. The shader
interpolates it bilinearly with ``texelFetch`` (the arithmetic of
:func:`prtusd.shmath.ggx_table.lookup_axes`); ``u_lobe_sqrt_cos_min`` is √μ
of the first n·v node. Uploaded once per band count (per delegate).

Buffers (binding point 1 of ``glsl/common.glsl``, ``BINDING_METHOD_BLOCK``)
---------------------------------------------------------------------------
TP, sparse (:func:`tripling_buffer_bytes`)
    A shader storage buffer of the *unique* non-zero tripling entries,
    one per sorted index triple ``a ≤ b ≤ c`` (238 for B = 5 against the
    1,158 of the full list): std430 ``{int a, b, c; float w}``, 16 bytes,
    with ``w = C_abc·p/6`` where p is the number of distinct permutations of
    (a, b, c). C is symmetric in its three indices, so the full sum over
    ordered triples is, per unique triple,
    ``w·[L_a(T_bρ_c + T_cρ_b) + L_b(T_aρ_c + T_cρ_a) + L_c(T_aρ_b + T_bρ_a)]``
    (the six orderings count each distinct permutation 6/p times). The light
    stays free: it is read from the ``LightSH`` block every frame.
    Uploaded once per band count (per delegate).
TP, dense (:func:`dense_tripling_bytes`; the benchmark's baseline)
    The whole ``k³`` tensor, float32, index ``(i·k + j)·k + k'``.
TPFL (:func:`tpfl_block_bytes`, batched :func:`tpfl_blocks_bytes`)
    A std140 uniform block ``TpflMatrix`` of ``M_c = tpfl_matrix(L)`` per
    colour channel: ``vec4 tpfl_m[3·k·⌈k/4⌉]``, row j of channel c at
    ``(c·k + j)·⌈k/4⌉``, columns four to a vec4 (zero-padded). L is the
    light in the drawn prim's frame, so there is one block per distinct prim
    rotation, each drawn prim bound to its range
    (:mod:`prtusd.render.primlight`). Rewritten whenever the light or a
    rotation changes.

Windows
-------
``lobe_window`` is ``"none"`` (default), ``"hann"`` or ``"lanczos"``
(:func:`prtusd.shmath.zonal.window`, σ_0 = 1 keeps the lobe's mean): it multiplies
the lobe's zonal coefficients, not the light or the transfer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import permutations

import moderngl
import numpy as np

from prtusd.render.gpu import UNIT_LOBE_TABLE, set_uniform
from prtusd.shmath import brdf, ggx_table, triple

LOBE_WINDOWS = ("none", "hann", "lanczos")
"""``lobe_window`` values (:func:`prtusd.shmath.zonal.window` kinds)."""

TP_VARIANTS = ("sparse", "dense")
"""TP inner loops: the unique sparse entries, or the dense k³ loop (benchmark baseline)."""


@dataclass(frozen=True)
class GlossyMaterial:
    """One material's glossy uniforms (``glsl/material.glsl``).

    Attributes
    ----------
    lobe_factors : (B,) float32
        ``√(4π/(2l+1))·z_l`` (window applied): ``ρ_lm = lobe_factors[l]·y_lm(r)``
        (``u_lobe_zonal``).
    f0_dielectric : (3,) float32
        F0 before the metallic mix (``u_f0_dielectric``).
    metallic : float
        The effective metallic (``u_metallic_effective``).
    exponent : float
        The cosⁿ exponent the lobe comes from (for reports).
    clearcoat : (3,) tuple
        ``(weight, roughness, F0)`` of the clearcoat lobe (:func:`prtusd.shmath.brdf.clearcoat`;
        ``u_clearcoat``, ``u_clearcoat_roughness``, ``u_clearcoat_f0``); weight 0: none.
    """

    lobe_factors: np.ndarray
    f0_dielectric: np.ndarray
    metallic: float
    exponent: float
    clearcoat: tuple = (0.0, 0.01, 0.04)


def glossy_material(material, bands: int, window: str = "none") -> GlossyMaterial:
    """The glossy uniforms of ``material`` (a :class:`prtusd.usd.material.Material`) at ``bands``."""
    l = np.arange(bands)
    zonal = brdf.lobe_zonal(material, bands, None if window == "none" else window)
    factors = np.sqrt(4.0 * math.pi / (2 * l + 1)) * zonal
    return GlossyMaterial(lobe_factors=factors.astype(np.float32),
                          f0_dielectric=brdf.fresnel_f0_dielectric(material).astype(np.float32),
                          metallic=float(brdf.effective_metallic(material)),
                          exponent=float(brdf.lobe_exponent(material)),
                          clearcoat=brdf.clearcoat(material))


def lobe_table_texels(bands: int, table: ggx_table.LobeTable | None = None) -> tuple[np.ndarray, float]:
    """The GGX lobe table texture of ``bands`` bands (module docs): ``(layers, R, M, 4)`` float32 and √μ₀.

    Raises ValueError where the table's nodes are not uniform in roughness and √μ (the shader's indexing).
    """
    t = ggx_table.load_table() if table is None else table
    s = np.sqrt(t.cos_view.astype(np.float64))
    for nodes in (t.roughness, s):
        if not np.allclose(np.diff(nodes), (nodes[-1] - nodes[0]) / (nodes.size - 1), rtol=1e-6, atol=1e-9):
            raise ValueError("the GGX lobe table's nodes are not uniform in roughness and √(n·v)")
    if not (t.roughness[0] == 0.0 and t.roughness[-1] == 1.0 and s[-1] == 1.0):
        raise ValueError("the GGX lobe table must span roughness 0..1 and n·v up to 1")
    w = ggx_table.axis_count(int(bands))
    values = np.concatenate([t.axes_a[..., :w], t.axes_b[..., :w]], axis=-1)            # (R, M, 2W)
    layers = (2 * w + 3) // 4
    padded = np.zeros(values.shape[:2] + (4 * layers,), np.float32)
    padded[..., :values.shape[-1]] = values
    return np.ascontiguousarray(np.moveaxis(padded.reshape(values.shape[:2] + (layers, 4)), 2, 0)), float(s[0])


def lobe_table_texture(ctx, bands: int):
    """The GGX lobe table as a moderngl ``texture_array`` (:func:`lobe_table_texels`) and √μ₀."""
    texels, sqrt_cos_min = lobe_table_texels(bands)
    layers, rows, cols = texels.shape[:3]
    tex = ctx.texture_array((cols, rows, layers), 4, texels.tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex, sqrt_cos_min


def symmetric_tripling(bands: int) -> tuple[np.ndarray, np.ndarray]:
    """The unique tripling entries of ``bands`` bands and their weights.

    Returns
    -------
    abc : (U, 3) int32
        Sorted index triples ``a ≤ b ≤ c`` with ``C_abc ≠ 0``, lexicographic.
    weight : (U,) float64
        ``C_abc·p/6``, p the number of distinct permutations (module docs).
    """
    t = triple.tripling(bands)
    full = np.stack([t.i, t.j, t.k], axis=1)
    keep = (full[:, 0] <= full[:, 1]) & (full[:, 1] <= full[:, 2])
    abc = np.ascontiguousarray(full[keep], dtype=np.int32)
    distinct = np.array([len(set(permutations(row))) for row in abc.tolist()], dtype=np.float64)
    return abc, t.value[keep] * distinct / 6.0


def tripling_buffer_bytes(bands: int) -> bytes:
    """std430 ``{int a, b, c; float w}`` per unique entry (:func:`symmetric_tripling`)."""
    abc, weight = symmetric_tripling(bands)
    rec = np.zeros(abc.shape[0], dtype=[("a", "<i4"), ("b", "<i4"), ("c", "<i4"), ("w", "<f4")])
    rec["a"], rec["b"], rec["c"] = abc[:, 0], abc[:, 1], abc[:, 2]
    rec["w"] = weight
    return rec.tobytes()


def dense_tripling_bytes(bands: int) -> bytes:
    """The dense ``k³`` tensor, float32, row-major ``(i, j, k)``."""
    return np.ascontiguousarray(triple.tripling_dense(bands), dtype=np.float32).tobytes()


def tpfl_block_bytes(light: np.ndarray) -> bytes:
    """The std140 ``TpflMatrix`` block of (k, 3) light coefficients (module docs)."""
    light = np.asarray(light, dtype=np.float64)
    k = light.shape[0]
    vec4s = (k + 3) // 4
    mats = triple.tpfl_matrix(light)                      # (3, k, k)
    packed = np.zeros((3, k, 4 * vec4s), dtype=np.float32)
    packed[:, :, :k] = mats
    return packed.tobytes()


def tpfl_blocks_bytes(lights: np.ndarray, stride: int | None = None) -> bytes:
    """N ``TpflMatrix`` blocks of (N, k, 3) lights, block n at byte ``n·stride`` (zero-padded).

    One product with the dense tripling tensor for the whole batch,
    ``M_n,c = L_n,cᵀ · C.reshape(k, k²)``; equal to :func:`tpfl_block_bytes`
    per light to float32 rounding.
    """
    lights = np.asarray(lights, dtype=np.float64)
    n, k = lights.shape[:2]
    vec4s = (k + 3) // 4
    size = tpfl_block_size(int(round(k ** 0.5)))
    stride = size if stride is None else int(stride)
    dense = triple.tripling_dense(int(round(k ** 0.5))).reshape(k, k * k)
    mats = (np.swapaxes(lights, 1, 2).reshape(n * 3, k) @ dense).reshape(n, 3, k, k)
    packed = np.zeros((n, 3, k, 4 * vec4s), dtype=np.float32)
    packed[..., :k] = mats
    out = np.zeros((n, stride // 4), dtype=np.float32)
    out[:, :size // 4] = packed.reshape(n, -1)
    return out.tobytes()


def tpfl_block_size(bands: int) -> int:
    """Bytes of the ``TpflMatrix`` block at ``bands`` bands."""
    k = bands * bands
    return 3 * k * 4 * ((k + 3) // 4) * 4


def set_material_uniforms(prog, glossy: GlossyMaterial) -> None:
    """Write ``u_lobe_zonal``, ``u_f0_dielectric``, ``u_metallic_effective`` and the clearcoat's (those the program kept)."""
    set_uniform(prog, "u_lobe_zonal", glossy.lobe_factors)
    set_uniform(prog, "u_f0_dielectric", glossy.f0_dielectric)
    set_uniform(prog, "u_metallic_effective", float(glossy.metallic))
    for name, value in zip(("u_clearcoat", "u_clearcoat_roughness", "u_clearcoat_f0"), glossy.clearcoat):
        set_uniform(prog, name, float(value))


def bind_lobe_table(prog, texture, sqrt_cos_min: float) -> None:
    """Bind the GGX lobe table (:func:`lobe_table_texture`) at ``UNIT_LOBE_TABLE`` and set ``u_lobe_sqrt_cos_min``."""
    texture.use(location=UNIT_LOBE_TABLE)
    set_uniform(prog, "u_lobe_sqrt_cos_min", float(sqrt_cos_min))
