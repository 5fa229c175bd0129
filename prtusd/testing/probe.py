"""The shading code of ``glsl/prt.glsl`` at arbitrary points: a test and measurement target.

:func:`shade_points` runs ``prt_shade`` and ``prt_combine`` — the code the
shading pass and the per-vertex variants run — for N shading points given
as arrays (transfer, normal, view vector, albedo), with the light block,
the glossy method's buffer and the material uniforms set exactly as the
render delegate sets them (:class:`prtusd.render.delegate.RenderDelegate`
owns them here too). One point per texel of an RGBA32F target, fetched
with ``texelFetch`` (no filtering): the outputs are the shader's float32
arithmetic on float32 inputs, to compare with
:func:`prtusd.shmath.brdf.shade_reference` (``lobe="phong"``) or
:func:`prtusd.shmath.ggx_table.shade_table` (``lobe="ggx"``) in float64. With ``interreflection``
(T1 per point, per unit light scale) the probe runs ``prt_shade_bounce``
instead, the ``BOUNCES 1`` shading, with ``light_scale`` in the light
block; :func:`prtusd.shmath.brdf.shade_indirect` is its float64
counterpart.
"""

from __future__ import annotations

import moderngl
import numpy as np

from prtusd.render.delegate import RenderDelegate
from prtusd.render.glossy import bind_lobe_table, glossy_material, set_material_uniforms
from prtusd.render.gpu import (
    BINDING_LIGHT_BLOCK,
    BINDING_METHOD_BLOCK,
    UNIT_INTERREFLECTION,
    pack_vec4,
    set_uniform,
)
from prtusd.render.packing import pack_interreflection

PROBE_WIDTH = 64
"""Points per row of the probe target."""


def shade_points(gl, light: np.ndarray, transfer: np.ndarray, normals: np.ndarray, views: np.ndarray,
                 material, *, method: str = "tp", albedo: np.ndarray | None = None, tp_variant: str = "sparse",
                 lobe_window: str = "none", interreflection: np.ndarray | None = None,
                 light_scale=None, lobe: str = "ggx") -> dict[str, np.ndarray]:
    """Shade N points with the GLSL of ``method``.

    Parameters
    ----------
    gl : GLContext
    light : (k, 3) array
        Light SH (RGB, scale applied); k = B² sets the bands.
    transfer : (N, k) array
    normals, views : (N, 3) array
        Unit normals and unit vectors toward the viewer (normalized again
        in the shader).
    material : prtusd.usd.material.Material
        Its constant inputs (a texture on diffuseColor is not read: pass
        ``albedo``).
    method : {"diffuse", "tp", "tpfl"}
    albedo : (N, 3) or (3,) array, optional
        Default the material's ``diffuse_color``.
    tp_variant, lobe_window, lobe
        As :class:`prtusd.render.engine.RenderSettings`.
    interreflection : (N, k, 3) array, optional
        T1 at the points, per unit light scale; given, the points are shaded
        with one bounce (``BOUNCES 1``).
    light_scale : (3,) array or float, optional
        The dome's ``intensity·2^exposure·color`` T1 is multiplied by
        (``light`` already includes it); default 1.

    Returns
    -------
    dict
        ``lo``, ``diffuse``, ``glossy`` and ``glossy_b``, each (N, 3) float32: Lo and the
        terms of ``prt_shade`` (see glsl/prt.glsl).
    """
    light = np.asarray(light, dtype=np.float64)
    k = light.shape[0]
    bands = int(round(np.sqrt(k)))
    transfer = np.atleast_2d(np.asarray(transfer, dtype=np.float32))
    n = transfer.shape[0]
    w = min(n, PROBE_WIDTH)
    h = -(-n // w)

    def grid(a: np.ndarray, channels: int) -> np.ndarray:
        out = np.zeros((h * w, channels), dtype=np.float32)
        out[:n, :a.shape[1]] = a
        out[n:, min(2, channels - 1)] = 1.0   # unit padding vectors keep normalize() finite
        return out.reshape(h, w, channels)

    a = np.broadcast_to(np.asarray(material.diffuse_color if albedo is None else albedo, np.float32), (n, 3))
    packed = pack_vec4(transfer)
    layers = packed.shape[1] // 4
    t_arr = np.stack([grid(packed[:, 4 * j:4 * j + 4], 4) for j in range(layers)])
    ctx = gl.ctx
    bounces = int(interreflection is not None)
    delegate = RenderDelegate(gl, method, "fragment", bands, tp_variant=tp_variant, lobe_window=lobe_window,
                              bounces=bounces, lobe=lobe)
    objs = []
    try:
        delegate.set_light_coefficients(light, light_scale)
        tex_t = ctx.texture_array((w, h, layers), 4, t_arr.tobytes(), dtype="f4")
        inputs = [tex_t] + [ctx.texture((w, h), 4, grid(np.asarray(x, np.float32), 4).tobytes(), dtype="f4")
                            for x in (normals, views, a)]
        units = [3, 4, 5, 6]
        if bounces:
            t1 = pack_interreflection(np.asarray(interreflection, np.float32).reshape(n, k, 3), k, method)
            t1_layers = t1.shape[1] // 4
            t1_arr = np.stack([grid(t1[:, 4 * j:4 * j + 4], 4) for j in range(t1_layers)])
            inputs.append(ctx.texture_array((w, h, t1_layers), 4, t1_arr.tobytes(), dtype="f4"))
            units.append(UNIT_INTERREFLECTION)
        targets = [ctx.texture((w, h), 4, dtype="f4") for _ in range(4)]
        fbo = ctx.framebuffer(color_attachments=targets)
        prog = gl.program("fullscreen.vert", "prt_probe.frag", delegate.defines)   # the context's
        vao = ctx.vertex_array(prog, [])
        objs = inputs + targets + [fbo, vao]
        for tex in inputs:
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        if "LightSH" in prog:
            prog["LightSH"].binding = BINDING_LIGHT_BLOCK
        if "TpflMatrix" in prog:
            prog["TpflMatrix"].binding = BINDING_METHOD_BLOCK
        for unit, tex in zip(units, inputs):
            tex.use(location=unit)
        set_uniform(prog, "u_diffuse_color", np.asarray(material.diffuse_color, np.float32))
        set_uniform(prog, "u_roughness", float(material.roughness))
        set_material_uniforms(prog, glossy_material(material, bands, lobe_window))
        if delegate.lobe_table is not None:
            bind_lobe_table(prog, *delegate.lobe_table)
        delegate.bind_light()
        fbo.use()
        ctx.viewport = (0, 0, w, h)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        vao.render(moderngl.TRIANGLES, vertices=3)
        out = {name: np.frombuffer(t.read(), dtype=np.float32).reshape(h * w, 4)[:n, :3].copy()
               for name, t in zip(("lo", "diffuse", "glossy", "glossy_b"), targets)}
        gl.check("the PRT probe")
        return out
    finally:
        gl.park()
        for obj in objs:
            obj.release()
        delegate.release()
