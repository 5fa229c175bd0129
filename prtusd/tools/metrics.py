"""Image comparison: error figures, FLIP, and the pass/fail gate of ``prtusd diff``.

Conventions
-----------
- Images are ``(H, W, C)`` float arrays (or paths read with OpenImageIO);
  figures are computed over the first ``min(C_a, C_b, 3)`` channels, i.e.
  RGB without alpha, in float64. Both images must have the same width and
  height.
- :func:`rmse` is ``sqrt(mean((a - b)²))`` over pixels and channels.
  :func:`relative_rmse` is the RMSE divided by the reference's RMS,
  ``||a - b||₂ / ||b||₂`` (normalized RMSE; scale-free, robust to dark
  pixels, 0.02 = "2 %"). :func:`psnr` is ``10·log10(peak² / MSE)`` with
  ``peak`` = 1 by default (display-referred images), ``inf`` for identical
  images.
- :func:`flip` is NVIDIA's FLIP (Andersson et al., "FLIP: A Difference
  Evaluator for Alternating Images", HPG 2020) as implemented by
  OpenImageIO's ``ImageBufAlgo.FLIP_diff``: HDR-FLIP for float images
  (exposure range from the reference), LDR-FLIP otherwise; it returns the
  mean error in [0, 1] and the per-pixel error map.
- :func:`compare` wraps ``ImageBufAlgo.compare`` (idiff's figures: mean,
  RMS and max absolute error, PSNR, and the counts of pixels whose error on
  any channel exceeds the fail / warn thresholds) and adds FLIP and the
  relative RMSE. :meth:`Comparison.passed` applies idiff's rule: the
  comparison fails when more than ``fail_percent`` % of the pixels exceed
  ``fail`` (with ``fail_percent`` 0: any pixel).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import OpenImageIO as oiio

from prtusd.core.errors import PrtError
from prtusd.shmath.color import srgb_decode
from prtusd.store.images import read_image, write_image

DIFF_FORMAT = "prtusd.diff/1"
"""``format`` of :meth:`Comparison.summary`."""


def _load(image) -> np.ndarray:
    if isinstance(image, (str, os.PathLike)):
        return read_image(image)
    arr = np.asarray(image, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3:
        raise PrtError(f"an image must be (H, W) or (H, W, C), got shape {arr.shape}")
    return arr


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = _load(a), _load(b)
    if a.shape[:2] != b.shape[:2]:
        raise PrtError(f"images differ in size: {a.shape[1]}x{a.shape[0]} and {b.shape[1]}x{b.shape[0]}")
    c = min(a.shape[2], b.shape[2], 3)
    return a[..., :c].astype(np.float64), b[..., :c].astype(np.float64)


def rmse(a, b) -> float:
    """Root-mean-square error over pixels and channels.

    Parameters
    ----------
    a, b : (H, W, C) array or path
    """
    a, b = _pair(a, b)
    return float(np.sqrt(np.mean((a - b) ** 2)))


def relative_rmse(test, reference) -> float:
    """``||test - reference||₂ / ||reference||₂`` (0 when both are zero, inf when only the reference is)."""
    a, b = _pair(test, reference)
    num = float(np.sqrt(np.sum((a - b) ** 2)))
    den = float(np.sqrt(np.sum(b ** 2)))
    if den == 0.0:
        return 0.0 if num == 0.0 else math.inf
    return num / den


def psnr(a, b, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB, ``10·log10(peak² / MSE)``."""
    a, b = _pair(a, b)
    mse = float(np.mean((a - b) ** 2))
    return math.inf if mse == 0.0 else 10.0 * math.log10(peak * peak / mse)


def _imagebuf(arr: np.ndarray):
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    spec = oiio.ImageSpec(arr.shape[1], arr.shape[0], arr.shape[2], "float")
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(), arr)
    return buf


def _rgb3(arr: np.ndarray) -> np.ndarray:
    return np.repeat(arr, 3, axis=-1) if arr.shape[-1] == 1 else arr[..., :3]


def flip(test, reference, hdr: bool | None = None) -> tuple[float, np.ndarray]:
    """FLIP error of ``test`` against ``reference``.

    Parameters
    ----------
    test, reference : (H, W, C) array or path
    hdr : bool, optional
        HDR-FLIP (linear radiance) or LDR-FLIP (display-referred [0, 1]).
        Default: HDR when either image has a value above 1.

    Returns
    -------
    mean : float
        Mean FLIP error in [0, 1].
    error_map : (H, W) float32
    """
    a, b = _pair(test, reference)
    a, b = _rgb3(a), _rgb3(b)
    if hdr is None:
        hdr = bool(max(a.max(initial=0.0), b.max(initial=0.0)) > 1.0)
    if not hdr:
        a, b = np.clip(a, 0.0, 1.0), np.clip(b, 0.0, 1.0)
    ref_buf, test_buf = _imagebuf(b), _imagebuf(a)
    out = oiio.ImageBufAlgo.FLIP_diff(ref_buf, test_buf, hdr=int(hdr))
    if out.has_error:
        raise PrtError(f"FLIP failed: {out.geterror().strip()}")
    mean = float(out.spec().getattribute("FLIP:meanerror"))
    err = np.asarray(out.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(b.shape[0], b.shape[1])
    return mean, err


@dataclass
class Comparison:
    """Figures of one image comparison (see the module docs)."""

    width: int
    height: int
    channels: int
    mean_error: float
    rms_error: float
    max_error: float
    max_pixel: tuple[int, int]
    psnr: float
    relative_rmse: float
    flip: float
    n_fail: int
    n_warn: int
    fail: float
    fail_percent: float
    warn: float
    flip_map: np.ndarray = field(repr=False, default=None)
    abs_diff: np.ndarray = field(repr=False, default=None)

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def fail_share(self) -> float:
        """Percentage of pixels whose error exceeds ``fail``."""
        return 100.0 * self.n_fail / max(self.pixels, 1)

    def passed(self) -> bool:
        """idiff's rule: at most ``fail_percent`` % of pixels above ``fail``."""
        if self.fail_percent <= 0.0:
            return self.n_fail == 0
        return self.fail_share <= self.fail_percent

    def warned(self) -> bool:
        return self.n_warn > 0

    def summary(self) -> dict:
        """The figures as a JSON-able dict: the ``--json`` document of ``prtusd diff`` (:data:`DIFF_FORMAT`).

        ``psnr`` is ``inf`` for identical images and ``relativeRmse`` when only
        the reference is black: the CLI writes them ``null`` with
        ``"nonFinite": {"psnr": "Infinity"}`` (strict JSON).
        """
        return {
            "format": DIFF_FORMAT,
            "width": self.width, "height": self.height, "channels": self.channels,
            "meanError": self.mean_error, "rmsError": self.rms_error, "maxError": self.max_error,
            "maxPixel": list(self.max_pixel), "psnr": self.psnr, "relativeRmse": self.relative_rmse,
            "flip": self.flip, "failPixels": self.n_fail, "failPercent": self.fail_share,
            "warnPixels": self.n_warn, "thresholds": {"fail": self.fail, "failPercent": self.fail_percent,
                                                      "warn": self.warn},
            "passed": self.passed(),
        }

    def describe(self) -> str:
        """Human-readable lines, idiff style."""
        lines = [
            f"{self.width}x{self.height}, {self.channels} channels compared",
            f"  mean error     {self.mean_error:.6g}",
            f"  RMS error      {self.rms_error:.6g}",
            f"  relative RMSE  {self.relative_rmse:.4%}",
            f"  PSNR           {self.psnr:.2f} dB",
            f"  max error      {self.max_error:.6g} at ({self.max_pixel[0]}, {self.max_pixel[1]})",
            f"  FLIP (mean)    {self.flip:.6f}",
            f"  {self.n_fail} pixels ({self.fail_share:.4g}%) over fail {self.fail:g}, "
            f"{self.n_warn} over warn {self.warn:g}",
            "PASS" if self.passed() else f"FAILURE (more than {self.fail_percent:g}% of pixels over {self.fail:g})",
        ]
        return "\n".join(lines)


DEFAULT_FAIL = 1.0e-6
"""``--fail`` default: idiff's (any visible difference fails)."""

DEFAULT_WARN = 1.0e-6


def compare(test, reference, fail: float = DEFAULT_FAIL, fail_percent: float = 0.0,
            warn: float = DEFAULT_WARN) -> Comparison:
    """Compare two images (OpenImageIO ``compare`` figures plus FLIP and relative RMSE).

    Parameters
    ----------
    test, reference : (H, W, C) array or path
    fail : float
        A pixel fails when any channel's absolute error exceeds it.
    fail_percent : float
        Percentage of failing pixels tolerated (0: none).
    warn : float
        A pixel warns above this error.

    Returns
    -------
    Comparison
    """
    a, b = _pair(test, reference)
    res = oiio.ImageBufAlgo.compare(_imagebuf(a), _imagebuf(b), float(fail), float(warn))
    mean_flip, flip_map = flip(a, b)
    diff = np.abs(a - b).astype(np.float32)
    return Comparison(
        width=a.shape[1], height=a.shape[0], channels=a.shape[2],
        mean_error=float(res.meanerror), rms_error=float(res.rms_error), max_error=float(res.maxerror),
        max_pixel=(int(res.maxx), int(res.maxy)), psnr=psnr(a, b), relative_rmse=relative_rmse(a, b),
        flip=mean_flip, n_fail=int(res.nfail), n_warn=int(res.nwarn), fail=float(fail),
        fail_percent=float(fail_percent), warn=float(warn), flip_map=flip_map, abs_diff=diff,
    )


def magma(values: np.ndarray) -> np.ndarray:
    """(H, W) in [0, 1] → (H, W, 3) float32 sRGB-encoded colours of a magma-like ramp (FLIP's)."""
    stops = np.array([[0.001, 0.000, 0.014], [0.232, 0.059, 0.438], [0.550, 0.161, 0.506],
                      [0.868, 0.288, 0.409], [0.994, 0.624, 0.427], [0.987, 0.991, 0.750]])
    x = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(np.floor(x).astype(int), len(stops) - 2)
    f = (x - i)[..., None]
    return ((1 - f) * stops[i] + f * stops[i + 1]).astype(np.float32)


def write_diff_image(path: str | os.PathLike, comparison: Comparison) -> None:
    """Write the FLIP error map as a magma-coloured image (``.png`` or ``.exr``).

    The PNG holds the colours as they are (already display-encoded); the EXR
    holds the raw FLIP error in R, G, B.
    """
    path = os.fspath(path)
    if path.lower().endswith(".exr"):
        write_image(path, np.repeat(comparison.flip_map[..., None], 3, axis=-1))
    else:
        write_image(path, srgb_decode(magma(comparison.flip_map)).astype(np.float32))
