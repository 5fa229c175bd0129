"""The per-prim light table: the light in every drawn prim's own frame, one ``LightSH`` block per prim.

A transfer stored in the prim's frame (``prt:transfer:frame = "object"``,
docs/conventions.md "The prim's own frame") is shaded with the light rotated
into that frame: with ``R`` the prim's render-time frame
(:func:`prtusd.usd.xform.prim_frame` of its ``local_to_world``),
``L'(ω) = L(R ω)``, i.e. ``L' = D(Rᵀ) L``
(:func:`prtusd.shmath.shrotation.rotate_coefficients`); the glossy lobe and the
unshadowed fallback are evaluated at ``Rᵀ r`` and ``Rᵀ n``. A world-frame
record (and an unbaked mesh) has ``R = I`` and its block holds the light's
coefficients unchanged, so it renders exactly as before.

GPU layout (one design, reused by per-prim lights)
--------------------------------------------------
Light table
    One buffer of N std140 ``LightSH`` blocks (glsl/common.glsl,
    :func:`prtusd.render.gpu.light_blocks_bytes`), block n for render prim n
    (its ``prim_id``) at byte ``n·stride``, ``stride`` =
    :func:`~prtusd.render.gpu.light_block_size` rounded up to
    ``GL_UNIFORM_BUFFER_OFFSET_ALIGNMENT``. A block: ``light_sh[k]``,
    ``light_packed[3·⌈k/4⌉]`` (the light in the prim's frame),
    ``light_scale``, ``light_to_prim[3]`` (the rows of Rᵀ). Each draw binds
    its prim's range at ``BINDING_LIGHT_BLOCK`` (:meth:`PrimLightTable.bind`),
    so the shaders read one ``LightSH`` block as before: no index, no
    divergence, uniform-buffer reads. 800 bytes a prim at 5 bands (1 KiB with
    a 256-byte alignment): 10 MB for 10,000 prims. A light evaluated per prim
    (an area light's SH at the prim) is added into the same block.
Diffuse and glossy light
    ``light_packed`` is the diffuse term's light, ``light_sh`` (and TPFL's
    matrices) the glossy term's: equal unless a light's ``specular``
    multiplier differs from its ``diffuse`` one (docs/lights.md).
Per-prim lights
    Area lights (Sphere, Disk, Rect, Cylinder, mesh) are seen from each prim's
    bounding-box centre: ``local`` (N, k, 3, world) is added to the light of
    prim n before its rotation. A prim's key (what shares a rotated light and
    a TPFL matrix) is then its rotation and its local light's bytes.
TPFL matrices
    ``M_c = Σ_i C_ijk L'_i`` depends on the rotated light, so there is one
    ``TpflMatrix`` block (:func:`prtusd.render.glossy.tpfl_blocks_bytes`) per
    *distinct* rotation (prims with equal R share one), in a second buffer at
    ``tpfl_stride`` (8,400 bytes at 5 bands, 8,448 aligned to 256), bound
    per draw at ``BINDING_METHOD_BLOCK``: 10,000 distinct rotations are
    84 MB (75 MB unpadded).

Updates
-------
:meth:`PrimLightTable.update` runs every sync: when the light changed (the
delegate re-projected it) every block is rewritten; otherwise only prims
whose rotation changed are (rotations computed once per distinct R, in one
batch), and a TPFL matrix is computed only for a rotation not in the table.
Nothing at all when neither changed (a camera move costs nothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prtusd.render.glossy import tpfl_block_size, tpfl_blocks_bytes
from prtusd.render.gpu import (
    BINDING_LIGHT_BLOCK,
    BINDING_METHOD_BLOCK,
    aligned,
    light_block_size,
    light_blocks_bytes,
)
from prtusd.shmath.lighting import area_light_coefficients, has_specular_split, light_coefficients
from prtusd.shmath.shrotation import rotate_coefficients

ROTATION_QUANTUM = 2.0 ** -20
"""Rotations whose entries agree to this share one rotated light and one TPFL matrix (a prim's R
carries its parents' float rounding, so equal orientations are rarely equal bit for bit)."""


def rotation_key(to_prim: np.ndarray) -> bytes:
    """Bytes that equal for rotations equal to :data:`ROTATION_QUANTUM` (entries rounded to it)."""
    return np.rint(np.asarray(to_prim, dtype=np.float64) / ROTATION_QUANTUM).astype(np.int64).tobytes()


_IDENTITY = np.eye(3)
_IDENTITY_KEY = rotation_key(_IDENTITY)


def lights_in_frames(light: np.ndarray, to_prim: np.ndarray) -> np.ndarray:
    """(N, k, 3): ``light`` (k, 3) rotated into each frame; ``to_prim`` (N, 3, 3) is Rᵀ per prim.

    ``L' = D(Rᵀ) L`` (the coefficients of ``L ∘ R``); an identity frame gets
    ``light`` itself, bit for bit.
    """
    to_prim = np.asarray(to_prim, dtype=np.float64).reshape(-1, 3, 3)
    out = np.empty((to_prim.shape[0],) + np.shape(light), dtype=np.float64)
    ident = np.all(to_prim == _IDENTITY, axis=(1, 2))
    out[ident] = light
    if (~ident).any():
        out[~ident] = rotate_coefficients(light, to_prim[~ident])
    return out


def glossy_light(lights, bands: int, window: str):
    """(k, 3) the glossy term's world light without area lights where a light's specular multiplier differs
    from its diffuse one, else None (the glossy term reads the diffuse light)."""
    if not has_specular_split(lights):
        return None
    return light_coefficients(lights, bands, window=window, area=False, term="specular")


def local_lights(scene, bands: int, light_key, cached, cached_key):
    """((N, k, 3) diffuse, glossy) the scene's area lights seen from each render mesh's box centre, and the key.

    ``(None, None)`` without area lights; ``cached`` is returned while the
    light (``light_key``) and the centres are unchanged.
    """
    lights = getattr(scene, "lights", None)
    if lights is None or not lights.area:
        return (None, None), None
    centres = np.array([0.5 * (rm.mesh.points.min(0) + rm.mesh.points.max(0)) for rm in scene.meshes]).reshape(-1, 3)
    key = (light_key, centres.tobytes())
    if key == cached_key:
        return cached, key
    diffuse = area_light_coefficients(lights, centres, bands)
    glossy = area_light_coefficients(lights, centres, bands, term="specular") if has_specular_split(lights) \
        else diffuse
    return (diffuse, glossy), key


@dataclass
class PrimLightStats:
    """What the table computed (tests check that a camera move computes nothing)."""

    rotations: int = 0          # distinct rotations of the light computed (the identity is none)
    block_writes: int = 0       # light blocks written
    tpfl_matrices: int = 0      # TPFL blocks computed


class PrimLightTable:
    """The light blocks of every drawn prim, and TPFL's matrices per distinct rotation (module docs).

    Parameters
    ----------
    ctx : moderngl.Context
    bands : int
    tpfl : bool
        Also keep the TPFL matrices.
    alignment : int, optional
        Stride alignment; default the context's ``GL_UNIFORM_BUFFER_OFFSET_ALIGNMENT``
        (16 on llvmpipe, 256 on most discrete GPUs).
    """

    def __init__(self, ctx, bands: int, tpfl: bool, alignment: int | None = None) -> None:
        self.ctx = ctx
        self.bands = int(bands)
        if alignment is None:
            alignment = int(ctx.info.get("GL_UNIFORM_BUFFER_OFFSET_ALIGNMENT", 256) or 256)
        self.size = light_block_size(self.bands)
        self.stride = aligned(self.size, alignment)
        self.tpfl = bool(tpfl)
        self.tpfl_size = tpfl_block_size(self.bands)
        self.tpfl_stride = aligned(self.tpfl_size, alignment)
        self.buffer = None
        self.tpfl_buffer = None
        self.keys: list[bytes] = []
        self.tpfl_slot: list[int] = []
        self._tpfl_slots: dict[bytes, int] = {}
        self._light_version = None
        self._light = None
        self._frames = None
        self._extra: list[bytes] = []
        self._world: dict = {}
        self.stats = PrimLightStats()

    # ------------------------------------------------------------ update

    def update(self, light: np.ndarray, scale, to_prim: np.ndarray, light_version, *, glossy=None,
               local=None, local_glossy=None) -> None:
        """Bring the table to ``light`` (k, 3, world) and the prims' ``to_prim`` (N, 3, 3) rotations.

        ``light_version`` changes whenever the light did (then every block is
        rewritten). ``glossy`` (k, 3): the glossy term's light when it differs
        (the lights' ``specular`` multipliers; default ``light``); ``local`` and
        ``local_glossy`` (N, k, 3): each prim's area lights as seen from its
        centre, added to ``light`` and ``glossy`` (module docs: "Per-prim lights").
        """
        to_prim = np.asarray(to_prim, dtype=np.float64).reshape(-1, 3, 3)
        n = to_prim.shape[0]
        light = np.asarray(light, dtype=np.float64)
        if local is not None and local_glossy is None:
            local_glossy = local
        extra = [b""] * n if local is None else \
            [local[i].tobytes() + (b"" if local_glossy is local else local_glossy[i].tobytes()) for i in range(n)]
        if light_version == self._light_version and self._frames is not None \
                and np.array_equal(to_prim, self._frames) and extra == self._extra:
            return                              # the usual frame: nothing turned (one vectorized compare)
        self._frames, self._extra = to_prim.copy(), extra
        keys = [rotation_key(r) + e for r, e in zip(to_prim, extra)]
        full = light_version != self._light_version or n != len(self.keys) or self.buffer is None
        changed = list(range(n)) if full else [i for i in range(n) if keys[i] != self.keys[i]]
        if not changed:
            return
        self._light_version = light_version
        self._light = light
        gl_light = light if glossy is None else np.asarray(glossy, dtype=np.float64)
        self._world = {keys[i]: (to_prim[i], gl_light if local is None else gl_light + local_glossy[i])
                       for i in range(n)}
        scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
        if full:
            self._release_buffers()
            self.buffer = self.ctx.buffer(reserve=max(n, 1) * self.stride)
        distinct = {}
        for i in changed:
            distinct.setdefault(keys[i], i)
        order = list(distinct)
        firsts = [distinct[k] for k in order]
        frames = to_prim[firsts]
        rotated = lights_in_frames(light, frames)
        self.stats.rotations += sum(k[:len(_IDENTITY_KEY)] != _IDENTITY_KEY for k in order)
        rotated_glossy = rotated if glossy is None else lights_in_frames(gl_light, frames)
        if local is not None:
            rotated = rotated + np.stack([lights_in_frames(local[i], r[None])[0] for i, r in zip(firsts, frames)])
            rotated_glossy = rotated if local_glossy is local and glossy is None else rotated_glossy + np.stack(
                [lights_in_frames(local_glossy[i], r[None])[0] for i, r in zip(firsts, frames)])
        slot_of = {k: j for j, k in enumerate(order)}
        pick = [slot_of[keys[i]] for i in changed]
        data = light_blocks_bytes(rotated[pick], scale, to_prim[changed], self.stride,
                                  glossy=None if rotated_glossy is rotated else rotated_glossy[pick])
        if full:
            self.buffer.write(data)
        else:
            for j, i in enumerate(changed):
                self.buffer.write(data[j * self.stride:(j + 1) * self.stride], offset=i * self.stride)
        self.stats.block_writes += len(changed)
        self.keys = keys
        if self.tpfl:
            self._update_tpfl(full, order, rotated_glossy, keys)

    def _update_tpfl(self, full: bool, order: list[bytes], rotated: np.ndarray, keys: list[bytes]) -> None:
        used = set(keys)
        if not full and (len(self._tpfl_slots) > 2 * len(used) + 16):
            full = True                         # too many rotations no prim has any more: rebuild
        if full:
            self._tpfl_slots = {}
            if self.tpfl_buffer is not None:
                self.tpfl_buffer.release()
                self.tpfl_buffer = None
        new = [(k, j) for j, k in enumerate(order) if k not in self._tpfl_slots]
        if not full and new and self.tpfl_buffer is not None \
                and (len(self._tpfl_slots) + len(new)) * self.tpfl_stride > self.tpfl_buffer.size:
            # The buffer is full: start again with every rotation in use (computed again).
            self._tpfl_slots = {}
            self.tpfl_buffer.release()
            self.tpfl_buffer = None
            return self._rebuild_tpfl(keys)
        if self.tpfl_buffer is None:
            return self._rebuild_tpfl(keys, order, rotated)
        if new:
            data = tpfl_blocks_bytes(rotated[[j for _, j in new]], self.tpfl_stride)
            first = len(self._tpfl_slots)
            self.tpfl_buffer.write(data, offset=first * self.tpfl_stride)
            for s, (k, _) in enumerate(new):
                self._tpfl_slots[k] = first + s
            self.stats.tpfl_matrices += len(new)
        self.tpfl_slot = [self._tpfl_slots[k] for k in keys]

    def _rebuild_tpfl(self, keys: list[bytes], order: list[bytes] | None = None,
                      rotated: np.ndarray | None = None) -> None:
        """Every distinct key of ``keys`` its TPFL block; room for a quarter more (and 16)."""
        distinct = list(dict.fromkeys(keys))
        have = {} if order is None else {k: j for j, k in enumerate(order)}
        if any(k not in have for k in distinct):
            # Each key's glossy light in the world and its frame, as update() recorded them.
            rotated = np.stack([lights_in_frames(self._world[k][1], self._world[k][0][None])[0] for k in distinct]) \
                if distinct else np.zeros((0, self.bands ** 2, 3))
            have = {k: j for j, k in enumerate(distinct)}
        lights = rotated[[have[k] for k in distinct]] if distinct else np.zeros((0, self.bands ** 2, 3))
        self.tpfl_buffer = self.ctx.buffer(reserve=(len(distinct) + len(distinct) // 4 + 16) * self.tpfl_stride)
        if distinct:
            self.tpfl_buffer.write(tpfl_blocks_bytes(lights, self.tpfl_stride))
        self._tpfl_slots = {k: j for j, k in enumerate(distinct)}
        self.stats.tpfl_matrices += len(distinct)
        self.tpfl_slot = [self._tpfl_slots[k] for k in keys]

    # ------------------------------------------------------------ binding

    def bind(self, prim: int) -> None:
        """Bind prim ``prim``'s light block (and its TPFL matrices) for the next draw."""
        self.buffer.bind_to_uniform_block(BINDING_LIGHT_BLOCK, offset=prim * self.stride, size=self.size)
        if self.tpfl:
            self.tpfl_buffer.bind_to_uniform_block(BINDING_METHOD_BLOCK, offset=self.tpfl_slot[prim] * self.tpfl_stride,
                                                   size=self.tpfl_size)

    @property
    def nbytes(self) -> int:
        """GPU bytes of the table (light blocks and TPFL matrices)."""
        return sum(b.size for b in (self.buffer, self.tpfl_buffer) if b is not None)

    def _release_buffers(self) -> None:
        if self.buffer is not None:
            self.buffer.release()
            self.buffer = None

    def release(self) -> None:
        self._release_buffers()
        if self.tpfl_buffer is not None:
            self.tpfl_buffer.release()
            self.tpfl_buffer = None
