"""The sun's sharp path: a DistantLight's direct term by shadow map, the rest of the light by PRT.

A 1° sun is a delta-like light: band-limited to 5–8 SH bands its shadow is a
smudge tens of degrees wide (docs/lights.md, measured). On the sharp path the
renderer takes each such sun's **direct** term by a shadow map and removes the
sun from the SH light of the T0 term only:

- the T0 term's light is the set without the sharp suns (:func:`sky_lights`,
  what :class:`prtusd.render.delegate.RenderDelegate` projects and uploads);
  its ``scale`` stays the whole set's, so T1 (baked against the whole set,
  stored per unit of that scale) keeps the sun's bounce;
- per fragment (``glsl/sun.glsl``, compiled in when ``SUN_SHADOWS`` > 0) each
  sharp sun adds, with ``l`` its direction, ``E`` its illuminance at normal
  incidence (:meth:`prtusd.usd.lights.DistantLight.illuminance`) and ``V`` the
  shadow map's visibility, ``E·V·max(0, n·l)/π`` to the diffuse term and
  ``E·V·max(0, n·l)·max(0, ρ(l))`` to the glossy one (TP/TPFL), ρ the
  material's lobe as the SH shading sees it
  (``ρ(l) = Σ_l u_lobe_zonal[l]·(2l+1)/(4π)·P_l(r·l)``, r the reflection
  direction): ``prt_combine`` then weighs both as it weighs the PRT terms.
  Per-vertex shading adds the sun per fragment too.

Shadow map
----------
One depth pass per sharp sun before the frame's depth pre-pass
(:meth:`SunShadows.draw`, ``glsl/sun_depth.vert``): orthographic along the
light's travel, fitted to the scene's world box (:func:`light_frame`: the 8
corners in the light's frame, padded by 4 texels), ``DEPTH24``,
:data:`SHADOW_MAP_SIZE`² texels, no culling. Lookup (``glsl/sun.glsl``): PCF
whose kernel is the **pixel's footprint** on the surface (``dFdx``/``dFdy`` of
the world position mapped into the map, at least 2 texels per axis: MSAA
shades once per pixel, so a shadow edge inside a surface is antialiased here
or nowhere), **widened by the disk's penumbra** for ``angle`` > 0 (a 4×4
blocker search within ``d_receiver·tan α``, the widest a penumbra can be; the
penumbra ``w = 2 tan α (d_receiver − d_blocker)`` added to each axis L as
``√(L² + ¾w²)``, the variance of a disk's chord profile), sampled by 1–8 ×
1–8 stratified hardware-compared bilinear taps at most 2 texels apart, each at
its own receiver depth on the footprint's plane (receiver-plane depth); the
bias ``texel·(1.5·tanθ + 1)`` (θ = angle(n, l), tanθ capped at 10) covers
only the bilinear taps: visibility exactly 1 on an unoccluded plane.

Which path (``prtusd render --sun``, :data:`SUN_PATHS`)
-------------------------------------------------------
``prt``: every sun by PRT (its cap in SH); ``sharp``: every DistantLight by
shadow map (up to :data:`MAX_SHARP_SUNS`, the rest by PRT); ``auto`` (the
default): sharp for a DistantLight of ``angle`` ≤ :data:`AUTO_MAX_ANGLE_DEG`,
PRT above (chosen from the measured table in docs/lights.md). A stage without
a DistantLight compiles and renders exactly as before.
"""

from __future__ import annotations

import math

import moderngl
import numpy as np

from prtusd.core.errors import PrtError
from prtusd.render.gpu import UNIT_SUN_DEPTH, UNIT_SUN_SHADOW, mat_bytes, set_uniform
from prtusd.usd.lights import LightSet

SUN_PATHS = ("auto", "prt", "sharp")
"""``--sun``: every DistantLight by shadow map where ``auto`` says, always (``sharp``) or never (``prt``)."""
SHADOW_MAP_SIZE = 2048
"""Texels on a side of each sun's shadow map."""
MAX_SHARP_SUNS = 4
"""Suns taken by shadow map at most (texture units ``UNIT_SUN_SHADOW`` onward); further ones stay PRT."""
AUTO_MAX_ANGLE_DEG = 30.0
"""``auto`` takes a DistantLight of at most this ``angle`` sharp: on the benchmark stage the sharp path beats
PRT (5 bands) up to 30° and loses at 40° (docs/lights.md)."""
PAD_TEXELS = 4


def check_sun_path(path: str) -> str:
    if path not in SUN_PATHS:
        raise PrtError(f"unknown sun path {path!r}; choose {', '.join(SUN_PATHS)}")
    return path


def sun_path_of(light, path: str = "auto") -> str:
    """``"sharp"`` or ``"prt"``: the path ``--sun path`` takes ``light`` (a DistantLight) by."""
    check_sun_path(path)
    if path == "auto":
        return "sharp" if float(light.angle_deg) <= AUTO_MAX_ANGLE_DEG else "prt"
    return path


def sharp_suns(lights: LightSet | None, path: str) -> list:
    """The DistantLights of ``lights`` the renderer takes by shadow map (at most :data:`MAX_SHARP_SUNS`)."""
    if lights is None:
        return []
    return [s for s in lights.distant if sun_path_of(s, path) == "sharp"][:MAX_SHARP_SUNS]


def sun_paths(lights: LightSet | None, path: str) -> dict[str, str]:
    """``{DistantLight path: "sharp" | "prt"}`` of a render with ``--sun path`` (what ``render --json`` says)."""
    sharp = {id(s) for s in sharp_suns(lights, path)}
    return {str(s.path): ("sharp" if id(s) in sharp else "prt") for s in (lights.distant if lights else [])}


class SkyLights(LightSet):
    """A light set without its sharp suns whose ``scale`` stays the whole set's (what T1 is per unit of)."""

    def __init__(self, lights: list, scale: np.ndarray) -> None:
        super().__init__(lights)
        self._scale = np.asarray(scale, dtype=np.float64).copy()

    @property
    def scale(self) -> np.ndarray:
        return self._scale.copy()


def sky_lights(lights: LightSet | None, sharp: list) -> LightSet | None:
    """``lights`` without ``sharp`` (the T0 term's SH light); ``lights`` itself when ``sharp`` is empty."""
    if lights is None or not sharp:
        return lights
    ids = {id(s) for s in sharp}
    return SkyLights([light for light in lights.lights if id(light) not in ids], lights.scale)


def light_basis(direction) -> np.ndarray:
    """(3, 3) rows a, b, d: a right-handed frame whose +Z row ``d`` points to the source."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    hint = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(hint, d)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(d, a), d])


def light_frame(direction, bounds, size: int = SHADOW_MAP_SIZE) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The orthographic shadow frame of a sun over the world box ``bounds`` (2, 3).

    Returns ``(clip, lookup, texel, depth_range)``: ``clip`` (4, 4) world →
    clip of the depth pass; ``lookup`` (4, 4) world → (u, v, depth) in [0, 1]
    (the map's texture coordinate and stored depth); ``texel`` the world size
    of one texel; ``depth_range`` the world length depth 0..1 spans.
    """
    R = light_basis(direction)
    lo, hi = np.asarray(bounds, dtype=np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    q = corners @ R.T
    qlo, qhi = q.min(0), q.max(0)
    extent = max(float(np.max(qhi[:2] - qlo[:2])), 1e-6)
    pad = extent * PAD_TEXELS / (size - 2 * PAD_TEXELS)
    centre = 0.5 * (qlo[:2] + qhi[:2])
    half = 0.5 * extent + pad
    depth = max(float(qhi[2] - qlo[2]), 1e-6)
    near, far = float(qhi[2]) + 0.01 * depth, float(qlo[2]) - 0.01 * depth   # toward the source first
    span = near - far
    lookup = np.eye(4)
    lookup[0, :3] = R[0] / (2 * half)
    lookup[0, 3] = 0.5 - centre[0] / (2 * half)
    lookup[1, :3] = R[1] / (2 * half)
    lookup[1, 3] = 0.5 - centre[1] / (2 * half)
    lookup[2, :3] = -R[2] / span
    lookup[2, 3] = near / span
    to_clip = np.diag([2.0, 2.0, 2.0, 1.0])
    to_clip[:3, 3] = -1.0
    return to_clip @ lookup, lookup, 2 * half / size, span


class SunShadows:
    """The shadow maps of one renderer's sharp suns (module docs).

    Parameters
    ----------
    gl : GLContext
    path : {"auto", "prt", "sharp"}
    size : int
        Texels on a side of each map.
    """

    def __init__(self, gl, path: str = "auto", size: int = SHADOW_MAP_SIZE) -> None:
        self.gl = gl
        self.ctx = gl.ctx
        self.path = check_sun_path(path)
        self.size = int(size)
        self.suns: list = []
        self.paths: dict[str, str] = {}
        self.maps: list = []
        self.fbos: list = []
        self.frames: list = []
        self.sampler = None     # the maps without compare, for the blocker search

    def select(self, lights: LightSet | None) -> list:
        """Pick the sharp suns of ``lights`` (kept in :attr:`suns`; :attr:`paths` per DistantLight)."""
        self.suns = sharp_suns(lights, self.path)
        self.paths = sun_paths(lights, self.path)
        return self.suns

    def _ensure_maps(self) -> None:
        while len(self.maps) < len(self.suns):
            tex = self.ctx.depth_texture((self.size, self.size))
            tex.compare_func = "<="
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = False
            tex.repeat_y = False
            self.maps.append(tex)
            self.fbos.append(self.ctx.framebuffer(depth_attachment=tex))

    def draw(self, delegate, bounds) -> None:
        """One depth pass per sharp sun over every mesh of ``delegate`` (world box ``bounds``)."""
        if not self.suns:
            return
        self._ensure_maps()
        if self.sampler is None:
            self.sampler = self.ctx.sampler(repeat_x=False, repeat_y=False, filter=(moderngl.NEAREST, moderngl.NEAREST),
                                            compare_func="")
        prog = self.gl.program("sun_depth.vert", "depth.frag", {})
        self.frames = [light_frame(s.direction, bounds, self.size) for s in self.suns]
        ctx = self.ctx
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        for fbo, frame in zip(self.fbos, self.frames):
            fbo.use()
            fbo.depth_mask = True
            ctx.viewport = (0, 0, self.size, self.size)
            fbo.clear(depth=1.0)
            prog["u_light_clip"].write(mat_bytes(frame[0]))
            for res in delegate.meshes:
                vao = res.vao(ctx, prog)
                for d in res.draws:
                    delegate.bind_material(prog, d.material)   # cut fragments cast no shadow
                    vao.render(moderngl.TRIANGLES, vertices=d.count, first=d.first)

    def bind(self, prog) -> None:
        """The sharp suns' uniforms and maps for the shading program (``glsl/sun.glsl``)."""
        n = len(self.suns)
        if not n:
            return
        set_uniform(prog, "u_sun_direction", np.array([s.direction for s in self.suns], np.float32).ravel())
        set_uniform(prog, "u_sun_illuminance", np.array([s.illuminance() for s in self.suns], np.float32).ravel())
        if "u_sun_lookup" in prog:
            prog["u_sun_lookup"].write(b"".join(mat_bytes(f[1]) for f in self.frames))
        set_uniform(prog, "u_sun_texel", np.array([f[2] for f in self.frames], np.float32))
        set_uniform(prog, "u_sun_depth_range", np.array([f[3] for f in self.frames], np.float32))
        set_uniform(prog, "u_sun_tan", np.array([math.tan(s.half_angle) for s in self.suns], np.float32))
        # inputs:shadow:enable = false: the sun lights everything it faces, occluded or not
        set_uniform(prog, "u_sun_casts", np.array([float(s.inputs is None or s.inputs.shadow) for s in self.suns],
                                                  np.float32))
        for i, tex in enumerate(self.maps[:n]):
            tex.use(location=UNIT_SUN_SHADOW + i)
            tex.use(location=UNIT_SUN_DEPTH + i)
            self.sampler.use(location=UNIT_SUN_DEPTH + i)

    @property
    def nbytes(self) -> int:
        """GPU bytes of the maps (4 a texel: DEPTH24 is stored in 32 bits)."""
        return 4 * self.size * self.size * len(self.maps)

    def summary(self) -> dict:
        """What ``render --json`` says of the sun: the option, each DistantLight's path, the map size."""
        return {"option": self.path, "lights": dict(self.paths), "shadowMapSize": self.size if self.suns else None}

    def release(self) -> None:
        self.gl.park()
        for obj in self.fbos + self.maps + ([self.sampler] if self.sampler is not None else []):
            obj.release()
        self.fbos, self.maps, self.sampler = [], [], None
