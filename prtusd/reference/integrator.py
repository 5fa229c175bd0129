"""The reference's estimators: shading points, MIS direct light and one bounce.

:class:`Integrator` holds one render's per-triangle scene tables, the
per-material table (:func:`prtusd.usd.material.material_table`), the Embree
tracer and the dome (:class:`prtusd.reference.environment.Environment`), and
counts its rays; :mod:`prtusd.reference.renderer` hands it camera hits.

- **Surfaces** (:meth:`Integrator.surface`): position and normal
  interpolated with Embree's barycentrics ``(u, v)`` of corners 1 and 2, in
  float64; the shading normal flipped on the back of ``doubleSided`` meshes
  only; albedo the ``diffuseColor`` or its texture at ``st``
  (:func:`prtusd.usd.material.sample_albedo`); the BRDF a
  :class:`prtusd.shmath.ggx_sampling.PointGGX` (UsdPreviewSurface's GGX,
  ``lobe="ggx"``, the default) or :class:`prtusd.shmath.brdf_sampling.PointBRDF`
  (the cosⁿ lobe, ``lobe="phong"``; Lambertian ``albedo/π`` for
  ``model="diffuse"``); ray origins by
  :meth:`prtusd.geometry.raytrace.Tracer.offset`, the bake's offsets.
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
from prtusd.shmath import brdf_sampling, ggx
from prtusd.shmath.brdf import lobe_exponent, reflect
from prtusd.shmath.ggx_sampling import PointGGX
from prtusd.shmath.sampling import hash_key, to_unit
from prtusd.shmath.vec import unit
from prtusd.usd import material
from prtusd.usd.stage import Scene


@dataclass
class _Surface:
    """Shading points: geometry, ray origins and the BRDF."""

    geo_normal: np.ndarray     # (N, 3) unit, on the shading normal's side after a double-sided flip
    origin: np.ndarray         # (N, 3) float32 ray origins (Tracer.offset)
    brdf: brdf_sampling.PointBRDF | PointGGX
    backface: np.ndarray       # (N,) bool: the back of a one-sided surface faces the ray's origin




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
        table = material.material_table(scene.materials, report)
        self.mat_albedo, self.mat_f0, self.mat_metallic = table.albedo, table.f0, table.metallic
        self.mat_texture = table.textures
        self.mat_exponent = np.zeros(len(table.metallic))
        self.mat_alpha = np.ones(len(table.metallic))
        for i, mat in enumerate(scene.materials or []):
            self.mat_exponent[i] = lobe_exponent(mat)
            self.mat_alpha[i] = ggx.alpha_of(mat.roughness)

    def _build_triangles(self, scene: Scene) -> None:
        counts = [m.triangle_count for m in scene.meshes]
        self.tri_offset = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        pos, nrm, mat, dbl, st = [], [], [], [], []
        for mesh in scene.meshes:
            corners = mesh.triangles
            pos.append(mesh.triangle_positions())
            nrm.append(np.asarray(mesh.normals, np.float64)[corners])
            tri_mat = np.asarray(mesh.face_material, np.int64)[mesh.tri_face]
            mat.append(tri_mat)
            dbl.append(np.full(len(corners), bool(mesh.double_sided)))
            if self.mat_texture:
                tri_st = np.zeros((len(corners), 3, 2))
                for mi, (tex, _texels) in self.mat_texture.items():
                    sel = tri_mat == mi
                    if not sel.any():
                        continue
                    prim = mesh.primvars.get(tex.st_primvar, mesh.primvars.get("st"))
                    if prim is not None and prim.ndim == 2 and prim.shape[1] >= 2:
                        tri_st[sel] = np.asarray(prim, np.float64)[corners[sel], :2]
                st.append(tri_st)
        self.tri_pos = np.concatenate(pos)                     # (T, 3, 3)
        self.tri_nrm = np.concatenate(nrm)                     # (T, 3, 3)
        p = self.tri_pos
        self.tri_ng = unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
        self.tri_mat = np.concatenate(mat)
        self.tri_double = np.concatenate(dbl)
        self.tri_st = np.concatenate(st) if st else None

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

    def surface(self, hits: dict, mask: np.ndarray, dirs: np.ndarray) -> _Surface:
        """Shading points of the rays ``mask`` selects (``dirs`` are those rays' unit directions)."""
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
        albedo = self.mat_albedo[mat]
        for mi, (tex, texels) in self.mat_texture.items():
            sel = mat == mi
            if sel.any():
                S = self.tri_st[tri[sel]]
                st = b0[sel] * S[:, 0] + u[sel] * S[:, 1] + v[sel] * S[:, 2]
                albedo[sel] = material.sample_albedo(texels, tex, st)
        if self.settings.model == "diffuse":
            point = brdf_sampling.PointBRDF(normal=ns, reflected=reflect(-dirs, ns), kd=albedo,
                                       ks=np.zeros_like(albedo), exponent=self.mat_exponent[mat])
        elif self.settings.lobe == "ggx":
            point = PointGGX.at(ns, -dirs, albedo, self.mat_f0[mat], self.mat_metallic[mat], self.mat_alpha[mat])
        else:
            point = brdf_sampling.PointBRDF.at(ns, -dirs, albedo, self.mat_f0[mat], self.mat_metallic[mat],
                                          self.mat_exponent[mat])
        return _Surface(geo_normal=ng, origin=self.tracer.offset(pos, ng, ns), brdf=point,
                        backface=back & ~self.tri_double[tri])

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
        if bounce is not None:
            idx, weight, dirs, hits = bounce
            hit = hits["geomID"] >= 0
            if hit.any():
                q = self.surface(hits, hit, dirs[hit])
                lq, _ = self.direct(q, sid[idx[hit]], ENV_Q, BRDF_Q)
                lq[q.backface] = 0.0
                lo[idx[hit]] += weight[hit] * lq
        return lo
