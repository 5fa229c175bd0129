r"""One-bounce inter-reflections: the second transfer texture T1 (the paper's Sec. 2.1).

For a texel's surface point p, the scene itself is an environment: every ray
from p that hits a secondary point q brings the radiance leaving q towards p,
computed from q's **0-bounce** transfer texture T0 with q's material and the
bake's light. T1 is the SH projection of that indirect radiance times p's
clamped cosine (docs/conventions.md, "inter-reflection T1"):

.. math::

    T1_{i,c} = \int L_{ind,c}(\omega)\,\max(0, n_p\cdot\omega)\,y_i(\omega)\,d\omega
    \approx \frac{\pi}{N}\sum_{s=1}^{N} L_c(q_s\to p)\,y_i(\omega_s),
    \qquad \omega_s \sim \frac{\cos\theta}{\pi},

an RGB k-vector per texel, shape ``(k, 3)``. At run time the diffuse
indirect is ``(1−m)(1−F)·albedo/π·√(4π)·T1_00`` and the glossy indirect
``F·Σ_i T1_i ρ_i`` (T1 already holds p's cosine).

Conventions
-----------
Estimator
    The **same rays as T0**: :func:`prtusd.shmath.sampling.texel_directions` keyed by
    ``(seed, prim key, texel)``, cosine-weighted about p's shading normal, origins from :meth:`prtusd.geometry.raytrace.Tracer.offset`.
    Closest hits; an escaped ray adds 0 (the dome itself is T0's business).
    Plain Monte Carlo (no control variate: nothing about L_ind is known in
    closed form). Sums in float64, stored float32.
Radiance leaving q (:meth:`SecondarySurfaces.radiance`)
    The shading expression of :mod:`prtusd.shmath.brdf` with the TPFL matrix of the
    unit light, ``w_o = −ω`` (towards p) as the view direction:

    .. math::

        L(q\to p) = \max\Bigl(0,\ (1-m)(1-F)\frac{a}{\pi}\sum_i L_i T0_i(q)
        + F\sum_{jk} T0_j(q)\,M_{jk}\,\rho_k(r_q)\Bigr),

    per channel, ``F = Schlick(F0_q, clip(n_q·w_o, 0, 1))``,
    ``r_q = reflect(w_o, n_q)``, ``M = tpfl_matrix(L)``, ρ the material's lobe
    (:func:`prtusd.shmath.brdf.lobe_zonal`, no window, as the reference's lobe),
    ``a`` the albedo (constant, its ``UsdUVTexture`` at q's ``st``, or the primvar a
    ``UsdPrimvarReader`` feeds it, interpolated) and ``m`` the metallic (constant or textured),
    both through :meth:`prtusd.usd.mattable.MaterialTable.values`; the ``st`` primvar is the
    material's, else ``st``, else (0, 0), as the renderer binds it. Emission is
    light-independent, so it is not in L(q→p): it goes to the emitted term E below.
    The clamp at 0: SH ringing of a band-limited light can push the
    expression below zero where the true radiance is small and
    non-negative; clamping keeps T1_00 and the diffuse indirect ≥ 0.
Secondary point q
    Embree's barycentrics ``(u, v)`` of corners 1 and 2 of
    ``mesh.triangles[primID]`` interpolate q's transfer UV, its corner
    normals (renormalized; the face normal where they cancel) and ``st``.
    T0(q) is a **bilinear** fetch (:func:`prtusd.shmath.texlookup.sample_st`, GL ``LINEAR`` with
    ``CLAMP_TO_EDGE``: the texture is dilated, so clamping at the border is
    what the renderer does) from q's mesh texture in image row order (row 0
    = top = v ≈ 1, texel centres at ``(c + ½)/R``, ``1 − (r + ½)/R``).
    A mesh without a T0 texture (``None``) uses the **unshadowed** transfer,
    the clamped cosine rotated to n_q (:func:`prtusd.shmath.zonal.rotate_zonal`), as
    the renderer does for an unbaked mesh.
Back faces
    A hit with ``ω·Ng_q > 0`` (Ng = e1×e2, the front side per the winding
    contract of :mod:`prtusd.usd.stage`) sees q's back. On a one-sided mesh that
    is the inside of the object: it reflects **nothing** towards p (as
    :mod:`prtusd.reference` with ``bounces=1``), so a ray escaping through a
    gap into a closed mesh neither leaks light nor darkness beyond the
    missing contribution. On a ``doubleSided`` mesh q shades as the
    renderer draws that back face: n_q flipped (Fresnel, the lobe, the
    unshadowed fallback) and its back-face T0 where it has one (an open
    mesh, :func:`prtusd.bake.transfer.two_sided`), else the same T0 texel.
Emitted term E
    Where the scene's materials emit (:attr:`SecondarySurfaces.emits`), the
    same rays also sum q's ``emissiveColor`` (front faces, both sides of a
    ``doubleSided`` mesh): ``E_c = (π/N) Σ_s Le_c(q_s) y_00``, the band-0
    coefficient of the emitted radiance times p's cosine, in absolute units
    (not per light scale). :func:`interreflection_tile` returns it as a
    (k+1)-th row; it is stored as its own one-band texture
    (``prt:interreflection:emissionFile``) and the renderer adds its diffuse
    ``(1−m)(1−F)·albedo/π·√(4π)·E`` (no glossy reflection of emitters).
Units
    T1 is stored **per unit light scale**: the light here is the dome's
    SH *without* ``intensity·2^exposure·color``
    (:func:`prtusd.shmath.lighting.light_coefficients` with ``unit=True``), and
    since L(q→p) is linear in the light per channel, the renderer multiplies
    T1 by the current scale. No distance epsilon is introduced here (ray
    offsets are the tracer's, relative to the scene size).
Determinism
    A texel's rays depend on ``(seed, prim key, texel)`` only; work is cut
    in fixed blocks of :data:`RAYS_PER_BLOCK` rays at texel boundaries.
Backends
    :func:`prtusd.bake.kernels.backend`: ``numba`` (the default) traces T0's rays from
    :func:`prtusd.bake.kernels.fill_rays` and shades the hits in :mod:`prtusd.bake.hitkernels`
    (from a per-mesh shading texture ``M·T0``, ``L·T0``); ``numpy`` is the code below, kept as the
    oracle. They agree to float32 rounding (a grazing ray may flip), each on its own
    deterministic and independent of tiles and threads.
Frames
    As T0 (:mod:`prtusd.bake.transfer`), T1 is stored in p's prim frame R_p:
    the rays are drawn about ``R_pᵀ n_p`` and projected on ``y_i(R_pᵀ ω)``.
    Each secondary mesh's T0 is in *its* frame R_q, so q is shaded with the
    light rotated into that frame (``D(R_qᵀ)·L``, :func:`prtusd.shmath.sh.rotation_matrix`:
    the coefficients of ``L(R_q ω)``), its lobe about ``R_qᵀ r_q`` and its
    unshadowed fallback about ``R_qᵀ n_q``: the products are rotation
    invariant, so this equals the world-frame shading of the rotated-back T0.

Hashes
------
T1 goes stale when anything it read changes: its own T0's inputs, the T0
of every secondary surface it can reach (their T0 input hashes), the dome's
image and its orientation **relative to the prim** (T1 holds the bake-time
light in the prim frame; not its scale), and the materials of the prim and
its reach set. Those hashes and the rule that compares them are
:mod:`prtusd.store.provenance`'s:
:func:`~prtusd.store.provenance.interreflection_input_hash` combines
:func:`~prtusd.store.provenance.t1_light_inputs` (image, relative
orientation, :func:`~prtusd.store.provenance.materials_hash`), and
:func:`~prtusd.store.provenance.interreflection_freshness` judges a T1.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence

import numpy as np

from prtusd.bake import hitkernels
from prtusd.bake import kernels as kernels_mod
from prtusd.bake.settings import TILE_TEXELS
from prtusd.bake.transfer import BATCH_RAYS, prim_rotation
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import brdf, sampling, sh, triple, zonal
from prtusd.shmath.texlookup import sample_st
from prtusd.shmath.vec import unit
from prtusd.usd import mattable
from prtusd.usd.stage import Scene

#: Rays traced and shaded together (memory bound, ~30 MB of temporaries at
#: 25 coefficients); blocks end at texel boundaries.
RAYS_PER_BLOCK = 1 << 15
#: y_00 = 1/(2√π), the constant SH basis function.
Y00 = 0.5 / math.sqrt(math.pi)
_PACK_LOCK = threading.Lock()


# ----------------------------------------------------------------- secondary surfaces

class SecondarySurfaces:
    """Everything a hit q needs to shade itself towards p, built once per bake.

    Parameters
    ----------
    scene : Scene
        Geometry id g of the tracer is ``scene.meshes[g]``.
    t0_textures : list of ((R, R, k) float32 or None)
        Per mesh, its **dilated** T0 texture in image row order; None: the
        unshadowed transfer (module docs).
    uvs : list of ((C, 2) array or None)
        Per mesh, the transfer UV of every corner (None where the texture is).
    light_unit : (k, 3) array
        World-space light SH without the dome's scale
        (:func:`prtusd.shmath.lighting.light_coefficients` with ``unit=True``).
    bands : int
    report : Reporter, optional
        Warned once per material whose diffuseColor texture cannot be read
        (its constant ``diffuseColor`` is used, as the reference does).
    """

    def __init__(self, scene: Scene, t0_textures: Sequence[np.ndarray | None],
                 uvs: Sequence[np.ndarray | None], light_unit: np.ndarray, bands: int,
                 report: Reporter | None = None, frames: Sequence[np.ndarray | None] | None = None,
                 back_textures: Sequence[np.ndarray | None] | None = None) -> None:
        report = ensure(report)
        k = bands * bands
        if len(t0_textures) != len(scene.meshes) or len(uvs) != len(scene.meshes):
            raise ValueError(f"need one T0 texture and one UV set per mesh ({len(scene.meshes)}), "
                             f"got {len(t0_textures)} and {len(uvs)}")
        light = np.asarray(light_unit, dtype=np.float64)
        if light.shape != (k, 3):
            raise ValueError(f"light_unit must be ({k}, 3) for {bands} bands, got {light.shape}")
        self.scene = scene
        self.bands = int(bands)
        self.light = light
        self.tpfl = triple.tpfl_matrix(light)                               # (3, k, k), symmetric
        # Per mesh its frame R_q (None: world) and the light in it (module docs, "Frames").
        self.frames = [prim_rotation(f) for f in (frames or [None] * len(scene.meshes))]
        self._frame_light: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for g, f in enumerate(self.frames):
            if f is not None:
                lg = sh.rotation_matrix(f.T, bands) @ light
                self._frame_light[g] = (lg, triple.tpfl_matrix(lg))
        self.cosine_zonal = zonal.clamped_cosine_zonal(bands)
        self.textures = []
        for g, (tex, uv) in enumerate(zip(t0_textures, uvs)):
            mesh = scene.meshes[g]
            if tex is None:
                self.textures.append(None)
                continue
            tex = np.asarray(tex)
            if tex.ndim != 3 or tex.shape[2] != k:
                raise ValueError(f"T0 texture of {mesh.path} must be (R, R, {k}), got {tex.shape}")
            uv = np.asarray(uv, dtype=np.float64)
            if uv.shape != (len(mesh.face_vertex_indices), 2):
                raise ValueError(f"UVs of {mesh.path} must be ({len(mesh.face_vertex_indices)}, 2), "
                                 f"got {uv.shape}")
            self.textures.append((tex, uv))
        # A two-sided open mesh's back-face T0 (same UVs, k coefficients): what its back faces shade with.
        self.back_textures = [None if t is None or self.textures[g] is None else np.asarray(t)
                              for g, t in enumerate(back_textures or [None] * len(scene.meshes))]
        self._build_materials(scene, report)
        self._st = [self._mesh_st(mesh) for mesh in scene.meshes]

    def _build_materials(self, scene: Scene, report: Reporter) -> None:
        table = mattable.material_table(scene.materials, report,
                                    fallback="inter-reflections use its constant diffuseColor")
        self.table = table
        self.mat_albedo, self.mat_f0, self.mat_metallic = table.albedo, table.f0, table.metallic
        self.mat_texture = table.textures
        self.mat_colors = {i: m.color_primvar for i, m in enumerate(scene.materials or []) if m.color_primvar}
        self.mat_lobe = np.tile(zonal.cosine_power_zonal(0.0, self.bands), (len(table.metallic), 1))
        for i, mat in enumerate(scene.materials or []):
            self.mat_lobe[i] = brdf.lobe_zonal(mat, self.bands)

    def _mesh_st(self, mesh) -> dict[int, np.ndarray]:
        """Per textured material used by the mesh (any input), the (C, 2) st it samples with."""
        out = {}
        corners = len(mesh.face_vertex_indices)
        materials = self.scene.materials or []
        for mi in np.unique(mesh.face_material):
            if not self.table.textured(int(mi)):
                continue
            value = np.zeros((corners, 2))
            for name in (materials[int(mi)].st_primvar, "st"):
                pv = mesh.primvars.get(name)
                if pv is not None and pv.ndim == 2 and pv.shape[1] >= 2 and pv.shape[0] == corners:
                    value = np.asarray(pv[:, :2], dtype=np.float64)
                    break
            out[int(mi)] = value
        return out

    @property
    def emits(self) -> bool:
        """Whether any material emits (a constant or a texture): T1 tiles carry the emitted term."""
        return bool(np.any(self.table.emission != 0.0)) or any(
            "emissiveColor" in v for v in self.table.inputs.values())

    def emitted(self, geom: np.ndarray, prim: np.ndarray, bary_u: np.ndarray, bary_v: np.ndarray,
                ng: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """(H, 3) ``emissiveColor`` of hit points seen from the rays' origins (0 on one-sided backs)."""
        out = np.zeros((len(geom), 3))
        for g in np.unique(geom):
            sel = np.flatnonzero(geom == g)
            mesh = self.scene.meshes[int(g)]
            back = np.einsum("ij,ij->i", np.asarray(ng[sel], np.float64), np.asarray(dirs[sel], np.float64)) > 0.0
            live = sel if mesh.double_sided else sel[~back]
            if live.size == 0:
                continue
            tri = prim[live]
            corners = mesh.triangles[tri]
            mat = np.asarray(mesh.face_material, np.int64)[np.asarray(mesh.tri_face, np.int64)[tri]]
            value = self.table.emission[mat].copy()
            b = np.stack([1.0 - bary_u[live] - bary_v[live], bary_u[live], bary_v[live]], 1)[:, :, None]
            for mi, st in self._st[int(g)].items():
                here = mat == mi
                if here.any():
                    value[here] = self.table.values(mat[here], (b[here] * st[corners[here]]).sum(axis=1), "emission")
            out[live] = value
        return out

    def radiance(self, geom: np.ndarray, prim: np.ndarray, bary_u: np.ndarray, bary_v: np.ndarray,
                 ng: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Radiance L(q→p) of hit points towards the rays' origins, per unit light scale.

        Parameters
        ----------
        geom, prim : (H,) int
            Embree ``geomID`` (≥ 0) and ``primID`` of each hit.
        bary_u, bary_v : (H,) float
            Embree barycentrics of corners 1 and 2.
        ng : (H, 3) float
            Geometric normals ``e1×e2`` (any length).
        dirs : (H, 3) float
            Unit ray directions ω (from p towards q).

        Returns
        -------
        (H, 3) float64, ≥ 0
        """
        out = np.zeros((len(geom), 3))
        for g in np.unique(geom):
            sel = np.flatnonzero(geom == g)
            out[sel] = self._mesh_radiance(int(g), prim[sel], bary_u[sel], bary_v[sel], ng[sel], dirs[sel])
        return out

    def materials_at(self, g: int, prim: np.ndarray, bu: np.ndarray, bv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Albedo (h, 3) and metallic (h,) at hits on mesh ``g`` (triangles ``prim``, Embree barycentrics)."""
        mesh = self.scene.meshes[g]
        corners = mesh.triangles[prim]
        b = np.stack([1.0 - bu - bv, bu, bv], axis=1).astype(np.float64)[:, :, None]
        mat = np.asarray(mesh.face_material, np.int64)[np.asarray(mesh.tri_face, np.int64)[prim]]
        return self._materials(mesh, g, mat, corners, b)

    def _materials(self, mesh, g, mat, corners, b) -> tuple[np.ndarray, np.ndarray]:
        albedo, metallic = self.mat_albedo[mat], self.mat_metallic[mat].copy()
        for mi, st in self._st[g].items():
            sel = mat == mi
            if sel.any():
                at = (b[sel] * st[corners[sel]]).sum(axis=1)
                albedo[sel] = self.table.values(mat[sel], at, "albedo")
                metallic[sel] = self.table.values(mat[sel], at, "metallic")
        for mi, name in self.mat_colors.items():      # diffuseColor from a primvar reader, per corner
            sel, colors = mat == mi, mesh.primvars.get(name)
            if sel.any() and colors is not None and colors.shape[1] == 3:
                albedo[sel] = (b[sel] * np.asarray(colors, np.float64)[corners[sel]]).sum(axis=1)
        return albedo, metallic

    def packed(self):
        """The arrays of the compiled hit path (:class:`prtusd.bake.hitkernels.PackedSurfaces`), built once."""
        with _PACK_LOCK:
            if getattr(self, "_packed", None) is None:
                self._packed = hitkernels.PackedSurfaces(self)
            return self._packed

    def _mesh_radiance(self, g, prim, bu, bv, ng, dirs) -> np.ndarray:
        mesh = self.scene.meshes[g]
        ng = np.asarray(ng, dtype=np.float64)
        dirs = np.asarray(dirs, dtype=np.float64)
        out = np.zeros((len(prim), 3))
        back = np.einsum("ij,ij->i", ng, dirs) > 0.0
        live = np.flatnonzero(~back) if not mesh.double_sided else np.arange(len(prim))
        if live.size == 0:
            return out
        prim, ng, dirs, back = prim[live], ng[live], dirs[live], back[live]
        corners = mesh.triangles[prim]                                   # (h, 3)
        b = np.stack([1.0 - bu[live] - bv[live], bu[live], bv[live]], axis=1).astype(np.float64)[:, :, None]
        ng_unit = unit(ng, np.array([0.0, 0.0, 1.0]))
        n = unit((b * mesh.normals[corners].astype(np.float64)).sum(axis=1), ng_unit)
        n[back] *= -1.0                                                  # double-sided backs only
        frame = self.frames[g]
        to_local = (lambda d: d) if frame is None else (lambda d: d @ frame)   # Rᵀd per row
        light, tpfl = self._frame_light.get(g, (self.light, self.tpfl))
        entry = self.textures[g]
        if entry is None:
            t0 = zonal.rotate_zonal(self.cosine_zonal, to_local(n))
        else:
            tex, uv = entry
            at = (b * uv[corners]).sum(axis=1)
            t0 = sample_st(tex, at)
            if self.back_textures[g] is not None and back.any():      # back faces: the back-face T0
                t0[back] = sample_st(self.back_textures[g], at[back])
        mat = np.asarray(mesh.face_material, np.int64)[np.asarray(mesh.tri_face, np.int64)[prim]]
        albedo, metallic = self._materials(mesh, g, mat, corners, b)
        w_o = -dirs
        metallic = metallic[:, None]
        f0 = (1.0 - metallic) * self.mat_f0[mat] + metallic * albedo
        F = brdf.schlick(f0, np.einsum("ij,ij->i", n, w_o))              # (h, 3)
        diffuse = (1.0 - metallic) * (1.0 - F) * albedo / math.pi * (t0 @ light)
        rho = zonal.rotate_zonal(self.mat_lobe[mat], to_local(brdf.reflect(w_o, n)))  # (h, k)
        glossy = np.stack([np.einsum("ij,ij->i", rho @ tpfl[c], t0) for c in range(3)], axis=1)
        out[live] = np.maximum(diffuse + F * glossy, 0.0)
        return out


# ----------------------------------------------------------------- the kernel

def interreflection_tile(tracer: Tracer, surfaces: SecondarySurfaces, positions: np.ndarray,
                         geo_normals: np.ndarray, normals: np.ndarray, texels: np.ndarray, samples: int,
                         seed: int, prim_key: int, *, frame: np.ndarray | None = None,
                         epsilon: float | None = None, kernels: str | None = None) -> np.ndarray:
    """T1 for a run of texels (module docs: estimator, back faces, units, frames).

    Parameters
    ----------
    tracer : Tracer
        Built on ``surfaces.scene``.
    surfaces : SecondarySurfaces
        The scene's T0 textures, materials and unit light.
    positions : (t, 3) float64
        World positions of the texels' surface points.
    geo_normals, normals : (t, 3)
        Geometric and shading normals of p (unit; the rays are about ``normals``).
    texels : (t,) int64
        Texel indices (row-major), the RNG counter: the same as T0's.
    samples : int
        Rays per texel, N.
    seed, prim_key : int
        As T0's (the prim's content key).
    frame, epsilon : optional
        As T0's: the prim's own frame R (None: world) and ray offset.
    kernels : {"numba", "numpy"}, optional
        :func:`prtusd.bake.kernels.backend`: the compiled hit path (:mod:`prtusd.bake.hitkernels`)
        or the numpy oracle; a subclass that overrides :meth:`SecondarySurfaces.radiance` takes numpy.

    Returns
    -------
    (t, k, 3) float32, or (t, k + 1, 3) where ``surfaces.emits``
        ``T1[t, i, c]``, per unit light scale; the last row the emitted term E (module docs).
    """
    bands = surfaces.bands
    k = bands * bands
    t = len(texels)
    emits = surfaces.emits
    out = np.zeros((t, k + emits, 3))
    if t == 0 or samples <= 0:
        return out.astype(np.float32)
    # The compiled hit path shades front-face T0 without emission; emitters and back-face T0s take numpy's.
    if kernels_mod.backend(kernels) == "numba" and type(surfaces).radiance is SecondarySurfaces.radiance and \
            not emits and all(b is None for b in surfaces.back_textures):
        return _compiled_tile(tracer, surfaces, positions, geo_normals, normals, texels, samples, seed, prim_key,
                              frame, epsilon)
    n_all = unit(np.asarray(normals, dtype=np.float64))
    origins_all = tracer.offset(positions, geo_normals, n_all, epsilon=epsilon)
    frame = prim_rotation(frame)
    n_local_all = n_all if frame is None else n_all @ frame
    texels = np.asarray(texels, dtype=np.int64)
    step = max(1, RAYS_PER_BLOCK // samples)
    for t0 in range(0, t, step):
        blk = slice(t0, min(t, t0 + step))
        local = sampling.texel_directions(samples, seed, prim_key, texels[blk], n_local_all[blk]).reshape(-1, 3)
        dirs = local if frame is None else (local.astype(np.float64) @ frame.T).astype(np.float32)
        origins = np.repeat(origins_all[blk], samples, axis=0)
        hits = tracer.intersect(origins, dirs)
        hit = np.flatnonzero(np.asarray(hits["geomID"]) >= 0)
        if hit.size == 0:
            continue
        d = unit(dirs[hit].astype(np.float64))
        d_local = d if frame is None else unit(local[hit].astype(np.float64))
        at = (np.asarray(hits["geomID"])[hit], np.asarray(hits["primID"])[hit], np.asarray(hits["u"])[hit],
              np.asarray(hits["v"])[hit], np.asarray(hits["Ng"])[hit], d)
        radiance = surfaces.radiance(*at)
        if emits:
            le = surfaces.emitted(*at)
            glow = np.flatnonzero(np.any(le != 0.0, axis=1))
            if glow.size:
                owner = hit[glow] // samples
                np.add.at(out[:, k], t0 + owner, (math.pi / samples) * Y00 * le[glow])
        lit = np.flatnonzero(np.any(radiance != 0.0, axis=1))
        if lit.size == 0:
            continue
        y = sh.eval_basis(d_local[lit], bands)                                  # (h, k), prim frame
        terms = y[:, :, None] * radiance[lit][:, None, :]                       # (h, k, 3)
        owner = hit[lit] // samples                                            # sorted
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        out[t0 + owner[starts], :k] += (math.pi / samples) * np.add.reduceat(terms, starts, axis=0)
    return out.astype(np.float32)


def _compiled_tile(tracer, surfaces, positions, geo_normals, normals, texels, samples, seed, prim_key, frame,
                   epsilon) -> np.ndarray:
    """:func:`interreflection_tile` on the compiled kernels: T0's ray fill, closest hits, :func:`shade_hits`."""
    bands = surfaces.bands
    t, k = len(texels), bands * bands
    frame = prim_rotation(frame)
    rotation = np.eye(3) if frame is None else frame
    tables = kernels_mod.cached_tables(bands)
    pack = surfaces.packed()
    f64 = (lambda a: np.ascontiguousarray(a, dtype=np.float64))
    origins, local = np.empty((t, 3), np.float32), np.empty((t, 3))
    kernels_mod.prepare(f64(positions), f64(geo_normals), f64(normals), rotation,
                        float(tracer.epsilon if epsilon is None else epsilon), np.ones(k), bands, *tables,
                        origins, local, np.empty((t, k)))
    texels = np.ascontiguousarray(texels, dtype=np.int64)
    base1, base2 = kernels_mod.stream_bases(seed, prim_key)
    u0, cphi, sphi = sampling.base_pattern(samples)
    out = np.zeros((t, k, 3))
    step = max(1, BATCH_RAYS // max(samples, 1))
    for start in range(0, t, step):
        rows = np.arange(start, min(t, start + step), dtype=np.int64)
        org, dirs, world = kernels_mod.ray_buffers(len(rows) * samples)
        kernels_mod.fill_rays(origins, local, texels, rows, base1, base2, u0, cphi, sphi,
                              rotation, frame is not None, org, dirs, world)
        traced = dirs if frame is None else world
        hits = tracer.intersect(org, traced)
        geom, prim = np.asarray(hits["geomID"]), np.asarray(hits["primID"])
        bu, bv = np.asarray(hits["u"]), np.asarray(hits["v"])
        if pack.special_meshes:
            override, h_albedo, h_metallic = pack.hit_materials(geom, prim, bu, bv)
        else:
            override, h_albedo, h_metallic = _no_override(len(geom))
        hitkernels.shade_hits(geom, prim, bu, bv, np.asarray(hits["Ng"]), traced, dirs, samples, rows,
                              pack.tri_off, pack.corner_off, pack.tris, pack.normals, pack.uvs, pack.tri_mat,
                              pack.textures, pack.tex_off, pack.tex_h, pack.tex_w, pack.has_tex, pack.lights, pack.tpfl, pack.frames, pack.has_frame,
                              pack.double, pack.albedo, pack.f0, pack.metallic, pack.lobe, pack.cosine,
                              override, h_albedo, h_metallic, frame is not None, bands, *tables, out)
    return out.astype(np.float32)


def _no_override(n: int):
    return np.zeros(n, np.bool_), np.zeros((1, 3)), np.zeros(1)


def bake_interreflection(tracer: Tracer, surfaces: SecondarySurfaces, gbuf, settings, prim_key: int, pool,
                         report: Reporter) -> tuple[np.ndarray, int]:
    """T1 texture (R, R, k, 3) float32 for one mesh's G-buffer (not dilated).

    The counterpart of :func:`prtusd.bake.transfer.transfer_tile`: the same fixed tiles
    of :data:`prtusd.bake.settings.TILE_TEXELS` covered texels, the same rays.

    Parameters
    ----------
    tracer : Tracer
    surfaces : SecondarySurfaces
    gbuf : prtusd.geometry.gbuffer.GBuffer
    settings : prtusd.bake.BakeSettings
        ``samples``, ``bands`` (must equal ``surfaces.bands``) and ``seed``.
    prim_key : int
    pool : concurrent.futures.Executor
    report : Reporter
        ``advance(texels, rays=…)`` per tile.

    Returns
    -------
    texture : (R, R, k, 3) float32
    rays : int
    """
    if settings.bands != surfaces.bands:
        raise ValueError(f"settings ask for {settings.bands} bands, the surfaces hold {surfaces.bands}")
    res, k = gbuf.mask.shape[0], settings.bands ** 2
    flat = np.flatnonzero(gbuf.mask.ravel())
    pos = gbuf.position.reshape(-1, 3)[flat]
    nrm = gbuf.normal.reshape(-1, 3)[flat]
    geo = gbuf.geo_normal.reshape(-1, 3)[flat]
    out = np.zeros((res * res, k, 3), dtype=np.float32)

    def work(start: int) -> tuple[int, np.ndarray]:
        sl = slice(start, start + TILE_TEXELS)
        return start, interreflection_tile(tracer, surfaces, pos[sl], geo[sl], nrm[sl],
                                           flat[sl].astype(np.int64), settings.samples, settings.seed, prim_key)

    for start, coeffs in pool.map(work, range(0, len(flat), TILE_TEXELS)):
        out[flat[start:start + len(coeffs)]] = coeffs
        report.advance(len(coeffs), rays=len(coeffs) * settings.samples)
    return out.reshape(res, res, k, 3), len(flat) * settings.samples
