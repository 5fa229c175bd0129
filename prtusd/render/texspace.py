"""Texture-space TPFL (``--method tpfl-texture``): the view-free half of the glossy term, per texel.

With the light fixed, TPFL's ``u_c = M_cᵀ T`` (``M_c = Σ_i C_ijk L_i,c``,
:mod:`prtusd.render.glossy`) does not depend on the view. It is computed
once per light change, per texel of each transfer texture at its own
resolution, by a compute shader (``glsl/tpfl_texture.comp``), together with
the diffuse term ``(1/π) Σ_i L_i T_i`` and, with ``bounces=1``, T1
(``u_c += s_c T1_c``, diffuse ``+= s √(4π)/π T1_00``). The fragment
(``glsl/tpfl_texture.glsl``) fetches u bilinearly at the transfer UV and
forms ``glossy_c = Σ_k u_c,k ρ_k(r)``: O(k) work like the diffuse method,
and neither T nor T1 is read. u is linear in T, so bilinear u equals ``Mᵀ``
of bilinear T: the frame is per-fragment TPFL's, summed in another order.

The u texture (:class:`UTexture`)
    An RGBA texture array of ``3·⌈k_u/4⌉ + 1`` layers (:func:`u_layers`):
    layer ``c·⌈k_u/4⌉ + q`` holds ``u_c,4q…4q+3``, the last one the diffuse
    RGB, in the render's texture precision (RGBA32F or RGBA16F), bilinear,
    clamped, no mipmaps (as T). ``k_u = B_u²`` with ``B_u`` the bands where
    the prim's lobe has weight (:func:`lobe_bands`: the bands up to the last
    one whose zonal factor exceeds :data:`U_TOLERANCE` of band 0's, the
    largest over the prim's materials; the GGX lobe's over every n·v of the
    table at the material's roughness, :func:`ggx_lobe_bands`, and every band
    where roughness is textured); the lobe's higher bands multiply u by
    zero, so they are not stored. Bytes per texel: 16·(3⌈B_u²/4⌉ + 1) in
    float, half that in half (:func:`u_bytes_per_texel`): 352 at 5 bands (T0:
    112), 208 at 4, 160 at 3, 64 at 2. T stays on the GPU beside it (the next
    light change reads it).
Where it is per-fragment TPFL instead
    A u is the light in one frame: a transfer texture drawn under more than
    one rotation (kept asset-scope instances, each with its own light
    rotation) would need one u per rotation, which does not pay, so all its
    prims are shaded by per-fragment TPFL (:attr:`TextureSpace.per_fragment`
    names them); so are unbaked meshes (their transfer is the normal's, not
    a texture's), a T1 of another size than its T0, two-sided open meshes
    (their back faces read a second T0) and, with ``bounces=1``, meshes whose
    bounce holds emitters' light (the emitted term beside T1). With
    ``shading="vertex"`` the method is TPFL per vertex: the corners' terms
    are already computed once per vertex, so no u texture is made.
When it is computed
    :meth:`TextureSpace.update`, every sync: a u whose light version,
    rotation or bands changed is recomputed, unless ``defer`` (``prtusd
    view`` while the dome turns): then its prims are drawn by per-fragment
    TPFL until a sync without ``defer``. :attr:`TextureSpaceStats.last_ms`
    is the wall time of the last update (glFinish-bracketed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import moderngl
import numpy as np

from prtusd.render.gpu import (
    IMAGE_TPFL_TEXTURE,
    UNIT_INTERREFLECTION,
    UNIT_TPFL_TEXTURE,
    UNIT_TRANSFER,
    set_uniform,
)
from prtusd.render.methods import by_name
from prtusd.shmath import ggx_table

U_TOLERANCE = 1e-4
"""A band of the lobe has weight when its zonal factor exceeds this share of band 0's."""

GROUP = 8
"""The compute shader's work group is GROUP × GROUP texels."""

_FORMATS = {"f4": ("rgba32f", 16), "f2": ("rgba16f", 8)}


def lobe_bands(factors) -> int:
    """Bands up to the last whose ``|factor|`` exceeds :data:`U_TOLERANCE`·``|factor_0|`` (at least 1)."""
    f = np.abs(np.asarray(factors, dtype=np.float64))
    heavy = np.nonzero(f > U_TOLERANCE * (f[0] if f[0] > 0 else 1.0))[0]
    return int(heavy.max()) + 1 if heavy.size else 1


def ggx_lobe_bands(roughness: float, bands: int) -> int:
    """:func:`lobe_bands` of the GGX lobe table at ``roughness``: the largest factor of either F0 part
    over every n·v node and the two roughness nodes around it (the shader interpolates between them)."""
    t = ggx_table.load_table()
    j = int(np.clip(np.searchsorted(t.roughness, roughness, side="right") - 1, 0, t.roughness.size - 2))
    z = np.abs(np.concatenate([t.zonal_a[j:j + 2, :, bands - 1, :bands],
                               t.zonal_b[j:j + 2, :, bands - 1, :bands]])).max(axis=(0, 1))
    return lobe_bands(z * np.sqrt(4.0 * np.pi / (2 * np.arange(bands) + 1)))


def u_layers(bands: int) -> int:
    """RGBA layers of a u texture of ``bands`` bands (module docs)."""
    return 3 * ((bands * bands + 3) // 4) + 1


def u_bytes_per_texel(bands: int, dtype: str = "f4") -> int:
    """GPU bytes per texel of a u texture (``dtype`` ``"f4"`` or ``"f2"``)."""
    return u_layers(bands) * _FORMATS[dtype][1]


@dataclass
class UTexture:
    """One u texture: a transfer texture (and its T1) under one light rotation."""

    texture: object                 # moderngl.TextureArray
    bands: int
    size: tuple[int, int]
    source: object                  # the TransferTexture it is made of (kept alive: keyed by id)
    interreflection: object | None
    prim: int                       # a prim drawn with it (its light block is the u's light)
    want: tuple = ()                # (light version, rotation key, bands) it should be made for
    made: tuple | None = None       # ... and what it was made for

    @property
    def ready(self) -> bool:
        return self.made == self.want


@dataclass
class TextureSpaceStats:
    """What the texture-space pass did (tests and the benchmark read it)."""

    updates: int = 0                # u textures computed
    texels: int = 0                 # texels computed
    last_ms: float = 0.0            # wall time of the last update that computed any
    deferred: int = 0               # syncs that left a stale u for per-fragment TPFL


@dataclass
class TextureSpace:
    """The u textures of one delegate (module docs)."""

    gl: object
    bands: int
    dtype: str = "f4"
    bounces: int = 0
    lobe: str = "phong"                                    # the delegate's glossy lobe (render/glossy.py)
    entries: dict = field(default_factory=dict)
    of_mesh: list = field(default_factory=list)            # per mesh: its entry's key, or None
    per_fragment: list = field(default_factory=list)       # (prim path, reason) drawn by per-fragment TPFL
    stats: TextureSpaceStats = field(default_factory=TextureSpaceStats)
    _unchanged: tuple = ()

    def update(self, meshes, materials, prim_lights, light_version, defer: bool = False, uploads=None) -> None:
        """Plan which mesh reads which u, and compute the stale ones unless ``defer``.

        ``uploads`` counts the delegate's mesh and material uploads: while it,
        the light version and the prims' rotations hold and nothing is stale,
        the plan stands and nothing is done (a camera move costs no pass over the prims).
        """
        unchanged = (uploads, light_version, id(prim_lights.keys), len(meshes))
        if uploads is not None and unchanged == self._unchanged and all(e.ready for e in self.entries.values()):
            return
        self._unchanged = unchanged
        rotations: dict[int, set] = {}
        for res in meshes:
            if res.transfer is not None:
                rotations.setdefault(id(res.transfer), set()).add(prim_lights.keys[res.rmesh.prim_id])
        self.of_mesh, self.per_fragment = [], []
        wanted: dict[tuple, list] = {}
        for res in meshes:
            key, why = self._key(res, rotations, prim_lights)
            self.of_mesh.append(key)
            if key is None:
                self.per_fragment.append((res.rmesh.path, why))
            else:
                wanted.setdefault(key, []).append(res)
        for key in [k for k in self.entries if k not in wanted]:
            self.entries.pop(key).texture.release()
        for key, group in wanted.items():
            bands = max(self._bands(res, materials) for res in group)
            want = (light_version, key[2], bands)
            entry = self.entries.get(key)
            if entry is not None and entry.bands != bands:
                self.entries.pop(key).texture.release()
                entry = None
            if entry is None:
                t = group[0].transfer
                tex = self.gl.ctx.texture_array((t.width, t.height, u_layers(bands)), 4, dtype=self.dtype)
                tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
                tex.repeat_x = tex.repeat_y = False
                entry = self.entries[key] = UTexture(tex, bands, (t.width, t.height), t, group[0].interreflection,
                                                     group[0].rmesh.prim_id)
            entry.want = want
        stale = [e for e in self.entries.values() if not e.ready]
        if stale and defer:
            self.stats.deferred += 1
        elif stale:
            self._compute(stale, prim_lights)

    def _key(self, res, rotations, prim_lights):
        if res.transfer is None:
            return None, "no transfer texture (unshadowed fallback)"
        if len(rotations[id(res.transfer)]) > 1:
            return None, f"its texture is drawn under {len(rotations[id(res.transfer)])} rotations"
        if getattr(res, "transfer_back", None) is not None:
            return None, "its back faces read a second T0 (a two-sided open mesh)"
        if self.bounces and getattr(res, "emission_bounce", None) is not None:
            return None, "its bounce holds emitters' light (the emitted term beside T1)"
        t1 = res.interreflection if self.bounces else None
        if t1 is not None and (t1.width, t1.height) != (res.transfer.width, res.transfer.height):
            return None, "its T1 and T0 differ in size"
        return (id(res.transfer), id(t1), prim_lights.keys[res.rmesh.prim_id]), ""

    def _bands(self, res, materials) -> int:
        picked = [materials[d.material] for d in res.draws if 0 <= d.material < len(materials)]
        if len(picked) < len(res.draws) or not picked:
            return self.bands                  # the fallback material (or none): every band
        if self.lobe != "ggx":
            return min(self.bands, max(lobe_bands(m.glossy.lobe_factors) for m in picked))
        if any("roughness" in m.material.textures for m in picked):
            return self.bands                  # textured roughness: any roughness of the table
        return min(self.bands, max(ggx_lobe_bands(m.material.roughness, self.bands) for m in picked))

    def _compute(self, stale: list[UTexture], prim_lights) -> None:
        ctx = self.gl.ctx
        ctx.finish()
        t0 = time.perf_counter()
        for e in stale:
            defines = {"SH_BANDS": self.bands, "METHOD": by_name("tpfl-texture").define, "BOUNCES": self.bounces,
                       "TPFL_TEXTURE": e.bands, "U_FORMAT": _FORMATS[self.dtype][0]}
            cs = self.gl.compute("tpfl_texture.comp", defines)
            prim_lights.bind(e.prim)                 # LightSH and TpflMatrix of the u's frame
            e.source.texture.use(location=UNIT_TRANSFER)
            if self.bounces:
                set_uniform(cs, "u_has_interreflection", int(e.interreflection is not None))
                if e.interreflection is not None:
                    e.interreflection.texture.use(location=UNIT_INTERREFLECTION)
            e.texture.bind_to_image(IMAGE_TPFL_TEXTURE, read=False, write=True)
            w, h = e.size
            cs.run(-(-w // GROUP), -(-h // GROUP), 1)
            e.made = e.want
            self.stats.updates += 1
            self.stats.texels += w * h
        ctx.memory_barrier()
        ctx.finish()
        self.stats.last_ms = 1e3 * (time.perf_counter() - t0)
        self.gl.check("computing the texture-space TPFL textures")

    def ready(self, index: int) -> UTexture | None:
        """Mesh ``index``'s u when it is made for the current light, else None (per-fragment TPFL)."""
        key = self.of_mesh[index] if index < len(self.of_mesh) else None
        entry = self.entries.get(key) if key is not None else None
        return entry if entry is not None and entry.ready else None

    def program(self, defines: dict, u: UTexture):
        """The shading program that reads ``u`` (``defines``: the delegate's, WRITE_AUX set)."""
        return self.gl.program("mesh.vert", "shade.frag", dict(defines, TPFL_TEXTURE=u.bands))

    def bind(self, index: int) -> None:
        """Mesh ``index``'s u at ``UNIT_TPFL_TEXTURE`` for the next draw, when it has one."""
        u = self.ready(index)
        if u is not None:
            u.texture.use(location=UNIT_TPFL_TEXTURE)

    @property
    def nbytes(self) -> int:
        """GPU bytes of the u textures."""
        return sum(e.size[0] * e.size[1] * u_bytes_per_texel(e.bands, self.dtype) for e in self.entries.values())

    def release(self) -> None:
        for e in self.entries.values():
            e.texture.release()
        self.entries.clear()
