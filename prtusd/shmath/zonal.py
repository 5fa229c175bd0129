r"""Zonal lobes: the clamped cosine, the normalized cosⁿ lobe, windows, and their rotation.

A function symmetric about +Z has SH coefficients on the ``m = 0``
harmonics only, its *zonal coefficients* :math:`z_l` (B of them; SH as in
:mod:`prtusd.shmath.sh`). This module is the one home of those lobes:

- :func:`clamped_cosine_zonal` — :math:`\max(0, \cos\theta)`, the unshadowed
  transfer (Ramamoorthi and Hanrahan 2001); :func:`unshadowed_transfer` is
  it rotated to each normal (what an unbaked or analytic mesh is shaded
  with) and :func:`cosine_zonal_factors` the per-band factors the shaders
  rotate it with (``u_cosine_zonal``).
- :func:`cosine_power_zonal` — the glossy lobe ρ without the cosine,
  :math:`\tfrac{n+2}{2\pi}\max(0,\cos\theta)^n`, normalized as a BRDF, from
  the exact closed form of :math:`\int_0^1 x^n P_l(x)\,dx`
  (:func:`cosine_power_integral`, Gradshteyn–Ryzhik 7.126.2).
- :func:`roughness_to_exponent` — UsdPreviewSurface ``roughness`` → n
  (``α = roughness²``, ``n = 2/α² − 2``, clipped to
  [:data:`EXPONENT_MIN`, :data:`EXPONENT_MAX`]): the one mapping, shared by
  the renderer, the bake's T1 and the reference.
- :func:`window` — per-band σ factors (Hann, Lanczos) that tame ringing.
- :func:`rotate_zonal` — the addition theorem: a lobe about unit ``d`` has
  :math:`f_{lm} = \sqrt{4\pi/(2l+1)}\,z_l\,y_{lm}(d)`.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath.sh import check_bands, eval_basis, expand_bands
from prtusd.shmath.vec import unit

#: Lobe exponent range of :func:`roughness_to_exponent`. n = 0 is the
#: roughest lobe (1/π over the hemisphere: Lambertian). n = 1e6 is, at any
#: band count up to 20, indistinguishable from a mirror: its zonal
#: coefficients differ from the delta's √((2l+1)/(4π)) by a relative
#: (1 - l(l+1)/2)/n + O(n⁻²), under 2e-4 in magnitude for l ≤ 19.
EXPONENT_MIN = 0.0
EXPONENT_MAX = 1.0e6


# --------------------------------------------------------------------------
# zonal lobes


def cosine_power_integral(n, bands: int) -> np.ndarray:
    r"""Exact :math:`I_l(n) = \int_0^1 x^n P_l(x)\,dx` for l = 0 … B-1.

    Closed form (Gradshteyn–Ryzhik 7.126.2):

    .. math::

        I_l(n) = \frac{\sqrt\pi\,2^{-n-1}\,\Gamma(n+1)}
        {\Gamma\!\left(1 + \tfrac{n-l}{2}\right)\Gamma\!\left(\tfrac{n+l+3}{2}\right)}

    evaluated through the exact ratio it implies,
    :math:`I_{l+2} = I_l\,(n-l)/(n+l+3)`, from :math:`I_0 = 1/(n+1)` and
    :math:`I_1 = 1/(n+2)`: no Gamma function is ever formed, so nothing
    overflows or cancels for any ``n`` ≥ 0 (1e6 included) and any l. It
    vanishes exactly where :math:`1 + (n-l)/2` is a non-positive integer
    (integer n, l > n, l - n even).

    Parameters
    ----------
    n : float or (M,) array_like
        Exponent(s), ``n >= 0`` (non-integers allowed).
    bands : int
        Number of l values.

    Returns
    -------
    (B,) or (M, B) float64
    """
    bands = check_bands(bands)
    n_arr = np.asarray(n, dtype=np.float64)
    if not np.all(np.isfinite(n_arr)) or np.any(n_arr < 0):
        raise ValueError("cosine-power exponents must be finite and >= 0.")
    out = np.empty(n_arr.shape + (bands,), dtype=np.float64)
    out[..., 0] = 1.0 / (n_arr + 1.0)
    if bands > 1:
        out[..., 1] = 1.0 / (n_arr + 2.0)
    for l in range(bands - 2):
        out[..., l + 2] = out[..., l] * (n_arr - l) / (n_arr + l + 3.0)
    return out


def clamped_cosine_zonal(bands: int) -> np.ndarray:
    r"""Zonal coefficients of :math:`\max(0, \cos\theta)` about +Z.

    :math:`z_l = 2\pi\sqrt{(2l+1)/(4\pi)}\int_0^1 x P_l(x)\,dx
    = \sqrt{\pi(2l+1)}\,I_l(1)`: :math:`z_0 = \sqrt\pi/2`,
    :math:`z_1 = \sqrt{\pi/3}`, :math:`z_2 = \sqrt{5\pi}/8`, :math:`z_3 = 0`,
    :math:`z_4 = -\sqrt\pi/16`; odd l ≥ 3 vanish exactly (Ramamoorthi and
    Hanrahan 2001).

    Returns
    -------
    (B,) float64
    """
    l = np.arange(check_bands(bands))
    return np.sqrt(np.pi * (2 * l + 1)) * cosine_power_integral(1.0, bands)


def cosine_power_zonal(n, bands: int) -> np.ndarray:
    r"""Zonal coefficients of the normalized lobe :math:`\tfrac{n+2}{2\pi}\max(0,\cos\theta)^n`.

    :math:`z_l = (n+2)\sqrt{(2l+1)/(4\pi)}\,I_l(n)` with :math:`I_l` of
    :func:`cosine_power_integral`. The lobe is normalized as a BRDF without
    its cosine: :math:`\int \rho\cos\theta\,d\omega = (n+2)\int_0^1
    x^{n+1}dx = 1`. n = 0 is 1/π over the hemisphere (Lambertian); as
    n → ∞, :math:`z_l \to \sqrt{(2l+1)/(4\pi)}` (a delta).

    Parameters
    ----------
    n : float or (M,) array_like
        Exponent(s) ≥ 0.
    bands : int

    Returns
    -------
    (B,) or (M, B) float64
    """
    n_arr = np.asarray(n, dtype=np.float64)
    l = np.arange(check_bands(bands))
    norm = (n_arr[..., None] + 2.0) * np.sqrt((2 * l + 1) / (4.0 * np.pi))
    return norm * cosine_power_integral(n_arr, bands)


def roughness_to_exponent(roughness):
    r"""UsdPreviewSurface ``roughness`` → cosⁿ lobe exponent (the one shared mapping).

    :math:`\alpha = r^2` (the perceptual remap of Burley 2012), then the
    Phong exponent whose lobe matches a Beckmann distribution of width α,
    :math:`n = 2/\alpha^2 - 2` (Walter et al. 2007, eq. 30). ``roughness`` is
    first clipped to [0, 1]; ``n`` is then clipped to
    [``EXPONENT_MIN``, ``EXPONENT_MAX``] = [0, 1e6], i.e. roughness below
    (2/(1e6+2))^{1/4} ≈ 0.0376 is a mirror (at ≤ 20 bands the 1e6 lobe is a
    delta to 2e-4), roughness 1 gives n = 0 (ρ = 1/π, Lambertian).
    Roughness 0 is finite (no division by zero).

    Parameters
    ----------
    roughness : float or array_like

    Returns
    -------
    float or ndarray (same shape) float64
    """
    r = np.clip(np.asarray(roughness, dtype=np.float64), 0.0, 1.0)
    alpha2 = r ** 4
    with np.errstate(divide="ignore"):
        n = np.where(alpha2 > 0.0, 2.0 / np.maximum(alpha2, 1e-300) - 2.0, EXPONENT_MAX)
    n = np.clip(n, EXPONENT_MIN, EXPONENT_MAX)
    return float(n) if n.ndim == 0 else n


def rotate_zonal(zonal: np.ndarray, dirs: np.ndarray, dtype=np.float64) -> np.ndarray:
    r"""Coefficients of zonal lobes rotated to point along ``dirs``.

    :math:`f_{lm} = \sqrt{4\pi/(2l+1)}\,z_l\,y_{lm}(d)`.

    Parameters
    ----------
    zonal : (B,) or (N, B) array
        Zonal coefficients (one lobe for all directions, or one per direction).
    dirs : (N, 3) array
        Unit lobe axes.
    dtype : {np.float64, np.float32}

    Returns
    -------
    (N, B²) ndarray of ``dtype``
    """
    zonal = np.asarray(zonal, dtype=np.float64)
    bands = zonal.shape[-1]
    l = np.arange(bands)
    factor = expand_bands(zonal * np.sqrt(4.0 * np.pi / (2 * l + 1)))
    y = eval_basis(dirs, bands, dtype)
    y *= factor.astype(dtype)
    return y


def window(bands: int, kind: str = "hann", width: float | None = None) -> np.ndarray:
    r"""Per-band σ_l factors that taper an SH expansion to tame ringing.

    With :math:`w` = ``width`` (default ``bands``; the factor reaches 0 at
    l = w):

    - ``"hann"``: :math:`\sigma_l = \tfrac12(1 + \cos(\pi l / w))` for l < w,
      0 beyond (Sloan 2017);
    - ``"lanczos"``: :math:`\sigma_l = \operatorname{sinc}(l/w) =
      \sin(\pi l/w)/(\pi l/w)` for l < w, 0 beyond (Lanczos σ-factors);
    - ``"none"``: all ones.

    σ_0 = 1 always, so the mean (and a white furnace) is preserved. Multiply
    coefficients by :func:`expand_bands` of the result (or zonal
    coefficients directly).

    Returns
    -------
    (B,) float64
    """
    bands = check_bands(bands)
    l = np.arange(bands, dtype=np.float64)
    if kind == "none":
        return np.ones(bands)
    w = float(bands if width is None else width)
    if not w > 0:
        raise ValueError(f"window width must be > 0, got {width!r}.")
    t = l / w
    if kind == "hann":
        sigma = 0.5 * (1.0 + np.cos(np.pi * t))
    elif kind == "lanczos":
        sigma = np.sinc(t)
    else:
        raise ValueError(f"unknown window kind {kind!r} (hann, lanczos, none).")
    return np.where(t < 1.0, sigma, 0.0)


def cosine_zonal_factors(bands: int) -> np.ndarray:
    """(B,) float32 ``√(4π/(2l+1))·z_l`` of the clamped cosine (``u_cosine_zonal``)."""
    l = np.arange(bands)
    return (np.sqrt(4.0 * np.pi / (2 * l + 1)) * clamped_cosine_zonal(bands)).astype(np.float32)


def unshadowed_transfer(normals: np.ndarray, bands: int) -> np.ndarray:
    """(N, k) float32 transfer of an unoccluded surface: the clamped cosine rotated to n."""
    n = unit(np.asarray(normals, dtype=np.float64))
    return rotate_zonal(clamped_cosine_zonal(bands), n, dtype=np.float64).astype(np.float32)
