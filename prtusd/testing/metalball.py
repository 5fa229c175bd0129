"""The glossy acceptance scene: a metal ball (r 1) floating 0.25 above a 2-triangle floor under a band-limited dome.

What the GGX lobe is measured on (tests/test_glossy_ggx.py,
benchmarks/ggx_bands.py): :func:`band_limited_sky` is a positive latlong
radiance whose SH content stops at l = 2 (up to the texels' interpolation),
:func:`metal_ball` the stage, :func:`ball_mask` the pixels whose centre ray
meets the ball (shrunk by the caller, so no silhouette pixel counts) and
:func:`ball_error` the relative RMSE over them, with and without the
reference's own noise.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from prtusd.shmath.latlong import latlong_directions
from prtusd.shmath.vec import unit
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.usd.camera import choose_camera, view_setup
from prtusd.usd.stage import open_stage, read_scene

#: The ball's centre (Y up) and radius.
CENTRE = (0.0, 1.25, 0.0)
RADIUS = 1.0


def band_limited_sky(height: int = 32, width: int = 64) -> np.ndarray:
    """(H, W, 3) float32: ``1 + 0.5y + 0.25x + 0.3(y² − 1/3) + 0.2xz`` (light frame) tinted blue, min 0.42."""
    d = latlong_directions(height, width)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    base = 1.0 + 0.5 * y + 0.25 * x + 0.3 * (y * y - 1.0 / 3.0) + 0.2 * x * z
    return np.stack([0.9 * base, base, 1.15 * base + 0.1 * y], axis=-1).astype(np.float32)


def metal_ball(path: str | os.PathLike, roughness: float, *, sky: str | os.PathLike | None = None,
               color=(0.95, 0.75, 0.45), segments: int = 64, rings: int = 32) -> Path:
    """The scene at ``path`` (``sky``: a latlong EXR, default :func:`band_limited_sky` written beside it)."""
    path = Path(path)
    if sky is None:
        sky = meshes.write_latlong_exr(path.with_suffix(".sky.exr"), band_limited_sky(), half=False)
    return stagegen.sphere_over_plane(path, radius=RADIUS, height=CENTRE[1], segments=segments, rings=rings,
                                      sphere_color=color, metallic=1.0, roughness=roughness, environment=sky)


def ball_mask(stage, width: int, height: int, shrink: float = 0.97) -> np.ndarray:
    """(H, W) bool: pixels whose centre ray meets the sphere of radius ``shrink·RADIUS`` about the ball's centre."""
    st = open_stage(str(stage))
    view = view_setup(choose_camera(st, read_scene(st), None, None), width, height)
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    ndc = np.stack([2 * xs / width - 1, 1 - 2 * ys / height, np.ones_like(xs), np.ones_like(xs)], -1).reshape(-1, 4)
    far = ndc @ np.linalg.inv(view.view_proj).T
    d = unit(far[:, :3] / far[:, 3:] - view.eye)
    oc = view.eye - np.asarray(CENTRE, float)
    b = d @ oc
    return (b * b - (oc @ oc - (shrink * RADIUS) ** 2) > 0).reshape(height, width)


def ball_error(frame: np.ndarray, reference: np.ndarray, mask: np.ndarray,
               stderr: np.ndarray | None = None) -> tuple[float, float]:
    """Relative RMSE of ``frame`` against ``reference`` over ``mask`` (RGB), and with the reference's noise removed.

    The second figure is ``√max(0, MSE − mean s²)/RMS(reference)``, s the
    reference's per-pixel standard error (equal to the first without it).
    """
    a = np.asarray(frame, np.float64)[..., :3][mask]
    b = np.asarray(reference, np.float64)[..., :3][mask]
    mse = float(np.mean((a - b) ** 2))
    rms = float(np.sqrt(np.mean(b ** 2)))
    noise = 0.0 if stderr is None else float(np.mean(np.asarray(stderr, np.float64)[..., :3][mask] ** 2))
    return float(np.sqrt(mse) / rms), float(np.sqrt(max(0.0, mse - noise)) / rms)
