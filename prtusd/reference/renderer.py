r"""Monte Carlo ground truth of a stage: the same scene, camera and materials as PRT.

``prtusd reference`` renders what PRT approximates, with Embree
(:mod:`prtusd.geometry.raytrace`) on the same triangles, UsdPreviewSurface's GGX
specular (:mod:`prtusd.shmath.ggx`, the default ``lobe="ggx"``; ``lobe="phong"``: the
cosⁿ lobe of :mod:`prtusd.shmath.brdf` that TP/TPFL render) and the dome of
:mod:`prtusd.reference.environment`, so that ``render − reference`` measures
PRT's error: the SH band limit, transfer noise and texture resolution, and,
against the GGX reference, the glossy lobe's approximation.

What a pixel holds
------------------
- **Camera**: the rasterizer's (:mod:`prtusd.usd.camera`): the same
  camera choice (:func:`prtusd.usd.camera.choose_camera`, the stage's
  ``UsdRender.Settings`` camera and resolution when no flag overrides them,
  :func:`prtusd.usd.rendersettings.view_request`), image size
  and ``proj @ view``. A sample at image position (x, y) (pixels from the
  top-left corner) has NDC ``(2x/W − 1, 1 − 2y/H)``; its ray runs from the
  unprojected near-plane point to the far-plane point, so near and far
  clipping match the rasterizer (a closest hit beyond the far plane is a
  miss).
- **Pixel filter**: a box over the pixel (the rasterizer resolves MSAA with
  a box): ``spp`` positions per pixel from a 2-D Hammersley set with a
  per-pixel Cranley–Patterson rotation (stratified,
  :func:`prtusd.shmath.sampling.texel_points`), equally weighted.
- **Background**: a sample whose ray escapes shows the dome in the direction
  through the *pixel centre*, fetched bilinearly
  (:meth:`prtusd.reference.environment.Environment.background`), exactly as
  ``glsl/dome.frag`` does for its background samples
  (``background="black"`` or ``"transparent"``: 0, the renderer's
  ``background`` setting). Files (:meth:`ReferenceImage.file_image`) are
  RGB, opaque, with ``dome`` and ``black``; RGBA with ``transparent``,
  alpha the coverage and colour the geometry's alone (premultiplied), as
  :func:`prtusd.store.images.file_color` writes the rasterizer's.
- **Surfaces, direct light, one bounce**: :class:`prtusd.reference.integrator.Integrator`
  shades a camera ray's closest hit as the rasterizer does (interpolated
  shading normal flipped on the back of ``doubleSided`` meshes only, albedo
  or its texture at ``st``, ``F = Schlick(F0, n·v)`` with ``v`` toward the
  camera), lights it with the piecewise-constant dome PRT projects by
  multiple importance sampling of the dome and the BRDF, and with
  ``bounces=1`` adds q's direct light along the BRDF sample's ray: exactly
  the path set PRT's T1 models. ``model="diffuse"`` shades every material
  as Lambertian ``albedo/π``, the reference of ``prtusd render --method
  diffuse``.

Determinism: every random number is a counter-based hash of ``(seed,
pixel, sample, dimension)`` (:func:`prtusd.shmath.sampling.hash_key`), so sample s
of a pixel draws the same directions whatever ``spp`` is (its pixel
position comes from the ``spp``-point pattern and does change); tiles of
:data:`~prtusd.reference.settings.TILE` × :data:`~prtusd.reference.settings.TILE`
pixels and their batches are fixed, so the image does not depend on
``jobs``. Embree releases the GIL, so tiles run on a thread pool.
:func:`render` takes a :class:`~prtusd.reference.settings.ReferenceSettings`
and returns a :class:`ReferenceImage`; :func:`render_reference` is the
keyword front door that returns the colour alone.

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

import time as _time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from pxr import Usd

from prtusd.core.progress import Reporter, ensure
from prtusd.reference.integrator import Integrator
from prtusd.reference.settings import (
    BATCH_PATHS,
    DEFAULT_SPP,
    PIXEL_KEY,
    SAMPLE_BITS,
    TILE,
    ReferenceSettings,
)
from prtusd.shmath.sampling import texel_points
from prtusd.shmath.vec import unit
from prtusd.store.images import file_color
from prtusd.usd.camera import choose_camera, image_size, view_setup
from prtusd.usd.rendersettings import view_request
from prtusd.usd.stage import open_stage, read_scene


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
    background : {"dome", "black", "transparent"}
        What was drawn behind the geometry.
    """

    color: np.ndarray
    alpha: np.ndarray
    stderr: np.ndarray
    camera: str
    spp: int
    rays: int
    seconds: float
    background: str = "dome"

    def file_image(self) -> np.ndarray:
        """What a file stores: RGB (opaque) for ``dome``/``black``, RGBA with coverage for ``transparent``."""
        if self.background != "transparent":
            return self.color
        return file_color(np.dstack([self.color, self.alpha]), self.background)

    @property
    def samples_per_second(self) -> float:
        h, w = self.alpha.shape
        return h * w * self.spp / max(self.seconds, 1e-12)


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
        return a.astype(np.float32), unit(d), np.linalg.norm(d, axis=1)


def _render_tile(integ: Integrator, camera: _Camera, env_bg: bool, tile: tuple[int, int, int, int]):
    """Radiance sums of one tile: (sum, sum of squares, hits) per pixel, row-major."""
    r0, r1, c0, c1 = tile
    spp = integ.settings.spp
    rows, cols = np.mgrid[r0:r1, c0:c1]
    rows, cols = rows.ravel(), cols.ravel()
    pix = (rows * camera.width + cols).astype(np.uint64)
    sub = texel_points(spp, integ.seed, PIXEL_KEY, pix)              # (P, spp, 2)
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
        sid = ((pix[:, None] << np.uint64(SAMPLE_BITS)) | np.arange(s0, s1, dtype=np.uint64)[None, :]).ravel()
        x = (cols[:, None] + sub[:, s0:s1, 0]).ravel()
        y = (rows[:, None] + sub[:, s0:s1, 1]).ravel()
        origins, dirs, far = camera.rays(x, y)
        hits = integ.intersect(origins, dirs)
        hit = (hits["geomID"] >= 0) & (hits["tfar"].astype(np.float64) <= far)
        value = np.repeat(bg, ns, axis=0)
        if hit.any():
            surf = integ.surface(hits, hit, dirs[hit], camera=True)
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
    settings.validate()
    report = ensure(report)
    stage = stage if isinstance(stage, Usd.Stage) else open_stage(stage)
    scene = read_scene(stage, time=settings.time, report=report)
    request = view_request(stage, settings.camera, settings.width, settings.height, report)
    cam = choose_camera(stage, scene, request.camera, request.aspect)
    width, height = image_size(cam, request.width, request.height)
    view = view_setup(cam, width, height, request.pixel_aspect)
    camera = _Camera(view)
    integ = Integrator(scene, settings, report)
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
                          rays=int(integ.rays), seconds=seconds, background=settings.background)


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
