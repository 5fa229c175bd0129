"""The reference's estimators: shading points, MIS direct light and one bounce.

:class:`Integrator` holds one render's per-triangle scene tables, the
per-material table (:func:`prtusd.usd.mattable.material_table`), the Embree
tracer and the dome (:class:`prtusd.reference.environment.Environment`), and
counts its rays; :mod:`prtusd.reference.renderer` hands it camera hits.

- **Surfaces** (:meth:`Integrator.surface`): position and normal
  interpolated with Embree's barycentrics ``(u, v)`` of corners 1 and 2, in
  float64; the shading normal flipped on the back of ``doubleSided`` meshes
  only; albedo the ``diffuseColor`` or its texture at ``st``
  (:func:`prtusd.usd.material.sample_albedo`); the BRDF a
  :class:`prtusd.shmath.ggx_sampling.PointGGX` (UsdPreviewSurface's GGX,
  ``lobe="ggx"``, the default; with each material's clearcoat,
  :func:`prtusd.shmath.brdf.clearcoat`) or :class:`prtusd.shmath.brdf_sampling.PointBRDF`
  (the cosⁿ lobe, ``lobe="phong"``; Lambertian ``albedo/π`` for
  ``model="diffuse"``); ray origins by
  :meth:`prtusd.geometry.raytrace.Tracer.offset`, the bake's offsets. A camera hit on a
  translucent ``opacityMode`` "transparent" point weighs its specular lobes by 1/opacity (the
  tracer keeps it with probability opacity: docs/materials.md).
- **Direct light** (:meth:`Integrator.direct`): per dome one dome sample and,
  per path, one BRDF sample, combined by MIS (:meth:`Integrator.mis`: power
  heuristic, β = 2, or balance; each dome is its own term of the sum, the
  BRDF sample weighed against each dome's pdf), each with its shadow ray;
  per DistantLight one cone sample of its disk (next-event estimation,
  :class:`prtusd.reference.sun.Sun`; no MIS, BRDF samples never count a sun);
  per area light one point on its surface (:class:`prtusd.reference.arealights.Emitter`,
  a shadow ray stopping short of it; no MIS either).
  Every light of ``Scene.lights`` adds.
- **One bounce** (:meth:`Integrator.shade`, ``bounces=1``): the BRDF
  sample's ray, when it hits q, adds ``f_p(ω) max(0, n_p·ω) L_q(−ω)/pdf(ω)``
  with ``L_q`` q's **direct** light only: light → q → p → eye, the path set
  of PRT's T1 (docs/conventions.md) and nothing more; an escaping ray adds
  nothing here, the back of a one-sided surface reflects nothing.
- **Random numbers** are counter-based (:meth:`Integrator.uniforms`, the
  streams of :mod:`prtusd.reference.settings`), alike on any thread and tile.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from prtusd.core.progress import Reporter
from prtusd.geometry.raytrace import Tracer
from prtusd.reference.arealights import SHADOW_SHORTEN, Emitter
from prtusd.reference.environment import Environment
from prtusd.reference.settings import (
    BRDF_P,
    BRDF_Q,
    ENV_P,
    ENV_Q,
    LIGHT_STREAM_STEP,
    PATH_KEY,
    SUN_STREAM,
    ReferenceSettings,
)
from prtusd.reference.sun import Sun
from prtusd.shmath import brdf, brdf_sampling, ggx, zonal
from prtusd.shmath.brdf import lobe_exponent, reflect
from prtusd.shmath.ggx_sampling import PointGGX
from prtusd.shmath.sampling import hash_key, to_unit
from prtusd.shmath.vec import unit
from prtusd.usd import material, mattable
from prtusd.usd.stage import Scene


@dataclass
class _Surface:
    """Shading points: geometry, ray origins and the BRDF."""

    geo_normal: np.ndarray     # (N, 3) unit, on the shading normal's side after a double-sided flip
    origin: np.ndarray         # (N, 3) float32 ray origins (Tracer.offset)
    brdf: brdf_sampling.PointBRDF | PointGGX
    backface: np.ndarray       # (N,) bool: the back of a one-sided surface faces the ray's origin
    emission: np.ndarray | None = None   # (N, 3) emissiveColor, None where no material emits




def tangent_frames(tri_pos: np.ndarray, tri_st: np.ndarray) -> np.ndarray:
    """(T, 2, 3) per-triangle tangent and bitangent: ∂p/∂s and ∂p/∂t (what a fragment's st and
    position derivatives give, as Storm builds its frame); zero on degenerate st."""
    e1, e2 = tri_pos[:, 1] - tri_pos[:, 0], tri_pos[:, 2] - tri_pos[:, 0]
    d1, d2 = tri_st[:, 1] - tri_st[:, 0], tri_st[:, 2] - tri_st[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    inv = np.where(np.abs(det) > 1e-20, 1.0 / np.where(det == 0.0, 1.0, det), 0.0)[:, None]
    tangent = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    bitangent = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    return np.stack([tangent, bitangent], axis=1)


def normal_mapped(ns: np.ndarray, frames: np.ndarray, tangent_n: np.ndarray) -> np.ndarray:
    """Shading normals through a tangent-space normal map: T, B made orthonormal to ``ns``
    (Gram–Schmidt), ``n' = unit(x T + y B + z n)`` (glsl/material.glsl's material_normal)."""
    t = unit(frames[:, 0] - np.einsum("ij,ij->i", frames[:, 0], ns)[:, None] * ns, ns)
    b = np.cross(ns, t) * np.sign(np.einsum("ij,ij->i", np.cross(ns, t), frames[:, 1]))[:, None]
    b = np.where(np.einsum("ij,ij->i", b, b)[:, None] > 0.0, b, np.cross(ns, t))
    return unit(tangent_n[:, 0:1] * t + tangent_n[:, 1:2] * b + tangent_n[:, 2:3] * ns, ns)


class Integrator:
    """Scene tables, the tracer and the estimators of one reference render."""

    def __init__(self, scene: Scene, settings: ReferenceSettings, report: Reporter) -> None:
        self.settings = settings
        self.tracer = Tracer(scene)
        self.env = Environment(scene.dome)                 # the background (the first dome)
        domes = scene.lights.domes
        self.envs = [self.env] + [Environment(d) for d in domes[1:]] if domes else []
        self.suns = [Sun(light) for light in scene.lights.distant]
        self.emitters = [Emitter(light) for light in scene.lights.area]
        self.seed = int(settings.seed)
        self.rays = 0
        self._rays_lock = threading.Lock()
        self._build_materials(scene, report)
        self._build_triangles(scene)

    # ------------------------------------------------------------- tables

    def _build_materials(self, scene: Scene, report: Reporter) -> None:
        table = mattable.material_table(scene.materials, report)
        self.table = table
        self.mat_albedo, self.mat_f0, self.mat_metallic = table.albedo, table.f0, table.metallic
        self.mat_texture = table.textures
        self.emissive = bool(np.any(table.emission != 0.0)) or any(
            "emissiveColor" in v for v in table.inputs.values())
        self.mat_colors = {i: m.color_primvar for i, m in enumerate(scene.materials or []) if m.color_primvar}
        self.mat_exponent = np.zeros(len(table.metallic))
        self.mat_alpha = np.ones(len(table.metallic))
        self.mat_coat = np.zeros((3, len(table.metallic)))       # clearcoat weight, roughness, F0
        self.mat_transparent = np.zeros(len(table.metallic), bool)   # translucent, opacityMode "transparent"
        for i, mat in enumerate(scene.materials or []):
            self.mat_exponent[i] = lobe_exponent(mat)
            self.mat_alpha[i] = ggx.alpha_of(mat.roughness)
            self.mat_coat[:, i] = brdf.clearcoat(mat)
            self.mat_transparent[i] = bool(mat.translucent) and getattr(mat, "opacity_mode", "transparent") != "presence"

    def _build_triangles(self, scene: Scene) -> None:
        counts = [m.triangle_count for m in scene.meshes]
        self.tri_offset = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        pos, nrm, mat, dbl, st, col = [], [], [], [], [], []
        materials = scene.materials or []
        textured = [i for i in range(len(self.mat_albedo)) if self.table.textured(i)]
        for mesh in scene.meshes:
            corners = mesh.triangles
            pos.append(mesh.triangle_positions())
            nrm.append(np.asarray(mesh.normals, np.float64)[corners])
            tri_mat = np.asarray(mesh.face_material, np.int64)[mesh.tri_face]
            mat.append(tri_mat)
            dbl.append(np.full(len(corners), bool(mesh.double_sided)))
            if textured:
                tri_st = np.zeros((len(corners), 3, 2))
                for mi in textured:
                    sel = tri_mat == mi
                    if not sel.any():
                        continue
                    prim = mesh.primvars.get(materials[mi].st_primvar, mesh.primvars.get("st"))
                    if prim is not None and prim.ndim == 2 and prim.shape[1] >= 2:
                        tri_st[sel] = np.asarray(prim, np.float64)[corners[sel], :2]
                st.append(tri_st)
            if self.mat_colors:
                tri_col = np.repeat(self.mat_albedo[tri_mat][:, None, :], 3, axis=1)
                for mi, name in self.mat_colors.items():
                    sel = tri_mat == mi
                    prim = mesh.primvars.get(name)
                    if sel.any() and prim is not None and prim.shape[1] == 3:
                        tri_col[sel] = np.asarray(prim, np.float64)[corners[sel]]
                col.append(tri_col)
        self.tri_pos = np.concatenate(pos)                     # (T, 3, 3)
        self.tri_nrm = np.concatenate(nrm)                     # (T, 3, 3)
        p = self.tri_pos
        self.tri_ng = unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
        self.tri_mat = np.concatenate(mat)
        self.tri_double = np.concatenate(dbl)
        self.tri_st = np.concatenate(st) if st else None
        self.tri_color = np.concatenate(col) if col else None
        self.tri_tangents = tangent_frames(p, self.tri_st) if self.tri_st is not None else None

    # ------------------------------------------------------------- helpers

    def uniforms(self, sid: np.ndarray, stream: int, dims: int) -> np.ndarray:
        """(N, dims) uniforms of the paths ``sid`` for hash streams ``stream …``."""
        return np.stack([to_unit(hash_key(self.seed, PATH_KEY, sid, stream + d)) for d in range(dims)], axis=1)

    def mis(self, p_this: np.ndarray, p_other: np.ndarray) -> np.ndarray:
        """MIS weight of a sample drawn with pdf ``p_this`` (> 0)."""
        ratio = p_other / p_this
        if self.settings.heuristic == "power":
            return 1.0 / (1.0 + ratio * ratio)
        return 1.0 / (1.0 + ratio)

    def count(self, n: int) -> None:
        with self._rays_lock:
            self.rays += n

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, distances: np.ndarray | None = None) -> np.ndarray:
        self.count(len(dirs))
        return self.tracer.occluded(origins, dirs.astype(np.float32), distances)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> dict:
        self.count(len(dirs))
        return self.tracer.intersect(origins, dirs.astype(np.float32))

    # ------------------------------------------------------------- shading

    def surface(self, hits: dict, mask: np.ndarray, dirs: np.ndarray, camera: bool = False) -> _Surface:
        """Shading points of the rays ``mask`` selects (``dirs`` are those rays' unit directions).

        ``camera``: the camera's hits, where a translucent ``opacityMode`` "transparent" point (kept
        with probability opacity by the tracer) weighs its specular lobes by 1/opacity, so that on
        average only its diffuse (and emission) is scaled by opacity, as the renderer draws it."""
        tri = self.tri_offset[hits["geomID"][mask]] + hits["primID"][mask]
        u = hits["u"][mask].astype(np.float64)[:, None]
        v = hits["v"][mask].astype(np.float64)[:, None]
        b0 = 1.0 - u - v
        P = self.tri_pos[tri]
        pos = b0 * P[:, 0] + u * P[:, 1] + v * P[:, 2]
        N = self.tri_nrm[tri]
        ns = b0 * N[:, 0] + u * N[:, 1] + v * N[:, 2]
        ng = self.tri_ng[tri]
        ns = unit(ns, ng)
        back = np.einsum("ij,ij->i", ng, dirs) > 0.0
        flip = back & self.tri_double[tri]
        ns[flip] *= -1.0
        ng = np.where(flip[:, None], -ng, ng)
        mat = self.tri_mat[tri]
        st = None
        if self.tri_st is not None:
            S = self.tri_st[tri]
            st = b0 * S[:, 0] + u * S[:, 1] + v * S[:, 2]
        values = (lambda name: self.table.values(mat, st, name)) if st is not None else \
            (lambda name: {"albedo": self.mat_albedo, "metallic": self.mat_metallic,
                           "emission": self.table.emission}[name][mat].copy())
        albedo = values("albedo")
        if self.tri_color is not None:
            C = self.tri_color[tri]
            albedo = np.where(np.isin(mat, list(self.mat_colors))[:, None],
                              b0 * C[:, 0] + u * C[:, 1] + v * C[:, 2], albedo)
        metallic = values("metallic")
        roughness = self.table.values(mat, st, "roughness") if st is not None else None
        emission = values("emission") if self.emissive else None
        tangent_n = self.table.normals(mat, st) if st is not None else None
        if tangent_n is not None:
            ns = normal_mapped(ns, self.tri_tangents[tri], tangent_n)
        alpha = self.mat_alpha[mat] if roughness is None else ggx.alpha_of(roughness)
        exponent = self.mat_exponent[mat] if roughness is None else zonal.roughness_to_exponent(roughness)
        if self.settings.model == "diffuse":
            point = brdf_sampling.PointBRDF(normal=ns, reflected=reflect(-dirs, ns), kd=albedo,
                                       ks=np.zeros_like(albedo), exponent=exponent)
        elif self.settings.lobe == "ggx":
            point = PointGGX.at(ns, -dirs, albedo, self.mat_f0[mat], metallic, alpha, coat=self.mat_coat[:, mat])
        else:
            point = brdf_sampling.PointBRDF.at(ns, -dirs, albedo, self.mat_f0[mat], metallic, exponent)
        if camera and self.mat_transparent.any():
            scale = self._glossy_scale(mat, st)
            if isinstance(point, PointGGX):
                point.glossy_scale = scale
            else:
                point.ks = point.ks * scale[:, None]
        return _Surface(geo_normal=ng, origin=self.tracer.offset(pos, ng, ns), brdf=point,
                        backface=back & ~self.tri_double[tri], emission=emission)

    def _glossy_scale(self, mat: np.ndarray, st: np.ndarray | None) -> np.ndarray:
        """(N,) 1/opacity at translucent "transparent" points (opacity floored at 1e-3), 1 elsewhere."""
        opacity = self.table.values(mat, st, "opacity") if st is not None else self.table.opacity[mat]
        on = self.mat_transparent[mat] & (opacity < 1.0)
        return np.where(on, 1.0 / np.maximum(opacity, 1e-3), 1.0)

    def direct(self, surf: _Surface, sid: np.ndarray, env_stream: int, brdf_stream: int,
               keep_brdf_hits: bool = False):
        """MIS estimate of direct lighting at ``surf`` (one sample per strategy).

        Returns
        -------
        Lo : (N, 3) float64
        bounce : tuple or None
            With ``keep_brdf_hits``: ``(index, weight, dirs, hits)`` of the
            BRDF-sampled rays that were traced (``weight`` = f·cos/pdf,
            ``hits`` Embree's closest hits of those rays).
        """
        b = surf.brdf
        n = len(b)
        lo = np.zeros((n, 3))
        # Environment sampling, per dome.
        for j, env in enumerate(self.envs):
            d_e, p_e, L_e = env.sample(self.uniforms(sid, env_stream + LIGHT_STREAM_STEP * j, 3))
            cos_e = np.einsum("ij,ij->i", b.normal, d_e)
            sel = np.flatnonzero(cos_e > 0.0)
            if sel.size:
                bs = b.subset(sel)
                contrib = bs.eval(d_e[sel]) * L_e[sel] * (cos_e[sel] / p_e[sel])[:, None]
                live = np.any(contrib != 0.0, axis=1)
                sel, contrib, bs = sel[live], contrib[live], bs.subset(live)
                if sel.size:
                    w = self.mis(p_e[sel], bs.pdf(d_e[sel]))
                    vis = ~self.occluded(surf.origin[sel], d_e[sel])
                    lo[sel] += contrib * (w * vis)[:, None]
        # The suns: next-event estimation of each disk.
        for j, sun in enumerate(self.suns):
            d_s, weight = sun.sample(self.uniforms(sid, env_stream + SUN_STREAM + LIGHT_STREAM_STEP * j, 2))
            cos_s = np.einsum("ij,ij->i", b.normal, d_s)
            sel = np.flatnonzero(cos_s > 0.0)
            if sel.size:
                contrib = b.subset(sel).eval(d_s[sel]) * weight[sel] * cos_s[sel, None]
                live = np.any(contrib != 0.0, axis=1)
                sel, contrib = sel[live], contrib[live]
                if sel.size:
                    lo[sel] += contrib * (~self.occluded(surf.origin[sel], d_s[sel]))[:, None]
        # The area lights: next-event estimation on each emitting surface.
        for j, emitter in enumerate(self.emitters):
            stream = env_stream + SUN_STREAM + LIGHT_STREAM_STEP * (len(self.suns) + j)
            d_a, dist, weight = emitter.sample(self.uniforms(sid, stream, 2), surf.origin)
            cos_a = np.einsum("ij,ij->i", b.normal, d_a)
            sel = np.flatnonzero((cos_a > 0.0) & np.any(weight > 0.0, axis=1))
            if sel.size:
                contrib = b.subset(sel).eval(d_a[sel]) * weight[sel] * cos_a[sel, None]
                live = np.any(contrib != 0.0, axis=1)
                sel, contrib = sel[live], contrib[live]
                if sel.size:
                    reach = dist[sel] * (1.0 - SHADOW_SHORTEN) - self.tracer.epsilon
                    lo[sel] += contrib * (~self.occluded(surf.origin[sel], d_a[sel], reach))[:, None]
        # BRDF sampling.
        d_b, p_b = b.sample(self.uniforms(sid, brdf_stream, 3))
        cos_b = np.einsum("ij,ij->i", b.normal, d_b)
        sel = np.flatnonzero((cos_b > 0.0) & (p_b > 0.0))
        bounce = None
        if sel.size:
            weight = b.subset(sel).eval(d_b[sel]) * (cos_b[sel] / p_b[sel])[:, None]
            live = np.any(weight != 0.0, axis=1)
            sel, weight = sel[live], weight[live]
        if sel.size:
            if len(self.envs) == 1:
                L_b = self.env.radiance(d_b[sel])
                w = self.mis(p_b[sel], self.env.pdf(d_b[sel]))
            else:                                   # each dome's term, MIS-weighed against its own pdf
                L_b, w = np.zeros((sel.size, 3)), 1.0
                for env in self.envs:
                    L_b += env.radiance(d_b[sel]) * self.mis(p_b[sel], env.pdf(d_b[sel]))[:, None]
            if keep_brdf_hits:
                hits = self.intersect(surf.origin[sel], d_b[sel])
                escaped = hits["geomID"] < 0
                bounce = (sel, weight, d_b[sel], hits)
            else:
                escaped = ~self.occluded(surf.origin[sel], d_b[sel])
            lo[sel] += weight * L_b * (w * escaped)[:, None]
        return lo, bounce

    def shade(self, surf: _Surface, sid: np.ndarray) -> np.ndarray:
        """(N, 3) radiance toward the camera: direct, plus one bounce when asked."""
        one_bounce = self.settings.bounces == 1
        lo, bounce = self.direct(surf, sid, ENV_P, BRDF_P, keep_brdf_hits=one_bounce)
        if surf.emission is not None:
            lo += np.where(surf.backface[:, None], 0.0, surf.emission)
        if bounce is not None:
            idx, weight, dirs, hits = bounce
            hit = hits["geomID"] >= 0
            if hit.any():
                q = self.surface(hits, hit, dirs[hit])
                lq, _ = self.direct(q, sid[idx[hit]], ENV_Q, BRDF_Q)
                if q.emission is not None:
                    lq += q.emission
                lq[q.backface] = 0.0
                lo[idx[hit]] += weight[hit] * lq
        return lo
