r"""Per-prim decisions of a default bake: bands, resolution, precision, analytic, T1.

Pure functions over plain arrays (numpy; no stage reading, no GL):
:mod:`prtusd.bake.decisions` feeds them a prim's baked transfer, the bake-time
light and its material, and records each answer with its reason;
:mod:`prtusd.bake.sizing` asks them for the resolutions.

Conventions
-----------
SH as in :mod:`prtusd.shmath.sh` (index ``i = l(l+1)+m``, B bands, k = B²).
Luminance is Rec. 709 (:data:`prtusd.shmath.color.LUMINANCE`) of linear RGB; a band
norm is ``‖f_l‖ = sqrt(Σ_m f_lm²)`` (:func:`band_norms`), rotation-invariant.
The unshadowed transfer ``c(n)`` (the clamped cosine rotated to n) has band
norms ``|z_l|`` for every n, ``z = zonal.clamped_cosine_zonal``
(:func:`prtusd.shmath.zonal.clamped_cosine_zonal`).

Bands (:func:`band_weights`, :func:`choose_bands`)
    Shading (docs/conventions.md) is ``Lo = w_d Σ_i L_i T_i + Σ_j T_j (Lρ)_j`` (Fresnel inside the GGX lobe ρ) with
    ``(Lρ)_j = Σ_ik C_ijk L_i ρ_k = (M ρ)_j`` (``M = triple.tpfl_matrix(L)``, :func:`prtusd.shmath.triple.tpfl_matrix`).
    Truncating T at B drops the bands l ≥ B, and per band Cauchy–Schwarz
    bounds what they carried:

    .. math::

        |\Delta L_o| \le \sum_{l\ge B} \|T_l\|\,e_l,\qquad
        e_l = w_d\,\|L_l\| + \max_{n,v} \|(L\rho_{n,v})_l\|,

    with ``w_d = (1−m)·lum((1−F̄)·albedo)/π``, ``F̄ = F0 + (1−F0)/21``
    (Schlick's F averaged over the cosine-weighted hemisphere,
    ``2∫₀¹(1−c)⁵c dc = 1/21``), ρ_{n,v} the renderer's GGX lobe
    (:func:`prtusd.shmath.ggx_table.lobe_sh_axes`, Fresnel inside it) at the
    material's roughness and F0, n over :data:`LOBE_DIRECTIONS` well-spread
    normals (Fibonacci sphere) and v at each n·v of :data:`LOBE_VIEW_COSINES`.
    The error is relative to ``D = Σ_l e_l |z_l|``, the same bound for the
    unshadowed cosine (rotation-invariant, ≥ the unshadowed response).
    From an estimate ``T̂_l`` with noise power ``ν_l = Σ_m Var(T̂_lm)``, the
    band's signal power is debiased, ``P_l = max(0, ‖T̂_l‖² − ν_l − κ_l)``
    (``E‖T̂_l‖² = ‖T_l‖² + ν_l``); the margin κ_l is :data:`MARGIN_SIGMAS`
    standard deviations of ``‖T̂_l‖²`` under pure (Gaussian) noise,
    ``sd = sqrt(2 Σ_m σ_lm⁴) ≤ √2·ν_l``, so ``κ_l = MARGIN_SIGMAS·√2·ν_l``.
    Per texel ``e_B(t) = Σ_{l≥B} e_l sqrt(P_l(t))``; over texels the **max**
    (a small shadow on a large floor keeps its bands), divided by D.
Analytic prims (:func:`unshadowed_deviation`)
    ``max_t,i |T_i(t) − c_i(n_t)|``: zero where nothing occludes (the
    control variate is exact there).
Resolution (:func:`choose_resolutions`)
    A prim of world area A whose UVs cover a fraction f of the unit square,
    at ρ texels per scene unit, needs ``R = ρ·sqrt(A/f)`` texels across
    (then one texel covers ``1/ρ²`` of world area), rounded in log to
    {2^j, 3·2^(j−1)} within [lo, hi]; a memory budget scales ρ down by
    bisection until ``Σ R²·bytes_per_texel`` fits.
Precision (:func:`choose_precision`)
    Half unless a value overflows it (|x| > 65504) or half rounding's
    relative RMS error ``sqrt(Σ(h(x) − x)² / Σx²)`` over the covered values
    exceeds :data:`HALF_RELATIVE_RMS` (half is good to 2⁻¹¹ ≈ 4.9e-4
    relative in its normal range; more error means values in its subnormal
    range).
Inter-reflection (:func:`interreflection_share`)
    T1's diffuse indirect irradiance ``√(4π)·T1_00`` (``∫ L_ind max(0, n·ω) dω``)
    relative to the bound on the unshadowed direct irradiance,
    ``Σ_l ‖L_l‖·|z_l| ≥ max_n Σ_i L_i c_i(n)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prtusd.bake import hitkernels, kernels
from prtusd.bake.lobeweights import (  # noqa: F401  (LOBE_*, fibonacci_directions: this module's API too)
    LOBE_DIRECTIONS,
    LOBE_VIEW_COSINES,
    fibonacci_directions,
    ggx_glossy_norms,
    phong_norms,
)
from prtusd.shmath import brdf, color, sh, triple, zonal
from prtusd.shmath.vec import unit
from prtusd.store import textures
from prtusd.usd.material import Material

#: Texels across the diagonal of the scene's bounding box at the default density.
DEFAULT_TEXELS_ACROSS = 1024
#: Standard deviations of pure noise power a band's power must exceed to count.
MARGIN_SIGMAS = 4.0
#: Largest relative RMS error of half rounding ``choose_precision`` accepts.
HALF_RELATIVE_RMS = 1.0e-3
#: Bisection steps on the density scale (2⁻⁴⁰: far below one resolution step).
_BISECT_STEPS = 40


def _luminance(coeffs: np.ndarray) -> np.ndarray:
    c = np.asarray(coeffs, dtype=np.float64)
    return c @ color.LUMINANCE if c.ndim >= 2 and c.shape[-1] == 3 else c


def band_norms(coeffs: np.ndarray) -> np.ndarray:
    """Per-band norms ``‖f_l‖ = sqrt(Σ_m f_lm²)`` of the (luminance of the) coefficients.

    Parameters
    ----------
    coeffs : (k,) or (k, 3) array
        Scalar or RGB SH coefficients; RGB is reduced to Rec. 709 luminance
        first (a linear map, so the norms are those of the luminance function).

    Returns
    -------
    (B,) float64
    """
    c = np.asarray(coeffs, dtype=np.float64)
    if c.ndim == 2 and c.shape[1] == 3:
        c = c @ color.LUMINANCE
    if c.ndim != 1:
        raise ValueError(f"coefficients must be (k,) or (k, 3), got shape {np.shape(coeffs)}")
    bands = sh.bands_of(c.shape[0])
    starts = np.arange(bands) ** 2
    return np.sqrt(np.add.reduceat(c * c, starts))


# --------------------------------------------------------------------------
# materials and band weights


def default_material():
    """The material of a prim with none bound: UsdPreviewSurface's defaults."""
    return Material(path=None, source="default")


def band_weights(material, light: np.ndarray, bands: int, *, glossy: bool = True, lobe: str = "ggx") -> np.ndarray:
    r"""Per-band sensitivity ``e_l`` of a material's shading to its transfer (module docs).

    .. math::

        e_l = w_d\,\|L_l\| + \max_{n,v} \|(L\rho_{n,v})_l\|,\qquad
        (L\rho)_j = \sum_{ik} C_{ijk} L_i \rho_k,

    ``w_d = (1−m)·lum((1−F̄)·albedo)/π``, ``F̄ = F0 + (1−F0)/21``; ρ_{n,v} the
    renderer's GGX lobe with F0 inside (:func:`prtusd.bake.lobeweights.ggx_glossy_norms`) over
    :func:`~prtusd.bake.lobeweights.ggx_views`. ``lobe="phong"``: the normalized cosⁿ lobe instead,
    ``lum(F̄)·max_r ‖(Lρ_r)_l‖`` with ρ_r = :func:`prtusd.shmath.brdf.lobe_zonal`
    rotated to each of :data:`LOBE_DIRECTIONS` Fibonacci directions r (the
    bake's choice before the GGX lobe; kept for comparison). Then the shading
    error of dropping bands l ≥ B of T is at most ``Σ_{l≥B} ‖T_l‖·e_l``.

    Parameters
    ----------
    material : prtusd.usd.material.Material or None
        None: :func:`default_material`. Its constant ``diffuse_color`` is the
        albedo (a diffuse texture's mean is not known here).
    light : (k, 3) or (k,) array
        Bake-time light SH (:func:`prtusd.shmath.lighting.light_coefficients`),
        at least ``bands`` bands.
    bands : int
    glossy : bool
        False: the weights of ``--method diffuse``, which renders
        ``albedo/π·Σ_i L_i T_i`` for every material: ``e_l =
        lum(albedo)/π·‖L_l‖``.
    lobe : "ggx" (default: what the renderer shades) or "phong"

    Returns
    -------
    (B,) float64, ≥ 0
    """
    material = default_material() if material is None else material
    k = bands * bands
    light = _luminance(light)[:k]
    if light.shape[0] != k:
        raise ValueError(f"light has {light.shape[0]} coefficients, fewer than {bands}² ")
    albedo = np.broadcast_to(np.asarray(material.diffuse_color, dtype=np.float64), (3,))
    norms = band_norms(light)
    if not glossy:
        return float(albedo @ color.LUMINANCE) / math.pi * norms
    f0 = np.broadcast_to(brdf.fresnel_f0(material), (3,))
    fbar = f0 + (1.0 - f0) / 21.0
    w_d = (1.0 - brdf.effective_metallic(material)) * float(((1.0 - fbar) * albedo) @ color.LUMINANCE) / math.pi
    m = triple.tpfl_matrix(light, bands)
    if lobe == "phong":
        return w_d * norms + float(fbar @ color.LUMINANCE) * phong_norms(material, m, bands)
    return w_d * norms + ggx_glossy_norms(material, m, bands, f0)


# --------------------------------------------------------------------------
# bands


@dataclass
class BandChoice:
    """What :func:`choose_bands` decided.

    Attributes
    ----------
    bands : int
        The chosen B.
    error : float
        Relative truncation error bound at B (max over texels, over D).
    errors : dict
        B → relative error, every candidate from ``min_bands`` to the cap.
    reason : str
        One sentence: the error, the target, what the dropped bands carried.
    """

    bands: int
    error: float
    errors: dict
    reason: str


def _band_power(coeffs: np.ndarray, noise: np.ndarray | None, bands: int) -> np.ndarray:
    """(n, B) debiased signal power P_l = max(0, ‖T̂_l‖² − ν_l − MARGIN_SIGMAS·√2·ν_l)."""
    c = np.asarray(coeffs, dtype=np.float64)[:, :bands * bands]
    power = np.add.reduceat(c * c, np.arange(bands) ** 2, axis=1)
    if noise is None:
        return power
    nu = np.maximum(np.asarray(noise, dtype=np.float64)[:, :bands], 0.0)
    return np.maximum(power - nu * (1.0 + MARGIN_SIGMAS * math.sqrt(2.0)), 0.0)


def choose_bands(coeffs: np.ndarray, noise: np.ndarray | None, weights: np.ndarray, *, target: float,
                 max_bands: int, min_bands: int = 1) -> BandChoice:
    r"""The fewest bands whose truncation error bound stays under ``target`` (module docs).

    .. math::

        \mathrm{err}(B) = \frac{\max_t \sum_{l\ge B} e_l \sqrt{P_l(t)}}{\sum_l e_l |z_l|},
        \qquad P_l = \max\bigl(0, \|\hat T_l\|^2 - \nu_l - \kappa_l\bigr),

    ``κ_l = MARGIN_SIGMAS·√2·ν_l`` (the noise power's standard deviation
    bound under pure noise), z the clamped cosine's zonal coefficients.

    Parameters
    ----------
    coeffs : (n, k) array
        Transfer of the prim's texels (k = B_bake², B_bake ≥ the candidates).
    noise : (n, B_bake) array or None
        Per-band noise power Σ_m Var(T̂_lm) (:func:`prtusd.bake.transfer.split_tile`); None: exact.
    weights : (≥ B_bake,) array
        :func:`band_weights`.
    target : float
        Largest acceptable relative error.
    max_bands, min_bands : int
        The candidates; capped at B_bake (bands beyond it were not baked:
        their error is not seen).

    Returns
    -------
    BandChoice
    """
    coeffs = np.atleast_2d(np.asarray(coeffs))
    baked = sh.bands_of(coeffs.shape[1])
    hi = max(1, min(int(max_bands), baked))
    lo = min(max(1, int(min_bands)), hi)
    w = np.asarray(weights, dtype=np.float64)[:baked]
    if w.shape[0] < baked:
        raise ValueError(f"{w.shape[0]} band weights for a {baked}-band transfer")
    z = np.abs(zonal.clamped_cosine_zonal(baked))
    scale = float(w @ z)
    if not len(coeffs):
        worst = np.zeros(baked)
    elif kernels.backend() == "numba":   # the same maxima, compiled, without (n, k) float64 copies
        worst = hitkernels.worst_tails(np.ascontiguousarray(coeffs), np.zeros((1, 1)) if noise is None else
                                       np.ascontiguousarray(noise), noise is not None, baked, w,
                                       1.0 + MARGIN_SIGMAS * math.sqrt(2.0))
    else:
        amp = np.sqrt(_band_power(coeffs, noise, baked)) * w           # (n, B): e_l·sqrt(P_l)
        tails = np.cumsum(amp[:, ::-1], axis=1)[:, ::-1]               # tails[:, B] = Σ_{l≥B}
        worst = tails.max(axis=0)
    rel = worst / scale if scale > 0 else np.zeros(baked)
    errors = {b: (float(rel[b]) if b < baked else 0.0) for b in range(lo, hi + 1)}
    chosen = next((b for b in range(lo, hi + 1) if errors[b] <= target), hi)
    error = errors[chosen]
    if scale <= 0:
        reason = f"B={chosen}: the material and light give the transfer no weight (no shading to lose)"
    elif chosen == baked and chosen > lo and errors[chosen - 1] > target:
        reason = (f"B={chosen}, the cap (--max-bands): {chosen - 1} bands would lose {errors[chosen - 1]:.3g} "
                  f"of the unshadowed response (max over {len(coeffs)} texels, target {target:g}); bands "
                  f"≥{chosen} were not traced, so what lies beyond the cap is not measured")
    elif error <= target:
        share = f"{error:.3g}" if error > 0 else "nothing"
        reason = (f"B={chosen}: bands ≥{chosen} carry {share} of the unshadowed response "
                  f"(max over {len(coeffs)} texels), under the target {target:g}")
        if chosen > lo:
            reason += f"; band {chosen - 1} carries {errors[chosen - 1]:.3g}"
    else:
        reason = (f"B={chosen} (the cap): bands ≥{chosen} still carry {error:.3g} of the unshadowed "
                  f"response, over the target {target:g}")
    return BandChoice(chosen, error, errors, reason)


def unshadowed_deviation(coeffs: np.ndarray, normals: np.ndarray, bands: int) -> float:
    """``max_t,i |T_i(t) − c_i(n_t)|``, c the clamped cosine rotated to n (0: nothing occludes).

    Parameters
    ----------
    coeffs : (n, ≥ B²) array
    normals : (n, 3) shading normals (normalized here)
    bands : int
        The coefficients compared (the first B²).

    Returns
    -------
    float (0.0 for no texels)
    """
    if not len(coeffs):
        return 0.0
    if kernels.backend() == "numba":       # the same maximum, compiled, without (n, B²) temporaries
        factor = hitkernels.zonal_factor(zonal.clamped_cosine_zonal(bands))
        return float(hitkernels.cosine_deviation(np.ascontiguousarray(coeffs), np.ascontiguousarray(normals),
                                                 bands, factor, *kernels.cached_tables(bands)))
    c = np.asarray(coeffs, dtype=np.float64)[:, :bands * bands]
    n = unit(np.asarray(normals, dtype=np.float64))
    return float(np.abs(c - zonal.rotate_zonal(zonal.clamped_cosine_zonal(bands), n)).max())


# --------------------------------------------------------------------------
# resolution


def mesh_world_area(mesh) -> float:
    """World-space surface area of a mesh, Σ ½‖(p1 − p0) × (p2 − p0)‖.

    :class:`prtusd.usd.mesh.Mesh` points are already world space (its
    ``local_to_world`` applied by :func:`prtusd.usd.stage.read_scene`).
    """
    if not mesh.triangle_count:
        return 0.0
    p = mesh.triangle_positions()
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def uv_area_fraction(mesh, uv: np.ndarray) -> float:
    """Σ of the mesh's UV-triangle areas, the fraction of the unit square its charts cover.

    Parameters
    ----------
    mesh : prtusd.usd.mesh.Mesh
    uv : (C, 2) per-corner UVs (the transfer UVs)

    Returns
    -------
    float (overlapping charts count twice; packed lightmap UVs do not overlap)
    """
    if not mesh.triangle_count:
        return 0.0
    t = np.asarray(uv, dtype=np.float64)[mesh.triangles]
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    return float(0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())


def default_texel_density(scene) -> float:
    """Texels per scene unit: :data:`DEFAULT_TEXELS_ACROSS` across the diagonal of all meshes' box."""
    return DEFAULT_TEXELS_ACROSS / scene.size()


def nice_sizes(lo: int, hi: int) -> np.ndarray:
    sizes = {int(lo), int(hi)}
    j = 0
    while (1 << j) <= hi:
        sizes.update({1 << j, 3 << j >> 1} if j else {1})
        j += 1
    return np.array(sorted(s for s in sizes if lo <= s <= hi), dtype=np.int64)


def nice_resolution(x: float, lo: int = 16, hi: int = 4096) -> int:
    """The size in {2^j, 3·2^(j−1)} ∩ [lo, hi] nearest to ``x`` in log (lo and hi included).

    The steps alternate ×1.5 and ×4/3 (16, 24, 32, 48, 64, 96, …), so inside
    [lo, hi] the rounding moves x by at most a factor √1.5 ≈ 1.22 per axis.
    Non-finite or non-positive x gives ``lo``.
    """
    sizes = nice_sizes(lo, hi)
    if not np.isfinite(x) or x <= 0:
        return int(sizes[0])
    return int(sizes[np.argmin(np.abs(np.log(sizes) - math.log(x)))])


@dataclass
class ResolutionChoice:
    """What :func:`choose_resolutions` decided for one prim.

    Attributes
    ----------
    resolution : int
        R, the texture is R × R.
    density : float
        Texels per scene unit asked for (the requested density times the
        budget's scale).
    effective_density : float
        What R gives: ``R·sqrt(f/A)`` (0 for a prim without area).
    reason : str
    """

    resolution: int
    density: float
    effective_density: float
    reason: str


def choose_resolutions(areas, fractions, density: float, *, budget_bytes: float, bytes_per_texel,
                       lo: int = 16, hi: int = 4096) -> list[ResolutionChoice]:
    """Texture sizes ``R_p = nice(s·density·sqrt(A_p/f_p))`` under a memory budget.

    ``s = 1`` when ``Σ R_p²·bytes_per_texel_p ≤ budget_bytes``; else the
    largest ``s`` in (0, 1) that fits, by bisection (the bytes grow with s
    monotonically, in steps). If even ``lo``-sized textures overflow the
    budget every prim gets ``lo`` and its reason says so.

    Parameters
    ----------
    areas, fractions : (P,) array_like
        World areas (:func:`mesh_world_area`) and UV fractions
        (:func:`uv_area_fraction`).
    density : float
        Texels per scene unit (:func:`default_texel_density`).
    budget_bytes : float
        In-memory texture budget (``textureBytes``, docs/conventions.md).
    bytes_per_texel : float or (P,) array_like
        Per prim, e.g. ``B²·2`` for half.
    lo, hi : int
        Size limits.

    Returns
    -------
    list of ResolutionChoice, one per prim
    """
    areas = np.asarray(areas, dtype=np.float64).reshape(-1)
    fractions = np.asarray(fractions, dtype=np.float64).reshape(-1)
    bpt = np.broadcast_to(np.asarray(bytes_per_texel, dtype=np.float64), areas.shape)
    valid = (areas > 0) & (fractions > 0)
    across = np.where(valid, np.sqrt(np.where(valid, areas, 0.0) / np.where(valid, fractions, 1.0)), 0.0)

    def sizes(s: float) -> np.ndarray:
        return np.array([nice_resolution(s * density * a, lo, hi) if v else lo for a, v in zip(across, valid)],
                        dtype=np.int64)

    def total(res: np.ndarray) -> float:
        return float((res.astype(np.float64) ** 2 * bpt).sum())

    scale, res = 1.0, sizes(1.0)
    note = ""
    if total(res) > budget_bytes:
        if total(np.full(len(areas), lo)) > budget_bytes:
            scale, res = 0.0, np.full(len(areas), lo, dtype=np.int64)
            note = (f"; the budget of {budget_bytes / 1e6:.3g} MB is exceeded even at {lo}² for every prim "
                    f"({total(res) / 1e6:.3g} MB)")
        else:
            a, b = 0.0, 1.0                                         # total(sizes(a)) fits, b does not
            for _ in range(_BISECT_STEPS):
                mid = 0.5 * (a + b)
                if total(sizes(mid)) <= budget_bytes:
                    a = mid
                else:
                    b = mid
            scale, res = a, sizes(a)
            note = f"; density scaled by {a:.3g} to fit the budget of {budget_bytes / 1e6:.3g} MB"
    out = []
    used = scale * density
    for r, a, f, v in zip(res, areas, fractions, valid):
        if not v:
            out.append(ResolutionChoice(int(r), used, 0.0, f"no world or UV area: the smallest size {lo}{note}"))
            continue
        eff = float(r * math.sqrt(f / a))
        want = used * math.sqrt(a / f)
        clip = " (clamped)" if (want < lo or want > hi) else ""
        out.append(ResolutionChoice(
            int(r), used, eff,
            f"{r}x{r}{clip}: area {a:.4g} at {used:.4g} texels/unit over a UV fraction {f:.3g} asks "
            f"{want:.1f} across; {eff:.4g} texels/unit{note}"))
    return out


# --------------------------------------------------------------------------
# precision


#: Values per block of :func:`choose_precision`'s sums.
PRECISION_CHUNK = 1 << 18


def choose_precision(data: np.ndarray, covered_mask: np.ndarray | None, mode: str) -> tuple[str, str]:
    """Texture precision: ``mode`` when forced, else half unless the values need float.

    Parameters
    ----------
    data : (R, R, C) or (n, C) array
    covered_mask : (R, R) or (n,) bool, optional
        The texels whose values count (None: all).
    mode : {"half", "float", "auto"}

    Returns
    -------
    (precision, reason) : ("half" | "float", str)
        ``auto`` gives ``float`` when a value exceeds the half range
        (:func:`prtusd.store.textures.needs_float`) or when half rounding's relative
        RMS error ``sqrt(Σ(h − x)²/Σx²)`` over the covered finite values
        exceeds :data:`HALF_RELATIVE_RMS` (values in half's subnormal
        range, |x| < 6.1e-5), else ``half``.
    """
    if mode in ("half", "float"):
        return mode, f"{mode}: forced by the precision setting"
    if mode != "auto":
        raise ValueError(f"precision must be 'half', 'float' or 'auto', got {mode!r}")
    values = np.asarray(data, dtype=np.float32)
    if covered_mask is not None:
        values = values[np.asarray(covered_mask, dtype=bool)]
    if textures.needs_float(values):
        big = float(np.abs(values[np.isfinite(values)]).max())
        return "float", f"float: values reach {big:.4g}, beyond half's 65504"
    flat = values.reshape(-1)
    finite = np.isfinite(flat)
    if not finite.all():
        flat = flat[finite]
    norm = err = 0.0
    for start in range(0, len(flat), PRECISION_CHUNK):     # float64 sums without float64 copies of it all
        x = flat[start:start + PRECISION_CHUNK].astype(np.float64)
        d = flat[start:start + PRECISION_CHUNK].astype(np.float16).astype(np.float64) - x
        norm += float(np.dot(x, x))
        err += float(np.dot(d, d))
    if norm == 0.0:
        return "half", "half: every covered value is zero"
    rel = math.sqrt(err / norm)
    if rel > HALF_RELATIVE_RMS:
        return "float", (f"float: half rounding would err by {rel:.3g} relative RMS (> {HALF_RELATIVE_RMS:g}): "
                         "values in half's subnormal range")
    return "half", f"half: range fits and half rounding errs by {rel:.3g} relative RMS"


# --------------------------------------------------------------------------
# inter-reflection


def interreflection_share(t1: np.ndarray, light: np.ndarray, bands: int) -> float:
    r"""Largest share of T1's indirect light in what the direct light gives an open surface.

    .. math::

        \max_t \frac{\sqrt{4\pi}\,\mathrm{lum}(T1_{00}(t))}{\sum_l \|L_l\|\,|z_l|}

    The numerator is the diffuse indirect irradiance ``∫ L_ind max(0, n·ω) dω``
    at the texel; the denominator bounds the unshadowed direct irradiance
    ``Σ_i L_i c_i(n)`` over every n (Cauchy–Schwarz per band, as D of
    :func:`choose_bands`). Glossy indirect is not weighed separately.

    Parameters
    ----------
    t1 : (n, k, 3) array
        Inter-reflection texels, per unit light scale as stored (docs/conventions.md).
    light : (k, 3) array
        The light in T1's units: per unit scale,
        :func:`prtusd.shmath.lighting.light_coefficients`, so the share does not
        depend on the dome's intensity.
    bands : int

    Returns
    -------
    float (0.0 for no texels or no light)
    """
    t1 = np.asarray(t1, dtype=np.float64)
    if not t1.size:
        return 0.0
    direct = float(band_norms(np.asarray(light, dtype=np.float64)[:bands * bands])
                   @ np.abs(zonal.clamped_cosine_zonal(bands)))
    if direct <= 0:
        return 0.0
    indirect = math.sqrt(4.0 * math.pi) * (t1[:, 0, :] @ color.LUMINANCE)
    return float(np.max(np.abs(indirect)) / direct)
