"""Compiled hit path of the T1 pass: closest hits in, the texels' T1 sums out (numba, no build step).

:func:`prtusd.bake.interreflection.interreflection_tile` on the ``numba``
backend (:func:`prtusd.bake.kernels.backend`) fills T0's rays with
:func:`prtusd.bake.kernels.fill_rays` into preallocated per-thread buffers,
traces them with :meth:`prtusd.geometry.raytrace.Tracer.intersect` (embreex
``output=1``; cut geometry loops there as before) and hands the hit records
to :func:`shade_hits`, which per ray, in sample order and without the GIL:

- interpolates q's corner normal (renormalized; the unit face normal where
  the corners cancel, flipped on a double-sided back face), its transfer UV;
- fetches q's **shading texture** (:func:`shading_texture`: per texel
  ``u_c = M_c·T0`` and ``Σ_i L_ic·T0_i``, built once per mesh) **bilinearly**
  (:func:`prtusd.shmath.texlookup.sample_st`'s arithmetic: texel centres,
  ``CLAMP_TO_EDGE``); both are linear in T0, so this is the products at the
  bilinear T0 fetch, to float32 rounding, and the glossy term costs O(k)
  per hit instead of O(k²). Where the mesh has no T0 the unshadowed clamped
  cosine about ``R_qᵀ n_q`` is multiplied out per hit (O(k²));
- takes q's albedo and metallic from the material table
  (:class:`prtusd.usd.mattable.MaterialTable`'s constants), or from the
  per-hit values the caller looked up in numpy where q's material reads a
  texture or a colour primvar (:meth:`PackedSurfaces.hit_materials`);
- shades ``L(q→p)`` as :meth:`prtusd.bake.interreflection.SecondarySurfaces.radiance`
  (Schlick, the diffuse ``Σ L_i T0_i``, the glossy ``Σ_k u_k ρ_k``
  with the lobe about ``R_qᵀ r_q``), clamps it at 0 and adds
  ``y_i(R_pᵀ ω)·L_c`` to the texel's sums.

:func:`cosine_deviation` is the writer's analytic test
(:func:`prtusd.bake.choices.unshadowed_deviation`) compiled.

Numerics: float64 but for the shading texture's float32 storage, ``fastmath`` off, each texel's rays summed in
sample order, so a texel's T1 depends on the texel alone (not on the tile,
the batch or the thread). Against the numpy path it agrees to rounding (the
products are summed in another order, the T0 rays to float32 rounding:
:mod:`prtusd.bake.kernels`), statistically rather than bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.bake import kernels as kn
from prtusd.shmath import sh, zonal

_jit = kn._jit
_POLY = kn._POLY
_FAST = kn.FAST_BANDS


def zonal_factor(zonal_coeffs: np.ndarray) -> np.ndarray:
    """(..., B²) ``√(4π/(2l+1))·z_l`` per coefficient: :func:`prtusd.shmath.zonal.rotate_zonal` is this times y."""
    z = np.asarray(zonal_coeffs, dtype=np.float64)
    bands = z.shape[-1]
    return sh.expand_bands(z * np.sqrt(4.0 * np.pi / (2 * np.arange(bands) + 1)))


#: Texels per block of :func:`shading_texture`'s products (bounds its float64 temporaries).
SHADING_BLOCK = 1 << 16


def shading_texture(t0: np.ndarray, light: np.ndarray, tpfl: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(H·W, 3k + 3) float32 (into ``out`` if given) per texel, in image row order, ``u_c = M_c·T0`` (channels ``c·k … c·k + k − 1``) and the
    diffuse ``Σ_i L_ic·T0_i`` (channels ``3k + c``): what :func:`shade_hits` fetches bilinearly at q.

    Both are linear in T0, so the bilinear fetch of them equals them at the bilinear fetch of T0
    (to float32 rounding of the products); per hit the glossy term is then ``Σ_k u_ck ρ_k``, O(k)
    instead of O(k²). Bytes: 3 + 1/k times T0's (at float32).
    """
    h, w, k = t0.shape
    flat = np.asarray(t0).reshape(h * w, k)
    out = np.empty((h * w, 3 * k + 3), np.float32) if out is None else out
    mats = np.concatenate([tpfl[c].T for c in range(3)] + [light], axis=1)       # (k, 3k + 3)
    for start in range(0, h * w, SHADING_BLOCK):
        block = flat[start:start + SHADING_BLOCK].astype(np.float64)
        out[start:start + SHADING_BLOCK] = block @ mats
    return out


class PackedSurfaces:
    """The arrays :func:`shade_hits` reads, built once from a
    :class:`prtusd.bake.interreflection.SecondarySurfaces` (per mesh offsets into
    concatenated triangles, corners and materials; the shading textures of :func:`shading_texture`)."""

    def __init__(self, surfaces) -> None:
        scene, k = surfaces.scene, surfaces.bands ** 2
        tri_off, corner_off, tris, normals, uvs, mats = [], [], [], [], [], []
        n_mat = len(surfaces.mat_metallic)
        textures = []
        has_tex, lights, tpfls, frames, has_frame, double = [], [], [], [], [], []
        t_count = c_count = 0
        for g, mesh in enumerate(scene.meshes):
            tri_off.append(t_count)
            corner_off.append(c_count)
            tri = np.asarray(mesh.triangles, np.int64).reshape(-1, 3)
            corners = len(mesh.face_vertex_indices)
            tris.append(tri)
            normals.append(np.asarray(mesh.normals, np.float64).reshape(-1, 3)[:corners])
            entry = surfaces.textures[g]
            light, tpfl = surfaces._frame_light.get(g, (surfaces.light, surfaces.tpfl))
            if entry is None:
                uvs.append(np.zeros((corners, 2)))
                textures.append(None)
                has_tex.append(False)
            else:
                uvs.append(np.asarray(entry[1], np.float64))
                textures.append((entry[0], light, tpfl))
                has_tex.append(True)
            tri_face = np.asarray(mesh.tri_face, np.int64)
            mats.append(np.asarray(mesh.face_material, np.int64)[tri_face] % max(n_mat, 1))
            lights.append(light)
            tpfls.append(tpfl)
            frame = surfaces.frames[g]
            frames.append(np.eye(3) if frame is None else frame)
            has_frame.append(frame is not None)
            double.append(bool(mesh.double_sided))
            t_count += len(tri)
            c_count += corners
        self.tri_off = np.asarray(tri_off, np.int64)
        self.corner_off = np.asarray(corner_off, np.int64)
        cat = (lambda parts, shape: np.ascontiguousarray(np.concatenate(parts)) if parts else np.zeros(shape))
        self.tris = cat(tris, (0, 3)).astype(np.int64)
        self.normals = cat(normals, (0, 3))
        self.uvs = cat(uvs, (0, 2))
        self.tri_mat = cat(mats, (0,)).astype(np.int64)
        # the shading textures of all meshes in one float32 array (texel rows of 3k + 3 channels)
        sizes = [0 if e is None else e[0].shape[0] * e[0].shape[1] for e in textures]
        self.tex_off = np.cumsum([0] + sizes[:-1]).astype(np.int64)
        self.tex_h = np.asarray([0 if e is None else e[0].shape[0] for e in textures], np.int64)
        self.tex_w = np.asarray([0 if e is None else e[0].shape[1] for e in textures], np.int64)
        self.textures = np.empty((max(sum(sizes), 1), 3 * k + 3), np.float32)
        for e, off, size in zip(textures, self.tex_off, sizes):
            if e is not None:
                shading_texture(*e, out=self.textures[off:off + size])
        self.has_tex = np.asarray(has_tex, np.bool_)
        self.lights = np.ascontiguousarray(np.stack(lights), np.float64)           # (G, k, 3)
        self.tpfl = np.ascontiguousarray(np.stack(tpfls), np.float64)             # (G, 3, k, k)
        self.frames = np.ascontiguousarray(np.stack(frames), np.float64)          # (G, 3, 3)
        self.has_frame = np.asarray(has_frame, np.bool_)
        self.double = np.asarray(double, np.bool_)
        self.albedo = np.ascontiguousarray(surfaces.mat_albedo, np.float64).reshape(-1, 3)
        self.f0 = np.ascontiguousarray(surfaces.mat_f0, np.float64).reshape(-1, 3)
        self.metallic = np.ascontiguousarray(surfaces.mat_metallic, np.float64).reshape(-1)
        self.lobe = np.ascontiguousarray(zonal_factor(surfaces.mat_lobe), np.float64)
        self.cosine = np.ascontiguousarray(zonal_factor(surfaces.cosine_zonal), np.float64)
        # meshes whose hits need the numpy material lookup (a textured or primvar-fed material)
        colors = set(surfaces.mat_colors)
        self.special_meshes = [g for g, mesh in enumerate(scene.meshes) if surfaces._st[g] or colors.intersection(
            int(m) for m in np.unique(np.asarray(mesh.face_material, np.int64) % max(n_mat, 1)))]
        self.surfaces = surfaces

    def hit_materials(self, geom: np.ndarray, prim: np.ndarray, u: np.ndarray, v: np.ndarray):
        """Per ray (override, albedo (n, 3), metallic (n,)): the table's values at hits on a mesh with a
        textured or primvar-fed material (override True), the constants elsewhere are the kernel's."""
        n = len(geom)
        override = np.zeros(n, np.bool_)
        albedo, metallic = np.zeros((n, 3)), np.zeros(n)
        for g in self.special_meshes:
            sel = np.flatnonzero(geom == g)
            if sel.size:
                override[sel] = True
                albedo[sel], metallic[sel] = self.surfaces.materials_at(g, prim[sel], u[sel], v[sel])
        return override, albedo, metallic


@kn._inline
def _eval_basis(x, y, z, bands, scale, first, ta, tb, buf):
    """buf[0, :B²] = y_i(x, y, z) (the straight-line basis for B ≤ 5, the recurrence beyond)."""
    if bands <= _FAST:
        kn._basis5(x, y, z, _POLY, buf[0])
    else:
        buf[0, :] = 0.0
        kn._add_basis(x, y, z, bands, scale, first, ta, tb, buf, 0, False, buf)


@kn._inline
def _channel(albedo, metallic, f0_dielectric, p5, diffuse_sum, glossy_sum):
    """One channel of L(q→p): ``max(0, (1−m)(1−F)·a/π·Σ L T0 + F·Σ u ρ)``, Schlick's F from ``p5 = (1 − n·w_o)^5``."""
    f0 = (1.0 - metallic) * f0_dielectric + metallic * albedo
    fres = f0 + (1.0 - f0) * p5
    val = (1.0 - metallic) * (1.0 - fres) * albedo / np.pi * diffuse_sum + fres * glossy_sum
    return val if val > 0.0 else 0.0


@_jit
def shade_hits(geom, prim, bu, bv, ng, world, local, n, rows, tri_off, corner_off, tris, normals, uvs,
               tri_mat, textures, tex_off, tex_h, tex_w, has_tex, lights, tpfl, frames, has_frame, double, albedo_t, f0_t, metallic_t,
               lobe, cosine, override, h_albedo, h_metallic, rotate_p, bands, scale, first, ta, tb,
               out):
    """Add each texel's ``π/N·Σ_s y_i(R_pᵀω_s)·L_c(q_s→p)`` to ``out[row]`` (module docs).

    geom, prim (≥ t·n,) int, bu, bv (≥ t·n,) float32 and ng (≥ t·n, 3) float32: the
    hit records of ``t = len(rows)`` texels × ``n`` rays, texel-major; world (the
    traced directions) and local (prim-frame, the same array without a frame)
    (≥ t·n, 3) float32; out (T, k, 3) float64.
    """
    t = rows.shape[0]
    k = bands * bands
    kk = max(k, 25)
    buf = np.empty((1, kk))
    t0 = np.empty(kk)
    rho = np.empty(kk)
    u = np.empty(3 * kk + 3)
    acc = np.empty((3, kk))
    weight = np.pi / n
    for i in range(t):
        acc[:, :] = 0.0
        for j in range(n):
            h = i * n + j
            g = geom[h]
            if g < 0:
                continue
            dx, dy, dz = np.float64(world[h, 0]), np.float64(world[h, 1]), np.float64(world[h, 2])
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            if length > 0.0:
                dx, dy, dz = dx / length, dy / length, dz / length
            gx, gy, gz = np.float64(ng[h, 0]), np.float64(ng[h, 1]), np.float64(ng[h, 2])
            back = gx * dx + gy * dy + gz * dz > 0.0
            if back and not double[g]:
                continue
            tri = tri_off[g] + prim[h]
            c0, c1, c2 = corner_off[g] + tris[tri, 0], corner_off[g] + tris[tri, 1], corner_off[g] + tris[tri, 2]
            b1, b2 = np.float64(bu[h]), np.float64(bv[h])
            b0 = np.float64(np.float32(1.0) - bu[h] - bv[h])
            nx = b0 * normals[c0, 0] + b1 * normals[c1, 0] + b2 * normals[c2, 0]
            ny = b0 * normals[c0, 1] + b1 * normals[c1, 1] + b2 * normals[c2, 1]
            nz = b0 * normals[c0, 2] + b1 * normals[c1, 2] + b2 * normals[c2, 2]
            length = math.sqrt(nx * nx + ny * ny + nz * nz)
            if length > 0.0:
                nx, ny, nz = nx / length, ny / length, nz / length
            else:
                length = math.sqrt(gx * gx + gy * gy + gz * gz)
                if length > 0.0:
                    nx, ny, nz = gx / length, gy / length, gz / length
                else:
                    nx, ny, nz = 0.0, 0.0, 1.0
            if back:
                nx, ny, nz = -nx, -ny, -nz
            rq = frames[g]
            m = tri_mat[tri]
            if override[h]:
                ar, ag, ab, met = h_albedo[h, 0], h_albedo[h, 1], h_albedo[h, 2], h_metallic[h]
            else:
                ar, ag, ab, met = albedo_t[m, 0], albedo_t[m, 1], albedo_t[m, 2], metallic_t[m]
            # u_c = M_c T0(q) and Σ L_c T0(q): bilinear in the shading texture, or from the
            # unshadowed cosine about R_qᵀ n_q (axpy rows: each element its own sum, in order)
            if has_tex[g]:
                hh, ww, base = tex_h[g], tex_w[g], tex_off[g]
                s = b0 * uvs[c0, 0] + b1 * uvs[c1, 0] + b2 * uvs[c2, 0]
                tt = b0 * uvs[c0, 1] + b1 * uvs[c1, 1] + b2 * uvs[c2, 1]
                x = s * ww - 0.5
                y = (1.0 - tt) * hh - 0.5
                x0, y0 = math.floor(x), math.floor(y)
                fx, fy = x - x0, y - y0
                xa, ya = int(x0), int(y0)
                xb, yb = min(max(xa + 1, 0), ww - 1), min(max(ya + 1, 0), hh - 1)
                xa, ya = min(max(xa, 0), ww - 1), min(max(ya, 0), hh - 1)
                w00, w01 = (1.0 - fy) * (1.0 - fx), (1.0 - fy) * fx
                w10, w11 = fy * (1.0 - fx), fy * fx
                r00, r01 = base + ya * ww + xa, base + ya * ww + xb
                r10, r11 = base + yb * ww + xa, base + yb * ww + xb
                for c in range(3 * k + 3):
                    u[c] = (w00 * np.float64(textures[r00, c]) + w01 * np.float64(textures[r01, c])
                            + w10 * np.float64(textures[r10, c]) + w11 * np.float64(textures[r11, c]))
            else:
                if has_frame[g]:
                    lx = nx * rq[0, 0] + ny * rq[1, 0] + nz * rq[2, 0]
                    ly = nx * rq[0, 1] + ny * rq[1, 1] + nz * rq[2, 1]
                    lz = nx * rq[0, 2] + ny * rq[1, 2] + nz * rq[2, 2]
                    _eval_basis(lx, ly, lz, bands, scale, first, ta, tb, buf)
                else:
                    _eval_basis(nx, ny, nz, bands, scale, first, ta, tb, buf)
                for c in range(k):
                    t0[c] = cosine[c] * buf[0, c]
                u[:] = 0.0
                for a in range(k):
                    w = t0[a]
                    for ch in range(3):
                        for b in range(k):
                            u[ch * k + b] += w * tpfl[g, ch, a, b]
                        u[3 * k + ch] += w * lights[g, a, ch]
            # the lobe about R_qᵀ r_q, r_q = reflect(w_o, n_q), w_o = −ω
            wx, wy, wz = -dx, -dy, -dz
            cos_nv = nx * wx + ny * wy + nz * wz
            rx, ry, rz = 2.0 * cos_nv * nx - wx, 2.0 * cos_nv * ny - wy, 2.0 * cos_nv * nz - wz
            if has_frame[g]:
                rx, ry, rz = (rx * rq[0, 0] + ry * rq[1, 0] + rz * rq[2, 0],
                              rx * rq[0, 1] + ry * rq[1, 1] + rz * rq[2, 1],
                              rx * rq[0, 2] + ry * rq[1, 2] + rz * rq[2, 2])
            _eval_basis(rx, ry, rz, bands, scale, first, ta, tb, buf)
            for c in range(k):
                rho[c] = lobe[m, c] * buf[0, c]
            one_minus = 1.0 - min(max(cos_nv, 0.0), 1.0)
            p5 = one_minus * one_minus * one_minus * one_minus * one_minus
            g0 = g1 = g2 = 0.0
            for a in range(k):                  # the three channels' sums side by side
                r = rho[a]
                g0 += r * u[a]
                g1 += r * u[k + a]
                g2 += r * u[2 * k + a]
            lr = _channel(ar, met, f0_t[m, 0], p5, u[3 * k], g0)
            lg = _channel(ag, met, f0_t[m, 1], p5, u[3 * k + 1], g1)
            lb = _channel(ab, met, f0_t[m, 2], p5, u[3 * k + 2], g2)
            if lr == 0.0 and lg == 0.0 and lb == 0.0:
                continue
            ex, ey, ez = np.float64(local[h, 0]), np.float64(local[h, 1]), np.float64(local[h, 2])
            if rotate_p:
                length = math.sqrt(ex * ex + ey * ey + ez * ez)
                if length > 0.0:
                    ex, ey, ez = ex / length, ey / length, ez / length
            else:
                ex, ey, ez = dx, dy, dz
            _eval_basis(ex, ey, ez, bands, scale, first, ta, tb, buf)
            for c in range(k):                  # one contiguous row per channel: these vectorize
                acc[0, c] += buf[0, c] * lr
            for c in range(k):
                acc[1, c] += buf[0, c] * lg
            for c in range(k):
                acc[2, c] += buf[0, c] * lb
        row = rows[i]
        for c in range(k):
            out[row, c, 0] += weight * acc[0, c]
            out[row, c, 1] += weight * acc[1, c]
            out[row, c, 2] += weight * acc[2, c]


@_jit
def cosine_deviation(coeffs, normals, bands, factor, scale, first, ta, tb):
    """``max_t,i |coeffs[t, i] − factor_i·y_i(n̂_t)|`` over the first B² columns (n̂ = n/|n|, 0 where
    |n| = 0): :func:`prtusd.bake.choices.unshadowed_deviation` without its (n, B²) temporaries."""
    k = bands * bands
    buf = np.empty((1, max(k, 25)))
    worst = 0.0
    for i in range(coeffs.shape[0]):
        nx, ny, nz = np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2])
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if length > 0.0:
            nx, ny, nz = nx / length, ny / length, nz / length
        else:
            nx, ny, nz = 0.0, 0.0, 0.0
        _eval_basis(nx, ny, nz, bands, scale, first, ta, tb, buf)
        for j in range(k):
            d = abs(np.float64(coeffs[i, j]) - factor[j] * buf[0, j])
            if d > worst or d != d:
                worst = d
    return worst


@_jit
def worst_tails(coeffs, noise, has_noise, bands, weights, margin):
    """(B,) ``max_t Σ_{l' ≥ l} e_l'·√P_l'(t)``, ``P_l = max(0, ‖T̂_l‖² − margin·ν_l)`` (ν ≥ 0): the
    maxima :func:`prtusd.bake.choices.choose_bands` compares, without its (n, k) float64 copies."""
    worst = np.zeros(bands)
    amp = np.empty(bands)
    for i in range(coeffs.shape[0]):
        for l in range(bands):
            p = 0.0
            for j in range(l * l, (l + 1) * (l + 1)):
                c = np.float64(coeffs[i, j])
                p += c * c
            if has_noise:
                nu = max(np.float64(noise[i, l]), 0.0)
                p = max(p - nu * margin, 0.0)
            amp[l] = math.sqrt(p) * weights[l]
        tail = 0.0
        for l in range(bands - 1, -1, -1):
            tail += amp[l]
            if tail > worst[l] or tail != tail:
                worst[l] = tail
    return worst
