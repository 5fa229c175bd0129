"""The render delegate: GPU resources for the render prims, synced only where dirty.

Resources
---------
- Per mesh (:class:`MeshResource`): one vertex per *corner* (faceVarying
  data stays exact): float32 buffers ``a_position``, ``a_normal`` (world),
  ``a_transfer_uv`` and ``a_st``; an int32 index buffer of the triangles,
  sorted by material so each material is one draw range; the transfer
  texture; for ``shading="vertex"`` a storage buffer with the transfer of
  every corner (``ceil(k/4)`` vec4, zero-padded), fetched on the CPU at the corner's transfer UV with GL's
  bilinear rule (:func:`prtusd.shmath.texlookup.sample_st`) or, when
  unbaked, the unshadowed transfer of its normal.
- Transfer textures (:class:`TransferTexture`): a ``sampler2DArray`` of
  ``ceil(k/4)`` RGBA layers (coefficient ``i`` in layer ``i // 4``, channel
  ``i % 4``; zero-padded), RGBA32F (``texture_precision="float"``) or
  RGBA16F (``"half"``), rows uploaded bottom-up, filtered bilinearly with
  *no mipmaps* (a minified fetch never averages in the empty texels beyond
  a chart's gutter) and clamped at the edges. Shared between meshes that
  name the same file.
- Inter-reflection textures T1 (``bounces=1`` only; ``prt:interreflection:file``,
  per unit light scale): the same kind of texture array, in the packed layout
  of ``glsl/interreflection.glsl``
  (:func:`prtusd.render.packing.pack_interreflection`: one layer holding
  T1_00 for ``method="diffuse"``, ``3·⌈k/4⌉`` channel-major layers for
  TP/TPFL), same precision and filtering as T0; for ``shading="vertex"`` a
  storage buffer of every corner's packed T1 (bilinear on the CPU, as T0).
  A mesh without T1 gets T1 = 0 (``u_has_interreflection`` 0): no indirect
  light. With ``bounces=0`` T1 is never read.
- The light: a uniform block ``LightSH`` (RGB SH of the dome, scale applied,
  per coefficient and packed per channel, then the scale itself, then the
  world → prim rotation: :func:`prtusd.render.gpu.light_block_bytes`),
  re-projected only when the dome changes, and the dome's latlong image as a
  texture for the background. Every drawn prim reads its own copy, the light
  rotated into the prim's frame (:mod:`prtusd.render.primlight`: one block
  per prim, its range bound per draw; identity for world-frame records),
  rewritten when the dome or the prim's rotation changes (area lights and ``glossy_sh``: docs/lights.md).
- Glossy methods, at binding point 1 (:mod:`prtusd.render.glossy`): TP's
  tripling storage buffer (the unique sparse entries, or the dense k³
  tensor with ``tp_variant="dense"``), written once per delegate (one band
  count); TPFL's ``TpflMatrix`` uniform block, rewritten with
  ``tpfl_matrix(L)`` whenever the light is re-projected, and one per distinct
  prim rotation in the per-prim table (bound per draw). ``lobe="ggx"``: the
  GGX lobe table texture (:func:`prtusd.render.glossy.lobe_table_texture`),
  once per delegate, bound with each material. Per material: the Phong
  lobe's zonal factors (``lobe_window`` applied), F0 and the effective
  metallic, from :mod:`prtusd.shmath.brdf`.
- Texture-space TPFL (``method="tpfl-texture"``, fragment shading):
  :class:`prtusd.render.texspace.TextureSpace` holds the u textures, brought
  to the light at the end of every sync (not while ``defer_texture_space``);
  :meth:`RenderDelegate.shade_program` gives a mesh whose u is ready the
  program that reads it, every other mesh per-fragment TPFL's.
- Albedo textures (``UsdUVTexture`` on ``diffuseColor``): RGBA32F, sRGB
  decoded on upload when ``sourceColorSpace`` says so (``auto``: 8-bit
  files), mipmapped (they are ordinary textures), wrap from the shader's
  ``wrapS``/``wrapT`` (``useMetadata`` and ``mirror`` as ``repeat``,
  ``black`` as ``clamp``).
- Programs, per ``(method, shading, bands, bounces)``: the shading program
  and its depth pre-pass twin (the same vertex shader text), and the
  resolve program per sample count (:mod:`prtusd.render.passes` draws with
  them); compiled once per GL context and owned by it
  (:meth:`prtusd.render.context.GLContext.program`).

Sync
----
:meth:`RenderDelegate.sync` takes the scene index's :class:`DirtySet` and
rebuilds only what it names; :attr:`RenderDelegate.stats` counts uploads so
tests can check that a light change uploads no geometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import moderngl
import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.render.glossy import (
    LOBE_WINDOWS,
    TP_VARIANTS,
    GlossyMaterial,
    bind_lobe_table,
    dense_tripling_bytes,
    glossy_material,
    lobe_table_texture,
    set_material_uniforms,
    tpfl_block_bytes,
    tpfl_block_size,
    tripling_buffer_bytes,
)
from prtusd.render.gpu import (
    BINDING_CORNER_INTERREFLECTION,
    BINDING_CORNER_TRANSFER,
    BINDING_LIGHT_BLOCK,
    BINDING_METHOD_BLOCK,
    UNIT_ALBEDO,
    UNIT_DEBUG,
    UNIT_INTERREFLECTION,
    UNIT_TRANSFER,
    light_block_bytes,
    light_block_size,
    pack_vec4,
    set_uniform,
)
from prtusd.render.meshres import MeshResource, mesh_buffers
from prtusd.render.methods import (
    BOUNCES,
    LOBES,
    SHADINGS,
    TEXTURE_PRECISIONS,
    by_name,
)
from prtusd.render.packing import (
    corner_colors,
    corner_st,
    fit_coefficients,
    gl_rows,
    interreflection_layers,
    lights_key,
    pack_interreflection,
)
from prtusd.render.primlight import PrimLightTable, glossy_light, local_lights
from prtusd.render.sceneindex import DirtySet, RenderMesh, RenderScene
from prtusd.render.texspace import TextureSpace
from prtusd.render.uploads import (INPUT_NAMES, TransferTexture, albedo_texture, bind_inputs, bind_sides,
                                   emission_layers, upload_layers)
from prtusd.shmath.lighting import light_coefficients
from prtusd.shmath.texlookup import sample_st
from prtusd.shmath.zonal import cosine_zonal_factors, unshadowed_transfer
from prtusd.store.textures import read_sh_texture
from prtusd.usd import assets
from prtusd.usd.lights import LightSet
from prtusd.usd.material import Material, load_albedo_texture


@dataclass
class MaterialResource:
    material: Material
    texture: object | None = None
    channel: int = 0
    glossy: GlossyMaterial | None = None
    inputs: dict = field(default_factory=dict)   # input name → its texture (INPUT_NAMES order)


@dataclass
class DelegateStats:
    """Upload counters (tests check that only dirty prims re-sync)."""

    mesh_uploads: int = 0
    texture_uploads: int = 0
    light_projections: int = 0
    material_uploads: int = 0
    tpfl_updates: int = 0


class RenderDelegate:
    """GPU resources of one scene in one GL context.

    Parameters
    ----------
    gl : GLContext
    method : {"diffuse", "tp", "tpfl", "tpfl-texture"}
    shading : {"fragment", "vertex"}
    bands : int
        SH bands of the shaders (``SH_BANDS``).
    texture_precision : {"float", "half"}
    report : Reporter, optional
    tp_variant : {"sparse", "dense"}
        TP's inner loop (``TP_DENSE``); dense is the benchmark's baseline.
    lobe_window : {"none", "hann", "lanczos"}
        Window on the Phong lobe's zonal coefficients.
    lobe : {"ggx", "phong"}
        The glossy lobe (``LOBE_GGX``; :mod:`prtusd.render.glossy`): GGX reads the lobe table.
    bounces : {0, 1}
        1 reads every mesh's inter-reflection texture T1 (``BOUNCES``).
    light_window : {"none", "hann", "lanczos"}
        Window on the suns' SH caps (:func:`prtusd.shmath.lighting.light_coefficients`).
    """

    def __init__(self, gl, method: str, shading: str, bands: int, texture_precision: str = "float",
                 report: Reporter | None = None, tp_variant: str = "sparse", lobe_window: str = "none",
                 bounces: int = 0, light_window: str = "none", lobe: str = "ggx") -> None:
        self.shading_method = by_name(method)
        if shading not in SHADINGS:
            raise PrtError(f"unknown shading {shading!r}; choose {', '.join(SHADINGS)}")
        if texture_precision not in TEXTURE_PRECISIONS:
            raise PrtError(f"unknown texture precision {texture_precision!r}; choose float or half")
        if tp_variant not in TP_VARIANTS:
            raise PrtError(f"unknown TP variant {tp_variant!r}; choose {', '.join(TP_VARIANTS)}")
        for name, win in (("lobe", lobe_window), ("light", light_window)):
            if win not in LOBE_WINDOWS:
                raise PrtError(f"unknown {name} window {win!r}; choose {', '.join(LOBE_WINDOWS)}")
        if lobe not in LOBES:
            raise PrtError(f"unknown glossy lobe {lobe!r}; choose {', '.join(LOBES)}")
        if bounces not in BOUNCES:
            raise PrtError(f"--bounces must be 0 or 1, got {bounces}")
        self.gl = gl
        self.ctx = gl.ctx
        self.method = method
        self.shading = shading
        self.bands = int(bands)
        self.k = self.bands * self.bands
        self.texture_precision = texture_precision
        self.tp_variant = tp_variant
        self.lobe_window = lobe_window
        self.lobe = lobe
        self.light_window = light_window
        self.bounces = int(bounces)
        self.report = ensure(report)
        self.meshes: list[MeshResource] = []
        self.materials: list[MaterialResource] = []
        self.stats = DelegateStats()
        self._transfer_cache: dict[tuple, TransferTexture] = {}
        self._albedo_cache: dict[tuple, object] = {}
        self._programs: dict[tuple, tuple] = {}
        self._vaos: dict[tuple, object] = {}
        self._light_key: str | None = None
        self.light_sh = np.zeros((self.k, 3))
        self.glossy_sh, self._local, self._local_key = None, (None, None), None   # primlight: glossy_light, local_lights
        self.light_scale = np.ones(3)
        self.vec4s = (self.k + 3) // 4
        self.t1_layers = interreflection_layers(self.k, method)
        self.light_block = self.ctx.buffer(reserve=light_block_size(self.bands))
        self.env_texture = None
        self.env_scale = np.ones(3, dtype=np.float32)
        self.world_to_light = np.eye(3)
        self.dummy_array = self.ctx.texture_array((1, 1, 1), 4, np.zeros(4, np.float32).tobytes(), dtype="f4")
        self.dummy_2d = self.ctx.texture((1, 1), 4, np.ones(4, np.float32).tobytes(), dtype="f4")
        # Bound for meshes without T1 (never read: u_has_interreflection is 0 there).
        self.dummy_storage = self.ctx.buffer(np.zeros(4 * self.t1_layers, np.float32).tobytes())
        self.cosine_zonal = cosine_zonal_factors(self.bands)
        self.method_buffer = None      # binding point 1: TP's tripling list or TPFL's matrices
        if self.shading_method.block == "tripling":
            data = dense_tripling_bytes(self.bands) if tp_variant == "dense" else tripling_buffer_bytes(self.bands)
            self.method_buffer = self.ctx.buffer(data)
        elif self.shading_method.block == "tpfl":
            self.method_buffer = self.ctx.buffer(reserve=tpfl_block_size(self.bands))
        # The light in every drawn prim's frame (and TPFL's matrices per distinct rotation), bound per draw.
        # GGX: the lobe table at this band count (render/glossy.py), bound with each material.
        self.lobe_table = (lobe_table_texture(self.ctx, self.bands)
                           if self.shading_method.glossy and lobe == "ggx" else None)
        self.prim_lights = PrimLightTable(self.ctx, self.bands, tpfl=self.shading_method.block == "tpfl")
        self._light_version = 0
        self.sun_shadows = 0    # SUN_SHADOWS: suns the shade program takes by shadow map (render/shadow.py)
        self.debug_view, self.debug_values = 0, {}    # glsl/debug.frag's view, value per prim id (debugviews)
        self.debug_maps, self.debug_empty = {}, None   # a map view's texture per prim id, and the one for none
        # tpfl-texture: the u textures (render/texspace.py; per vertex it is TPFL); defer: keep per-fragment
        self.texture_space = TextureSpace(gl, self.bands, TEXTURE_PRECISIONS[texture_precision], self.bounces,
                                          lobe) \
            if method == "tpfl-texture" and shading == "fragment" else None
        self.defer_texture_space = False

    # ------------------------------------------------------------ programs

    @property
    def defines(self) -> dict:
        return {"SH_BANDS": self.bands, "METHOD": self.shading_method.define,
                "SHADING_VERTEX": int(self.shading == "vertex"),
                "TP_DENSE": int(self.shading_method.block == "tripling" and self.tp_variant == "dense"),
                "BOUNCES": self.bounces, "LOBE_GGX": int(self.lobe == "ggx"), **({"SUN_SHADOWS": self.sun_shadows} if self.sun_shadows else {})}

    def programs(self, aux: bool = True):
        """(shading program, depth pre-pass program) of this delegate's variant.

        ``aux``: the shading program also writes normal and prim id.
        """
        key = (self.method, self.shading, self.bands, self.tp_variant, self.bounces, aux, self.sun_shadows,
               self.debug_view, self.lobe)
        if key not in self._programs:
            defines = dict(self.defines, WRITE_AUX=int(aux))
            if self.debug_view:                      # a debug view of the bake (prtusd/render/debugviews.py)
                defines.update(SHADING_VERTEX=0, BOUNCES=0, SUN_SHADOWS=0, DEBUG_VIEW=self.debug_view)
            shade = self.gl.program("mesh.vert", "debug.frag" if self.debug_view else "shade.frag", defines)
            depth = self.gl.program("mesh.vert", "depth.frag", defines)
            for prog in (shade, depth):
                if "LightSH" in prog:
                    prog["LightSH"].binding = BINDING_LIGHT_BLOCK
                if "TpflMatrix" in prog:
                    prog["TpflMatrix"].binding = BINDING_METHOD_BLOCK
            self._programs[key] = (shade, depth)
        return self._programs[key]

    def shade_program(self, index: int, aux: bool = True):
        """The shading program of mesh ``index``: texture-space TPFL's where its u is ready (render/texspace.py)."""
        u = self.texture_space.ready(index) if self.texture_space is not None and not self.debug_view else None
        return self.programs(aux)[0] if u is None else self.texture_space.program(dict(self.defines, WRITE_AUX=int(aux)), u)

    def resolve_program(self, samples: int):
        """The resolve program of normal, depth and prim id at ``samples`` samples (glsl/resolve.frag)."""
        key = ("resolve", samples)
        if key not in self._programs:
            self._programs[key] = (self.gl.program("fullscreen.vert", "resolve.frag",
                                                   {"SH_BANDS": self.bands, "MSAA_SAMPLES": samples}),)
        return self._programs[key][0]

    # ---------------------------------------------------------------- sync

    def sync(self, scene: RenderScene, dirty: DirtySet) -> None:
        """Update the GPU resources named by ``dirty``."""
        if dirty.materials or not self.materials:
            self._sync_materials(scene.materials)
        if dirty.light or self.env_texture is None:
            self._sync_light(scene)
        if dirty.all_meshes:
            for res in self.meshes:
                res.release()
            self.meshes = [self._build_mesh(rm, scene) for rm in scene.meshes]
        else:
            for i in sorted(dirty.meshes):
                self.meshes[i].release()
                self.meshes[i] = self._build_mesh(scene.meshes[i], scene)
        frames = np.array([rm.to_prim for rm in scene.meshes]).reshape(-1, 3, 3)
        self._local, self._local_key = local_lights(scene, self.bands, self._light_key, self._local, self._local_key)
        self.prim_lights.update(self.light_sh, self.light_scale, frames, self._light_version,
                                glossy=self.glossy_sh, local=self._local[0], local_glossy=self._local[1])
        if self.texture_space is not None:
            self.texture_space.update(self.meshes, self.materials, self.prim_lights, self._light_version,
                                      self.defer_texture_space, self.stats.mesh_uploads + self.stats.material_uploads)
        self.gl.check("scene sync")

    def _sync_light(self, scene: RenderScene) -> None:
        dome = scene.dome                   # the background; the SH light is every light of the set
        lights = getattr(scene, "lights", None) or LightSet.of(dome)
        key = lights_key(lights, self.bands, self.light_window)
        if key != self._light_key:
            self.stats.light_projections += 1
            self.set_light_coefficients(light_coefficients(lights, self.bands, window=self.light_window, area=False),
                                        lights.scale)
            self.glossy_sh = glossy_light(lights, self.bands, self.light_window)
            self._light_key = key
        if self.env_texture is not None:
            self.env_texture.release()
        if dome.image is None:
            self.env_texture = self.ctx.texture((1, 1), 4, np.ones(4, np.float32).tobytes(), dtype="f4")
        else:
            img = np.asarray(dome.image, dtype=np.float32)
            if img.ndim == 2:
                img = img[..., None]
            rgba = np.ones(img.shape[:2] + (4,), dtype=np.float32)
            rgba[..., :3] = img[..., :3] if img.shape[2] >= 3 else img[..., :1]
            self.env_texture = self.ctx.texture((img.shape[1], img.shape[0]), 4, gl_rows(rgba).tobytes(), dtype="f4")
        self.env_texture.repeat_x = True
        self.env_texture.repeat_y = False

        self.env_texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.env_scale = np.broadcast_to(np.asarray(dome.scale, dtype=np.float32), (3,)).copy()
        self.world_to_light = np.linalg.inv(np.asarray(dome.to_world, dtype=np.float64))

    def set_light_coefficients(self, light: np.ndarray, scale=None) -> None:
        """Upload (k, 3) light SH: the ``LightSH`` block, and for TPFL ``M_c = tpfl_matrix(L)``.

        ``scale`` is the dome's RGB ``intensity·2^exposure·color`` (already in
        ``light``), what T1 is multiplied by; default 1.
        """
        light = np.asarray(light, dtype=np.float64)
        if light.shape != (self.k, 3):
            raise PrtError(f"light coefficients must have shape ({self.k}, 3), got {light.shape}")
        self.light_sh = light
        self.glossy_sh = None
        self.light_scale = np.broadcast_to(np.asarray(1.0 if scale is None else scale, np.float64), (3,)).copy()
        self.light_block.write(light_block_bytes(light, self.light_scale))
        self._light_version += 1            # the per-prim blocks follow at the next sync
        if self.shading_method.block == "tpfl":
            self.method_buffer.write(tpfl_block_bytes(light))
            self.stats.tpfl_updates += 1

    def _sync_materials(self, materials: list[Material]) -> None:
        self.materials = []
        for mat in materials:
            res = MaterialResource(mat, glossy=glossy_material(mat, self.bands, self.lobe_window))
            tex = mat.diffuse_texture
            if tex is not None:
                res.texture = self._albedo_texture(tex, mat)
                res.channel = {"rgb": 0, "r": 1, "g": 2, "b": 3, "a": 4}.get(tex.output, 0)
            for name, itex in mat.textures.items():
                if name in INPUT_NAMES:
                    texture = self._albedo_texture(itex, mat, name)
                    if texture is not None:
                        res.inputs[name] = texture
            self.materials.append(res)
            self.stats.material_uploads += 1

    def _albedo_texture(self, tex, mat: Material, name: str = "diffuseColor"):
        key = (tex.file, tex.source_color_space, tex.wrap_s, tex.wrap_t)
        if key in self._albedo_cache:
            return self._albedo_cache[key]
        if not tex.file or not assets.exists(tex.file):
            self.report.warn(f"material {mat.path}: {name} texture {tex.file or '(none)'} does not exist; "
                             "using its fallback colour.")
            self._albedo_cache[key] = None
            return None
        # One reader (channels, sourceColorSpace) for the renderer, T1 and the reference.
        rgba = load_albedo_texture(tex)
        if rgba is None:
            self.report.warn(f"material {mat.path}: cannot read {name} texture {tex.file}; "
                             "using its fallback colour.")
            self._albedo_cache[key] = None
            return None
        texture = albedo_texture(self.ctx, rgba, tex)
        self._albedo_cache[key] = texture
        self.stats.texture_uploads += 1
        return texture

    def _transfer_texture(self, record, path: str | None = None) -> TransferTexture:
        path = record.file if path is None else path
        sig = assets.signature(path)        # through Ar: a texture inside a .usdz too
        if sig is None:
            raise PrtError(f"transfer texture {path} does not exist (re-run prtusd bake)")
        keep = self.shading == "vertex"
        key = (path, sig[2], sig[1], self.k, self.texture_precision)
        cached = self._transfer_cache.get(key)
        if cached is not None and (cached.data is not None or not keep):
            return cached
        if cached is not None:  # cached without the CPU copy vertex shading needs: reload
            cached.texture.release()
        tex = read_sh_texture(path, expect_kind="transfer")
        data = fit_coefficients(np.asarray(tex.data, dtype=np.float32), self.k)
        padded = np.zeros(data.shape[:2] + (4 * ((self.k + 3) // 4),), dtype=np.float32)
        padded[..., :self.k] = data
        result = self._upload_layers(padded, tex.bands, keep=False)
        if keep:
            result.data = data          # vertex shading samples the k coefficients
        self._transfer_cache[key] = result
        self.stats.texture_uploads += 1
        return result

    def _interreflection_texture(self, record) -> TransferTexture:
        """T1 of ``record`` packed for this delegate's method (glsl/interreflection.glsl)."""
        path = record.interreflection_file
        sig = assets.signature(path)
        if sig is None:
            raise PrtError(f"inter-reflection texture {path} does not exist (re-run prtusd bake --bounces 1, "
                           "or render with --bounces 0)")
        keep = self.shading == "vertex"
        key = ("interreflection", path, sig[2], sig[1], self.k, not self.shading_method.glossy,
               self.texture_precision)
        cached = self._transfer_cache.get(key)
        if cached is not None and (cached.data is not None or not keep):
            return cached
        if cached is not None:
            cached.texture.release()
        tex = read_sh_texture(path, expect_kind="interreflection")
        data = pack_interreflection(tex.data, self.k, self.method)            # (H, W, 4·layers)
        result = self._upload_layers(data, tex.bands, keep)
        self._transfer_cache[key] = result
        self.stats.texture_uploads += 1
        return result

    def _upload_layers(self, data: np.ndarray, bands: int, keep: bool) -> TransferTexture:
        """(H, W, 4·layers) image rows → a texture array in this render's precision (:mod:`.uploads`)."""
        return upload_layers(self.ctx, data, bands, keep, TEXTURE_PRECISIONS[self.texture_precision])

    def _build_mesh(self, rm: RenderMesh, scene: RenderScene) -> MeshResource:
        mesh = rm.mesh
        corners = mesh.face_vertex_indices.shape[0]
        pos = np.ascontiguousarray(mesh.corner_points, dtype=np.float32)
        nrm = np.ascontiguousarray(mesh.normals, dtype=np.float32)
        uv = rm.transfer_uv if rm.transfer_uv is not None else np.zeros((corners, 2), np.float32)
        st = corner_st(mesh, scene.materials, corners)
        buffers, index_buffer, draws = mesh_buffers(self.ctx, mesh, pos, nrm, uv, st,
                                                    corner_colors(mesh, scene.materials, corners))
        transfer = self._transfer_texture(rm.transfer) if rm.transfer is not None else None
        t1 = None
        if self.bounces and rm.transfer is not None and rm.transfer.interreflection_file:
            t1 = self._interreflection_texture(rm.transfer)
        res = MeshResource(rmesh=rm, buffers=buffers, index_buffer=index_buffer, draws=draws, transfer=transfer,
                           interreflection=t1)
        if transfer is not None and rm.transfer.back_file:
            res.transfer_back = self._transfer_texture(rm.transfer, rm.transfer.back_file)
        if self.bounces and rm.transfer is not None and rm.transfer.emission_file:
            res.emission_bounce = self._upload_layers(emission_layers(rm.transfer.emission_file), 1, keep=False)
        if self.shading == "vertex":
            if transfer is not None:
                per_corner = sample_st(transfer.data, uv)
            else:   # in the prim's frame, as the light of its block (Rᵀ n)
                identity = np.array_equal(rm.to_prim, np.eye(3))
                per_corner = unshadowed_transfer(mesh.normals if identity else mesh.normals @ rm.to_prim.T,
                                                 self.bands)
            res.corner_transfer = self.ctx.buffer(pack_vec4(per_corner).tobytes())
            if t1 is not None:
                res.corner_interreflection = self.ctx.buffer(
                    np.ascontiguousarray(sample_st(t1.data, uv), np.float32).tobytes())
        self.stats.mesh_uploads += 1
        return res

    # ------------------------------------------------------------ binding

    def bind_light(self) -> None:
        """The light block, and the glossy method's buffer at binding point 1."""
        self.light_block.bind_to_uniform_block(BINDING_LIGHT_BLOCK)
        if self.shading_method.block == "tripling":
            self.method_buffer.bind_to_storage_buffer(BINDING_METHOD_BLOCK)
        elif self.shading_method.block == "tpfl":
            self.method_buffer.bind_to_uniform_block(BINDING_METHOD_BLOCK)

    def bind_mesh(self, prog, res: MeshResource) -> None:
        """Per-mesh uniforms, the transfer texture and the corner transfer buffer."""
        set_uniform(prog, "u_prim_id", int(res.rmesh.prim_id))
        set_uniform(prog, "u_debug_value", float(self.debug_values.get(res.rmesh.prim_id, 0.0)))
        if self.debug_empty is not None:
            self.debug_maps.get(res.rmesh.prim_id, self.debug_empty).use(location=UNIT_DEBUG)
        self.prim_lights.bind(res.rmesh.prim_id)
        set_uniform(prog, "u_double_sided", int(bool(res.rmesh.mesh.double_sided)))
        set_uniform(prog, "u_has_transfer", int(res.transfer is not None))
        set_uniform(prog, "u_cosine_zonal", self.cosine_zonal)
        (res.transfer.texture if res.transfer is not None else self.dummy_array).use(location=UNIT_TRANSFER)
        bind_sides(prog, res.transfer_back, res.emission_bounce, self.dummy_array, self.bounces)
        if self.texture_space is not None:
            self.texture_space.bind(res.rmesh.prim_id)
        if res.corner_transfer is not None:
            res.corner_transfer.bind_to_storage_buffer(BINDING_CORNER_TRANSFER)
        if self.bounces:
            set_uniform(prog, "u_has_interreflection", int(res.interreflection is not None))
            (res.interreflection.texture if res.interreflection is not None
             else self.dummy_array).use(location=UNIT_INTERREFLECTION)
            if self.shading == "vertex":
                (res.corner_interreflection if res.corner_interreflection is not None
                 else self.dummy_storage).bind_to_storage_buffer(BINDING_CORNER_INTERREFLECTION)

    def bind_material(self, prog, index: int) -> None:
        """Material uniforms and the albedo texture of material ``index``."""
        if 0 <= index < len(self.materials):
            mres = self.materials[index]
        else:
            fallback = Material(path=None)
            mres = MaterialResource(fallback, glossy=glossy_material(fallback, self.bands, self.lobe_window))
        mat = mres.material
        tex = mat.diffuse_texture
        has_tex = tex is not None and mres.texture is not None
        diffuse = np.asarray(mat.diffuse_color, dtype=np.float32)
        if tex is not None and mres.texture is None:
            diffuse = np.asarray(tex.fallback, dtype=np.float32)[:3]
        set_uniform(prog, "u_diffuse_color", diffuse)
        set_uniform(prog, "u_has_albedo_texture", int(has_tex))
        set_uniform(prog, "u_albedo_channel", int(mres.channel))
        set_uniform(prog, "u_albedo_scale", np.asarray(tex.scale if tex else np.ones(4), dtype=np.float32))
        set_uniform(prog, "u_albedo_bias", np.asarray(tex.bias if tex else np.zeros(4), dtype=np.float32))
        set_uniform(prog, "u_roughness", float(mat.roughness))
        set_uniform(prog, "u_metallic", float(mat.metallic))
        set_uniform(prog, "u_ior", float(mat.ior))
        set_uniform(prog, "u_use_specular_workflow", int(bool(mat.use_specular_workflow)))
        set_uniform(prog, "u_specular_color", np.asarray(mat.specular_color, dtype=np.float32))
        set_material_uniforms(prog, mres.glossy)
        if self.lobe_table is not None:
            bind_lobe_table(prog, *self.lobe_table)
        (mres.texture if has_tex else self.dummy_2d).use(location=UNIT_ALBEDO)
        bind_inputs(prog, mat, mres.inputs, self.dummy_2d, tex if has_tex else None)

    def fullscreen_vao(self, prog):
        """An attribute-less vertex array for a full-screen program (glsl/fullscreen.vert)."""
        key = ("fullscreen", prog.glo)
        if key not in self._vaos:
            self._vaos[key] = self.ctx.vertex_array(prog, [])
        return self._vaos[key]

    # ------------------------------------------------------------ teardown

    @property
    def texture_bytes(self) -> int:
        """GPU bytes of the transfer textures, T1 included (the paper's memory figure)."""
        return sum(t.nbytes for t in self._transfer_cache.values())

    def release(self) -> None:
        for res in self.meshes:
            res.release()
        self.meshes = []
        self.prim_lights.release()
        if self.texture_space is not None:
            self.texture_space.release()
        for t in self._transfer_cache.values():
            t.texture.release()
        for t in self._albedo_cache.values():
            if t is not None:
                t.release()
        for vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
        self._transfer_cache.clear()
        self._albedo_cache.clear()
        self._programs.clear()
        for obj in (self.light_block, self.method_buffer, self.env_texture, self.dummy_array, self.dummy_2d,
                    self.dummy_storage, self.lobe_table[0] if self.lobe_table is not None else None):
            if obj is not None:
                obj.release()
