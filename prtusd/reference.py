r"""Monte Carlo ground truth of a stage: the same scene, camera and materials as PRT.

``prtusd reference`` renders what PRT approximates, with Embree
(:mod:`prtusd.raytrace`) on the same triangles, the material model of
:mod:`prtusd.brdf` and the dome of :mod:`prtusd.envmap`, so that
``render − reference`` measures PRT's own error: the SH band limit, transfer
noise and texture resolution.

What a pixel holds
------------------
- **Camera**: the rasterizer's (:mod:`prtusd.render.camera`): the same
  camera choice (:func:`prtusd.render.sceneindex.choose_camera`), image size
  and ``proj @ view``. A sample at image position (x, y) (pixels from the
  top-left corner) has NDC ``(2x/W − 1, 1 − 2y/H)``; its ray runs from the
  unprojected near-plane point to the far-plane point, so near and far
  clipping match the rasterizer (a closest hit beyond the far plane is a
  miss).
- **Pixel filter**: a box over the pixel (the rasterizer resolves MSAA with
  a box): ``spp`` positions per pixel from a 2-D Hammersley set with a
  per-pixel Cranley–Patterson rotation (stratified,
  :func:`prtusd.sampling.texel_points`), equally weighted.
- **Background**: a sample whose ray escapes shows the dome in the direction
  through the *pixel centre*, fetched bilinearly
  (:meth:`prtusd.envmap.Environment.background`), exactly as
  ``glsl/resolve.frag`` does for its background samples
  (``background="black"``: 0, the renderer's ``background`` setting).
- **Surfaces**: closest hit ``(u, v)`` (Embree's barycentrics of corners 1
  and 2 of ``mesh.triangles``); position ``(1−u−v)p0 + u p1 + v p2`` in
  float64; shading normal the normalized interpolated corner normal (the
  rasterizer's ``normalize(v_normal)``), flipped on the back of
  ``doubleSided`` meshes only (as the rasterizer flips it there); albedo the
  material's ``diffuseColor`` or its texture at the interpolated ``st``
  (:func:`prtusd.brdf.sample_albedo`); ``F = Schlick(F0, n·v)`` with ``v``
  toward the camera.
- **Direct lighting** ``Lo = ∫ L(ω) V(ω) f(ω) max(0, n·ω) dω``, ``f`` of
  :class:`prtusd.brdf.PointBRDF` (no cosine in ``f``: the cosine is T's),
  ``L`` the piecewise-constant dome PRT projects. Per path one
  environment sample (:meth:`~prtusd.envmap.Environment.sample`) and one
  BRDF sample (the cosine / lobe mixture of :class:`~prtusd.brdf.PointBRDF`)
  combined by multiple importance sampling, the power heuristic (β = 2) by
  default or the balance heuristic; each with a shadow ray from
  :meth:`prtusd.raytrace.Tracer.offset` (the bake's offsets).
- **Material model** ``model="diffuse"`` shades every material as
  Lambertian ``albedo/π`` (no Fresnel, no lobe): the reference of
  ``prtusd render --method diffuse``.
- **One bounce** (``bounces=1``): the BRDF sample's ray, when it hits a
  surface q, adds ``f_p(ω) max(0, n_p·ω) L_q(−ω) / pdf(ω)`` where
  ``L_q(−ω)`` is q's **direct** lighting only (q's material, ``v = −ω``,
  the same estimator as above): light → q → p → eye, exactly the path
  set PRT's T1 models (DESIGN.md "inter-reflection T1"), and nothing more.
  Rays that escape add nothing to this term (the dome is already in the
  direct term). The back of a one-sided (not ``doubleSided``) surface
  reflects nothing toward p (it is the inside of the object).

Determinism: every random number is a counter-based hash of ``(seed,
pixel, sample, dimension)`` (:func:`prtusd.sampling.hash_key`), so sample s
of a pixel draws the same directions whatever ``spp`` is (its pixel
position comes from the ``spp``-point pattern and does change); tiles of
:data:`TILE` × :data:`TILE` pixels and their batches are fixed, so the image
does not depend on ``jobs``. Embree releases the GIL, so tiles run on a
thread pool.

The per-pixel **standard error** (:attr:`ReferenceImage.stderr`) is the
samples' spread, ``√(s²/spp)``; stratified pixel positions make it an
upper bound.

References
----------
- E. Veach, L. Guibas, "Optimally Combining Sampling Techniques for Monte
  Carlo Rendering", SIGGRAPH 1995 (balance and power heuristics).
- M. Pharr, W. Jakob, G. Humphreys, *Physically Based Rendering*, 4th ed.,
  §13.4 (direct lighting with MIS), §8.6 (stratified/padded samples).
"""

from __future__ import annotations

import os
import threading
import time as _time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from . import brdf as brdf_mod
from .envmap import Environment
from .errors import PrtError
from .progress import Reporter, ensure
from .raytrace import Tracer
from .sampling import hash_key, string_key, texel_points, to_unit
from .scene import Scene

__all__ = ["DEFAULT_SPP", "TILE", "ReferenceSettings", "ReferenceImage", "render", "render_reference"]

#: Samples per pixel of ``prtusd reference`` by default.
DEFAULT_SPP = 64
#: Pixels per tile side (fixed: results never depend on it or on ``jobs``).
TILE = 16
#: Paths traced together in one vectorized batch (bounds memory, not results).
BATCH_PATHS = 16384
#: Multiple-importance-sampling heuristics.
HEURISTICS = ("power", "balance")
#: Material models: ``full`` is DESIGN.md's shading (what TP/TPFL render);
#: ``diffuse`` shades every material as Lambertian ``albedo/π`` (no Fresnel,
#: no lobe), what ``prtusd render --method diffuse`` renders.
MODELS = ("full", "diffuse")
BACKGROUNDS = ("dome", "black")

_KEY_PIXEL = string_key("prtusd.reference.pixel")
_KEY_PATH = string_key("prtusd.reference.path")
#: A path's key is ``pixel << _SAMPLE_BITS | sample``: sample s of pixel p draws the
#: same numbers whatever ``spp`` is (``spp`` ≤ 2^24, pixels < 2^40).
_SAMPLE_BITS = 24
MAX_SPP = 1 << _SAMPLE_BITS
# Hash streams of the random dimensions (3 uniforms each).
_ENV_P, _BRDF_P, _ENV_Q, _BRDF_Q = 10, 20, 30, 40


@dataclass
class ReferenceSettings:
    """What ``prtusd reference`` asks for.

    Attributes
    ----------
    width, height : int or None
        Image size as ``prtusd render``: one alone gives the other from the
        camera's aspect; neither gives width 960.
    camera : str or None
        Camera prim path; None: the primary camera, else the first, else a
        framing camera (the rasterizer's choice).
    spp : int
        Samples (paths) per pixel.
    bounces : {0, 1}
        0: direct lighting; 1: plus exactly one bounce (module docs).
    seed : int
    jobs : int
        Worker threads; 0 uses every core. The image does not depend on it.
    time : float or None
        Time code; None is the stage's default time.
    background : {"dome", "black"}
    heuristic : {"power", "balance"}
    model : {"full", "diffuse"}
        ``diffuse``: every material as Lambertian albedo/π (:data:`MODELS`).
    """

    width: int | None = None
    height: int | None = None
    camera: str | None = None
    spp: int = DEFAULT_SPP
    bounces: int = 0
    seed: int = 0
    jobs: int = 0
    time: float | None = None
    background: str = "dome"
    heuristic: str = "power"
    model: str = "full"

    def validate(self) -> None:
        """PrtError on a value no reference render can use."""
        if int(self.spp) != self.spp or not 1 <= self.spp <= MAX_SPP:
            raise PrtError(f"--spp must be an integer from 1 to {MAX_SPP}, got {self.spp}")
        if self.bounces not in (0, 1):
            raise PrtError(f"--bounces must be 0 or 1, got {self.bounces}")
        if self.background not in BACKGROUNDS:
            raise PrtError(f"unknown background {self.background!r}; choose {', '.join(BACKGROUNDS)}")
        if self.heuristic not in HEURISTICS:
            raise PrtError(f"unknown MIS heuristic {self.heuristic!r}; choose {', '.join(HEURISTICS)}")
        if self.model not in MODELS:
            raise PrtError(f"unknown material model {self.model!r}; choose {', '.join(MODELS)}")
        if self.jobs < 0:
            raise PrtError(f"--jobs must be 0 (every core) or more, got {self.jobs}")

    def workers(self) -> int:
        return self.jobs if self.jobs > 0 else (os.cpu_count() or 1)


@dataclass
class ReferenceImage:
    """A reference frame and its statistics.

    Attributes
    ----------
    color : (H, W, 3) float32
        Linear radiance, row 0 = top.
    alpha : (H, W) float32
        Share of the pixel's samples that hit geometry.
    stderr : (H, W, 3) float32
        Standard error of each pixel's mean (0 when ``spp`` is 1).
    camera : str
        Camera path (``"<framing>"`` for the framing camera).
    spp : int
    rays : int
        Rays traced (primary, shadow and bounce).
    seconds : float
        Wall time of the tracing (scene reading excluded).
    """

    color: np.ndarray
    alpha: np.ndarray
    stderr: np.ndarray
    camera: str
    spp: int
    rays: int
    seconds: float

    @property
    def samples_per_second(self) -> float:
        h, w = self.alpha.shape
        return h * w * self.spp / max(self.seconds, 1e-12)


@dataclass
class _Surface:
    """Shading points: geometry, ray origins and the BRDF."""

    geo_normal: np.ndarray     # (N, 3) unit, on the shading normal's side after a double-sided flip
    origin: np.ndarray         # (N, 3) float32 ray origins (Tracer.offset)
    brdf: brdf_mod.PointBRDF
    backface: np.ndarray       # (N,) bool: the back of a one-sided surface faces the ray's origin


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300)


class _Integrator:
    """Scene tables, the tracer and the estimators of one reference render."""

    def __init__(self, scene: Scene, settings: ReferenceSettings, report: Reporter) -> None:
        self.settings = settings
        self.tracer = Tracer(scene)
        self.env = Environment(scene.dome)
        self.seed = int(settings.seed)
        self.rays = 0
        self._rays_lock = threading.Lock()
        self._build_materials(scene, report)
        self._build_triangles(scene)

    # ------------------------------------------------------------- tables

    def _build_materials(self, scene: Scene, report: Reporter) -> None:
        table = brdf_mod.material_table(scene.materials, report)
        self.mat_albedo, self.mat_f0, self.mat_metallic = table.albedo, table.f0, table.metallic
        self.mat_texture = table.textures
        self.mat_exponent = np.zeros(len(table.metallic))
        for i, mat in enumerate(scene.materials or []):
            self.mat_exponent[i] = brdf_mod.lobe_exponent(mat)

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
        self.tri_ng = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
        self.tri_mat = np.concatenate(mat)
        self.tri_double = np.concatenate(dbl)
        self.tri_st = np.concatenate(st) if st else None

    # ------------------------------------------------------------- helpers

    def uniforms(self, sid: np.ndarray, stream: int, dims: int) -> np.ndarray:
        """(N, dims) uniforms of the paths ``sid`` for hash streams ``stream …``."""
        return np.stack([to_unit(hash_key(self.seed, _KEY_PATH, sid, stream + d)) for d in range(dims)], axis=1)

    def mis(self, p_this: np.ndarray, p_other: np.ndarray) -> np.ndarray:
        """MIS weight of a sample drawn with pdf ``p_this`` (> 0)."""
        ratio = p_other / p_this
        if self.settings.heuristic == "power":
            return 1.0 / (1.0 + ratio * ratio)
        return 1.0 / (1.0 + ratio)

    def count(self, n: int) -> None:
        with self._rays_lock:
            self.rays += n

    def occluded(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        self.count(len(dirs))
        return self.tracer.occluded(origins, dirs.astype(np.float32))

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
        length = np.linalg.norm(ns, axis=1, keepdims=True)
        ns = np.where(length > 0, ns / np.where(length > 0, length, 1.0), ng)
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
                albedo[sel] = brdf_mod.sample_albedo(texels, tex, st)
        if self.settings.model == "diffuse":
            point = brdf_mod.PointBRDF(normal=ns, reflected=brdf_mod.reflect(-dirs, ns), kd=albedo,
                                       ks=np.zeros_like(albedo), exponent=self.mat_exponent[mat])
        else:
            point = brdf_mod.PointBRDF.at(ns, -dirs, albedo, self.mat_f0[mat], self.mat_metallic[mat],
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
        # Environment sampling.
        d_e, p_e, L_e = self.env.sample(self.uniforms(sid, env_stream, 3))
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
            L_b = self.env.radiance(d_b[sel])
            w = self.mis(p_b[sel], self.env.pdf(d_b[sel]))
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
        lo, bounce = self.direct(surf, sid, _ENV_P, _BRDF_P, keep_brdf_hits=one_bounce)
        if bounce is not None:
            idx, weight, dirs, hits = bounce
            hit = hits["geomID"] >= 0
            if hit.any():
                q = self.surface(hits, hit, dirs[hit])
                lq, _ = self.direct(q, sid[idx[hit]], _ENV_Q, _BRDF_Q)
                lq[q.backface] = 0.0
                lo[idx[hit]] += weight[hit] * lq
        return lo


class _Camera:
    """Primary rays of the rasterizer's camera (module docs)."""

    def __init__(self, view) -> None:
        self.width, self.height = view.width, view.height
        self.inv_view_proj = np.linalg.inv(view.view_proj)

    def rays(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays through image positions (pixels from the top-left).

        Returns origins (N, 3) float32 on the near plane, unit directions
        (N, 3) float64 and the distances (N,) to the far plane.
        """
        ndc_x = 2.0 * x / self.width - 1.0
        ndc_y = 1.0 - 2.0 * y / self.height
        ones = np.ones_like(ndc_x)
        near = np.stack([ndc_x, ndc_y, -ones, ones], axis=1) @ self.inv_view_proj.T
        far = np.stack([ndc_x, ndc_y, ones, ones], axis=1) @ self.inv_view_proj.T
        a = near[:, :3] / near[:, 3:]
        b = far[:, :3] / far[:, 3:]
        d = b - a
        length = np.linalg.norm(d, axis=1)
        return a.astype(np.float32), d / length[:, None], length


def _render_tile(integ: _Integrator, camera: _Camera, env_bg: bool, tile: tuple[int, int, int, int]):
    """Radiance sums of one tile: (sum, sum of squares, hits) per pixel, row-major."""
    r0, r1, c0, c1 = tile
    spp = integ.settings.spp
    rows, cols = np.mgrid[r0:r1, c0:c1]
    rows, cols = rows.ravel(), cols.ravel()
    pix = (rows * camera.width + cols).astype(np.uint64)
    sub = texel_points(spp, integ.seed, _KEY_PIXEL, pix)              # (P, spp, 2)
    if env_bg:
        _o, d_centre, _l = camera.rays(cols + 0.5, rows + 0.5)
        bg = integ.env.background(d_centre)                            # (P, 3)
    else:
        bg = np.zeros((len(pix), 3))
    total = np.zeros((len(pix), 3))
    total_sq = np.zeros((len(pix), 3))
    covered = np.zeros(len(pix))
    step = max(1, BATCH_PATHS // len(pix))
    for s0 in range(0, spp, step):
        s1 = min(spp, s0 + step)
        ns = s1 - s0
        sid = ((pix[:, None] << np.uint64(_SAMPLE_BITS)) | np.arange(s0, s1, dtype=np.uint64)[None, :]).ravel()
        x = (cols[:, None] + sub[:, s0:s1, 0]).ravel()
        y = (rows[:, None] + sub[:, s0:s1, 1]).ravel()
        origins, dirs, far = camera.rays(x, y)
        hits = integ.intersect(origins, dirs)
        hit = (hits["geomID"] >= 0) & (hits["tfar"].astype(np.float64) <= far)
        value = np.repeat(bg, ns, axis=0)
        if hit.any():
            surf = integ.surface(hits, hit, dirs[hit])
            value[hit] = integ.shade(surf, sid[hit])
        value = value.reshape(len(pix), ns, 3)
        total += value.sum(axis=1)
        total_sq += (value * value).sum(axis=1)
        covered += hit.reshape(len(pix), ns).sum(axis=1)
    return total, total_sq, covered


def _tiles(width: int, height: int) -> list[tuple[int, int, int, int]]:
    return [(r, min(r + TILE, height), c, min(c + TILE, width))
            for r in range(0, height, TILE) for c in range(0, width, TILE)]


def render(stage, settings: ReferenceSettings, report: Reporter | None = None) -> ReferenceImage:
    """Render a reference frame of ``stage``.

    Parameters
    ----------
    stage : Usd.Stage or path
    settings : ReferenceSettings
    report : Reporter, optional
        One phase ``"reference"`` counted in tiles, with a ``rays`` figure.

    Returns
    -------
    ReferenceImage
    """
    from pxr import Usd

    from .render.camera import image_size, view_setup
    from .render.sceneindex import choose_camera
    from .scene import open_stage, read_scene

    settings.validate()
    report = ensure(report)
    stage = stage if isinstance(stage, Usd.Stage) else open_stage(stage)
    scene = read_scene(stage, time=settings.time, report=report)
    aspect = settings.width / settings.height if settings.width and settings.height else None
    cam = choose_camera(stage, scene, settings.camera, aspect)
    width, height = image_size(cam, settings.width, settings.height)
    view = view_setup(cam, width, height)
    camera = _Camera(view)
    integ = _Integrator(scene, settings, report)
    env_bg = settings.background == "dome"

    tiles = _tiles(width, height)
    sums = np.zeros((height, width, 3))
    sums_sq = np.zeros((height, width, 3))
    covered = np.zeros((height, width))
    t0 = _time.perf_counter()
    report.begin("reference", len(tiles), "tiles")
    with ThreadPoolExecutor(settings.workers()) as pool:
        futures = {pool.submit(_render_tile, integ, camera, env_bg, t): t for t in tiles}
        rays_before = 0
        for fut in as_completed(futures):
            r0, r1, c0, c1 = futures[fut]
            total, total_sq, cov = fut.result()
            shape = (r1 - r0, c1 - c0)
            sums[r0:r1, c0:c1] = total.reshape(shape + (3,))
            sums_sq[r0:r1, c0:c1] = total_sq.reshape(shape + (3,))
            covered[r0:r1, c0:c1] = cov.reshape(shape)
            rays_now = integ.rays
            report.advance(1, rays=float(rays_now - rays_before))
            rays_before = rays_now
    report.end()
    seconds = _time.perf_counter() - t0
    spp = settings.spp
    mean = sums / spp
    if spp > 1:
        var = np.maximum(sums_sq - spp * mean * mean, 0.0) / (spp - 1)
        stderr = np.sqrt(var / spp)
    else:
        stderr = np.zeros_like(mean)
    return ReferenceImage(color=mean.astype(np.float32), alpha=(covered / spp).astype(np.float32),
                          stderr=stderr.astype(np.float32), camera=view.path, spp=spp,
                          rays=int(integ.rays), seconds=seconds)


def render_reference(stage_path, *, camera: str | None = None, width: int | None = None,
                     height: int | None = None, spp: int = DEFAULT_SPP, bounces: int = 0, seed: int = 0,
                     jobs: int = 0, time: float | None = None, report: Reporter | None = None) -> np.ndarray:
    """Monte Carlo reference image of a stage (see the module docs).

    Parameters
    ----------
    stage_path : path or Usd.Stage
    camera : str, optional
        Camera prim path (default: the rasterizer's choice).
    width, height : int, optional
        Image size (one alone: the other from the camera's aspect).
    spp : int
        Paths per pixel.
    bounces : {0, 1}
    seed : int
    jobs : int
        Threads; 0 every core. The image does not depend on it.
    time : float, optional
        Time code (default: the stage's default time).
    report : Reporter, optional

    Returns
    -------
    (H, W, 3) float32
        Linear radiance, row 0 = top.
    """
    settings = ReferenceSettings(width=width, height=height, camera=camera, spp=spp, bounces=bounces,
                                 seed=seed, jobs=jobs, time=time)
    return render(stage_path, settings, report).color
