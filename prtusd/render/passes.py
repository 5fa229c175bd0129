"""The passes of one frame: depth pre-pass, shading (depth test EQUAL), resolve, readback.

0. **Sun shadow maps** (only with sharp suns, :mod:`prtusd.render.shadow`):
   one orthographic depth pass per sharp DistantLight; the shading pass
   then reads them (``glsl/sun.glsl``).
1. **Depth pre-pass**: every mesh with the shading program's vertex shader
   text (``invariant gl_Position``) and an empty fragment shader, depth test
   LESS, depth writes on, into a depth-only framebuffer.
2. **Shading**: the same geometry, depth test EQUAL and depth writes off, so
   each sample is shaded by exactly the surface that won the pre-pass (no
   overdraw of the expensive PRT fragment shader). Writes radiance, and
   when an auxiliary AOV is wanted (``aux``) normal and prim id, to
   multisampled targets.
3. **Resolve**: the dome pass (glsl/dome.frag: one full-screen triangle at
   the far plane, depth test LEQUAL, so the dome lands in exactly the
   samples no geometry covered, alpha 0; geometry's alpha is 1), then the
   colour by a blit (GL's box filter: the mean of the samples' radiance and
   the coverage alpha; no depth read, and far cheaper than a resolve shader
   on llvmpipe: docs/performance.md), then, when ``aux``, a full-screen pass that
   resolves normal, depth and prim id (glsl/resolve.frag). With 4 samples
   the depth AOV is the *nearest sample's* depth (and primId that sample's
   prim), not the depth at the pixel centre; ``msaa=1`` samples the centre.
4. **Readback**: the AOV textures asked for into numpy, in image order
   (row 0 = top) as a row-reversed view of GL's rows (no copy).

Targets (:class:`Targets`): colour RGBA32F, normal RGBA16F, prim id R32I,
depth DEPTH24 with ``samples`` samples each (plain textures when
``samples == 1``: multisampling off), then single-sample RGBA32F colour,
RGBA32F normal, R32F depth and R32I prim id.

Timings (:class:`PassTimings`, only when asked: each adds a sync): GL
timer queries around each GPU pass (``GL_TIME_ELAPSED``), the
glFinish-bracketed wall clock where the driver gives no valid result, and
the wall clock of the readback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import moderngl
import numpy as np

from prtusd.core.errors import PrtError
from prtusd.render.cutouts import cut_depth_program, masked
from prtusd.render.delegate import RenderDelegate
from prtusd.render.gpu import (
    UNIT_ENV,
    UNIT_MS_DEPTH,
    UNIT_MS_NORMAL,
    UNIT_MS_PRIM,
    mat_bytes,
    set_uniform,
)
from prtusd.usd.camera import ViewSetup

AOVS = ("color", "depth", "normal", "primId")
"""The AOVs a frame reads back."""


@dataclass
class PassTimings:
    """Seconds spent in each pass of one frame."""

    depth: float = 0.0
    shading: float = 0.0
    shadow: float = 0.0         # the sharp suns' shadow-map passes (0 without)
    dome: float = 0.0           # the dome pass: the background's radiance, per uncovered pixel
    resolve: float = 0.0        # the colour blit and the auxiliary AOVs' resolve
    readback: float = 0.0

    @property
    def total(self) -> float:
        return self.shadow + self.depth + self.shading + self.dome + self.resolve + self.readback


class Targets:
    """Render targets for one image size and sample count."""

    def __init__(self, ctx, width: int, height: int, samples: int) -> None:
        self.ctx = ctx
        self.size = (int(width), int(height))
        self.samples = int(samples)
        ms = self.samples if self.samples > 1 else 0
        self.color_ms = ctx.texture(self.size, 4, samples=ms, dtype="f4")
        self.normal_ms = ctx.texture(self.size, 4, samples=ms, dtype="f2")
        self.prim_ms = ctx.texture(self.size, 1, samples=ms, dtype="i4")
        self.depth_ms = ctx.depth_texture(self.size, samples=ms)
        if ms == 0:
            for t in (self.color_ms, self.normal_ms, self.prim_ms):
                t.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.depth_ms.compare_func = ""
            self.depth_ms.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.fbo_depth = ctx.framebuffer(depth_attachment=self.depth_ms)
        self.fbo_shade = ctx.framebuffer(color_attachments=[self.color_ms, self.normal_ms, self.prim_ms],
                                         depth_attachment=self.depth_ms)
        self.color = ctx.texture(self.size, 4, dtype="f4")
        self.normal = ctx.texture(self.size, 4, dtype="f4")
        self.depth = ctx.texture(self.size, 1, dtype="f4")
        self.prim = ctx.texture(self.size, 1, dtype="i4")
        self.fbo_resolve = ctx.framebuffer(color_attachments=[self.normal, self.depth, self.prim])
        # Colour-only frames (WRITE_AUX 0) draw into these.
        self.fbo_shade_color = ctx.framebuffer(color_attachments=[self.color_ms], depth_attachment=self.depth_ms)
        self.fbo_resolve_color = ctx.framebuffer(color_attachments=[self.color])

    def release(self, gl) -> None:
        """Free the targets (``gl.park()`` first: one of them may be bound)."""
        gl.park()
        for obj in (self.fbo_depth, self.fbo_shade, self.fbo_resolve, self.fbo_shade_color, self.fbo_resolve_color, self.color_ms, self.normal_ms, self.prim_ms,
                    self.depth_ms, self.color, self.normal, self.depth, self.prim):
            obj.release()


class _Timer:
    """GL timer query around a block, glFinish-bracketed wall clock as the fallback.

    Disabled (``enabled=False``) it measures nothing and adds no sync. The
    wall clock is used when the query reports no valid result (llvmpipe
    answers 2^32 - 1 ns for a query whose pass compiled shaders lazily).
    """

    _INVALID = 0xFFFFFFFF

    def __init__(self, ctx, enabled: bool) -> None:
        self.ctx = ctx
        self.enabled = enabled
        self.query = ctx.query(time=True) if enabled else None
        self.wall = 0.0

    def __enter__(self):
        if self.enabled:
            self.ctx.finish()
            self.query.__enter__()
            self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        if self.enabled:
            self.query.__exit__(*exc)
            self.ctx.finish()
            self.wall = time.perf_counter() - self.t0

    @property
    def seconds(self) -> float:
        if not self.enabled:
            return 0.0
        elapsed = self.query.elapsed
        if elapsed <= 0 or elapsed >= self._INVALID:
            return self.wall
        return elapsed * 1e-9


def _set_camera(prog, view: ViewSetup) -> None:
    if "u_view_proj" in prog:
        prog["u_view_proj"].write(mat_bytes(view.view_proj))
    set_uniform(prog, "u_eye", np.asarray(view.eye, dtype=np.float32))
    set_uniform(prog, "u_view_forward", np.asarray(view.forward, dtype=np.float32))
    set_uniform(prog, "u_orthographic", int(view.orthographic))


def draw_frame(delegate: RenderDelegate, targets: Targets, view: ViewSetup, background: bool = True,
               timed: bool = False, aux: bool = True, sun=None, bounds=None) -> PassTimings:
    """Run the depth, shading and resolve passes into ``targets``.

    Parameters
    ----------
    delegate : RenderDelegate
        Synced resources.
    targets : Targets
    view : ViewSetup
    background : bool
        Show the dome behind the geometry (else black).
    timed : bool
        Measure each pass with GL timer queries (adds a sync per pass).
    aux : bool
        Also produce the normal, depth and prim id AOVs (else colour alone).
    sun : SunShadows, optional
        The sharp suns (:class:`prtusd.render.shadow.SunShadows`): their
        shadow maps are drawn over the world box ``bounds`` first.

    Returns
    -------
    PassTimings
        Zero readback time; :func:`read_aovs` measures that.
    """
    ctx = delegate.ctx
    _shade, depth_prog = delegate.programs(aux)
    fbo_shade = targets.fbo_shade if aux else targets.fbo_shade_color
    timings = PassTimings()
    ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
    ctx.enable(moderngl.DEPTH_TEST)
    if sun is not None and sun.suns:
        with _Timer(ctx, timed) as t_sun:
            sun.draw(delegate, bounds)
        timings.shadow = t_sun.seconds
    delegate.bind_light()

    # 1. depth pre-pass
    with _Timer(ctx, timed) as t_depth:
        targets.fbo_depth.use()
        targets.fbo_depth.depth_mask = True
        ctx.viewport = (0, 0) + targets.size
        targets.fbo_depth.clear(depth=1.0)
        ctx.depth_func = "<"
        _set_camera(depth_prog, view)
        deferred = []
        for res in delegate.meshes:
            # Same vertex shader as the shading pass, so the same buffers bound (the per-vertex
            # variant reads the corner transfer; the compiler may or may not drop that here).
            delegate.bind_mesh(depth_prog, res)
            vao = res.vao(ctx, depth_prog)
            for d in res.draws:
                if masked(delegate, d.material):     # cut or translucent: depth_cut.frag, after the rest
                    deferred.append((res, d))
                    continue
                vao.render(moderngl.TRIANGLES, vertices=d.count, first=d.first)
        if deferred:
            cut_prog = cut_depth_program(delegate, aux=aux)
            _set_camera(cut_prog, view)
            for res, d in deferred:
                delegate.bind_mesh(cut_prog, res)
                delegate.bind_material(cut_prog, d.material)
                res.vao(ctx, cut_prog).render(moderngl.TRIANGLES, vertices=d.count, first=d.first)
    # 2. shading, depth EQUAL
    with _Timer(ctx, timed) as t_shade:
        fbo_shade.use()
        fbo_shade.depth_mask = False
        ctx.depth_func = "=="
        primed = set()
        for i, res in enumerate(delegate.meshes):
            prog = delegate.shade_program(i, aux)      # texture-space TPFL's where the mesh has a u
            if prog.glo not in primed:
                primed.add(prog.glo)
                _set_camera(prog, view)
                if sun is not None:
                    sun.bind(prog)
            delegate.bind_mesh(prog, res)
            vao = res.vao(ctx, prog)
            for d in res.draws:
                delegate.bind_material(prog, d.material)
                vao.render(moderngl.TRIANGLES, vertices=d.count, first=d.first)
        fbo_shade.depth_mask = True
    # 3. the dome into the uncovered samples; the resolve: colour by a blit, the other AOVs by the resolve shader
    with _Timer(ctx, timed) as t_dome:
        targets.fbo_shade_color.use()
        targets.fbo_shade_color.depth_mask = False
        ctx.depth_func = "<="
        prog = delegate.gl.program("fullscreen.vert", "dome.frag", {"SH_BANDS": delegate.bands, "FULLSCREEN_FAR": 1})
        delegate.env_texture.use(location=UNIT_ENV)
        set_uniform(prog, "u_background", int(background))
        set_uniform(prog, "u_env_scale", delegate.env_scale)
        if "u_world_to_light" in prog:
            prog["u_world_to_light"].write(mat_bytes(delegate.world_to_light))
        if "u_inv_view_proj" in prog:
            prog["u_inv_view_proj"].write(mat_bytes(np.linalg.inv(view.view_proj)))
        delegate.fullscreen_vao(prog).render(moderngl.TRIANGLES, vertices=3)
        targets.fbo_shade_color.depth_mask = True
    with _Timer(ctx, timed) as t_resolve:
        ctx.copy_framebuffer(targets.fbo_resolve_color, targets.fbo_shade_color)   # GL's box-filter resolve
        if aux:
            ctx.disable(moderngl.DEPTH_TEST)
            prog = delegate.resolve_program(targets.samples)
            targets.fbo_resolve.use()
            targets.normal_ms.use(location=UNIT_MS_NORMAL)
            targets.prim_ms.use(location=UNIT_MS_PRIM)
            targets.depth_ms.use(location=UNIT_MS_DEPTH)
            if "u_inv_proj" in prog:
                prog["u_inv_proj"].write(mat_bytes(np.linalg.inv(view.proj)))
            delegate.fullscreen_vao(prog).render(moderngl.TRIANGLES, vertices=3)
            ctx.enable(moderngl.DEPTH_TEST)
    delegate.gl.check("drawing the frame")
    timings.depth, timings.shading, timings.resolve = t_depth.seconds, t_shade.seconds, t_resolve.seconds
    timings.dome = t_dome.seconds
    return timings


def _read(texture, dtype, shape) -> np.ndarray:
    """A texture's rows into a fresh writable array (GL's row order: bottom first; no zero-fill pass)."""
    data = np.empty(shape, dtype=dtype)
    texture.read_into(data)
    return data


def read_aovs(targets: Targets, aovs=AOVS) -> tuple[dict[str, np.ndarray], float]:
    """Read the resolved AOVs back (row 0 = top).

    Returns
    -------
    images : dict
        ``color`` (H, W, 4) float32 (RGB radiance, alpha coverage), ``depth``
        (H, W, 1) float32 eye depth (+inf: background), ``normal`` (H, W, 3)
        float32 world normal, ``primId`` (H, W, 1) int32 (−1: background).
    seconds : float
        Wall-clock time of the readback (glFinish included).
    """
    w, h = targets.size
    t0 = time.perf_counter()
    out = {}
    for name in aovs:
        if name == "color":
            a = _read(targets.color, np.float32, (h, w, 4))
        elif name == "normal":
            a = _read(targets.normal, np.float32, (h, w, 4))[..., :3]
        elif name == "depth":
            a = _read(targets.depth, np.float32, (h, w, 1))
        elif name == "primId":
            a = _read(targets.prim, np.int32, (h, w, 1))
        else:
            raise PrtError(f"unknown AOV {name!r}; choose {', '.join(AOVS)}")
        out[name] = a[::-1]          # image order by a view: no second pass over the frame's memory
    return out, time.perf_counter() - t0
