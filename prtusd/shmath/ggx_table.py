r"""SH of the GGX lobe as the renderer needs it: tables over (roughness, n·v), split in F0.

What PRT's glossy term consumes per fragment is the BRDF slice **without the
cosine** (T carries it), ``ρ(l) = f_s(v, l)`` of :mod:`prtusd.shmath.ggx`,
projected on SH. Schlick is linear in F0 (``F = F0·(1 − w) + w``), so

.. math::

    \rho = F_0\,\rho_A + \rho_B,\qquad
    \rho_A = (1-w)\,\frac{D G}{4\mu_o\mu_i},\quad
    \rho_B = w\,\frac{D G}{4\mu_o\mu_i}

two tables (split-sum style), each a function of (roughness, μ_o) alone in
the frame of n and v.

The zonal fit
-------------
A GGX reflected lobe is not rotationally symmetric (it stretches at grazing
view) and its peak leaves r toward n. Each entry holds, **per band count B**
(1 … :data:`TABLE_BANDS`), a **dominant direction** ``d``, in the plane of n
and r at angle ``θ_d`` from n toward r, and the zonal coefficients about it,

.. math::

    z_l = \int \rho(l)\,Y_{l0}(d\cdot l)\,d\omega_l,
    \qquad \rho_{lm} \approx \sqrt{4\pi/(2l+1)}\;z_l\,y_{lm}(d)

(:func:`prtusd.shmath.zonal.rotate_zonal`'s convention): per band the L2-best
zonal approximation about d. ``θ_d`` maximizes the energy the fit keeps
inside B bands, ``Σ_{l<B} z_l²`` (:func:`fit_angle`, with F = 1), so it is the
L2-best zonal fit about any axis of that plane; it is shared by both tables.
(The lobe's first-moment direction keeps band 1 exactly but loses up to
twice as much at B ≥ 3: :func:`dominant_angle`.) What the fit loses is
:func:`zonal_loss`, the relative L2 error of the lobe inside the band limit.

The m-complete lobe (what the renderer shades)
----------------------------------------------
The lobe is symmetric about the n–v plane, so its band l spans the l + 1
functions even in that plane, and **l + 1 zonal harmonics about axes in
the plane span them exactly**: with the nested axes ``d_j = cos θ_j·n +
sin θ_j·t`` (t the unit tangent of r, θ_j = :data:`AXIS_ANGLES`, a van der
Corput set on the half circle, so band l uses the first l + 1 and every
prefix is well conditioned: condition ≤ 3.8 up to l = 7), the B-band
projection of ρ_A (ρ_B alike) is

.. math::

    
ho_{A,lm} = \sum_{j \le l} w_{A,lj}\, y_{lm}(d_j)

with per-band weights solved from the projection (:func:`project_axes`;
a zonal harmonic's factor √(4π/(2l+1)) is inside w). Nothing is lost inside the band
limit (no zonal fit), the weights of band l do not depend on B, and a
fragment pays B evaluations of the basis. :func:`lobe_sh_axes` evaluates
it; ``zonal_loss`` measures what the zonal fit above would lose instead.

Quadrature: :func:`prtusd.shmath.ggx.h_quadrature` (GGX's own CDF in h,
Gauss–Legendre × midpoint), ``dω_l = 4(v·h)dω_h``; the measure of
``ρ dω_l`` is then ``G₁(μ_o)·(G₁(μ_i)/μ_i)·(v·h)/(μ_o h_z)`` per node weight.

The stored table
----------------
``ggx_lobe.npz`` next to this module (package data), written by
``benchmarks/ggx_table.py`` (not part of ``make``): ``roughness`` (R,),
``cos_view`` (M,) nodes (:func:`grid`), ``theta_d`` (R, M, B_max) (entry
B − 1 for B bands), ``zonal_a`` and ``zonal_b`` (R, M, B_max, B_max) (entry
``[..., B − 1, l]``), ``axes_a`` and ``axes_b`` (R, M, B_max(B_max+1)/2)
(w_lj at ``l(l+1)/2 + j``), B_max = :data:`TABLE_BANDS`, float32;
:func:`load_table` reads it, :func:`lookup` and :func:`lookup_axes`
interpolate it bilinearly per fragment.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prtusd.shmath import brdf, ggx, triple
from prtusd.shmath.sampling import orthonormal_frames
from prtusd.shmath.sh import eval_basis, expand_bands
from prtusd.shmath.vec import unit

#: Bands the table holds (l ≤ 7).
TABLE_BANDS = 8
#: The stored table.
TABLE_PATH = Path(__file__).with_name("ggx_lobe.npz")
#: Quadrature nodes of the stored table (s × φ of :func:`prtusd.shmath.ggx.h_quadrature`).
TABLE_NODES = (256, 512)


#: The axes of the m-complete lobe, radians from n toward r (module docs): π·(van der Corput base 2 of j).
AXIS_ANGLES = tuple(math.pi * x for x in (0.0, 0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875))


#: Quadrature nodes of the stored axis weights (the projection is converged there to ~1e-4 of the largest weight).
AXIS_NODES = (128, 256)


def axis_count(bands: int) -> int:
    """Weights per lobe for ``bands`` bands: Σ_{l<B} (l + 1)."""
    return bands * (bands + 1) // 2


def axis_directions(theta=AXIS_ANGLES) -> np.ndarray:
    """(J, 3) the axes in the slice frame (n = +Z, r toward −x)."""
    t = np.asarray(theta, np.float64)
    return np.stack([-np.sin(t), np.zeros_like(t), np.cos(t)], axis=1)


def axis_matrix(l: int) -> np.ndarray:
    """(2l+1, l+1) ``y_lm(d_j)``: band l's coefficients of unit weights on its l + 1 axes (w_lj holds the rest)."""
    return eval_basis(axis_directions()[:l + 1], l + 1)[:, l * l:(l + 1) ** 2].T


def grid(n_roughness: int = 33, n_cos: int = 33) -> tuple[np.ndarray, np.ndarray]:
    """Table nodes: roughness uniform on [0, 1]; n·v uniform in √μ on [COS_VIEW_MIN, 1] (dense at grazing)."""
    r = np.linspace(0.0, 1.0, int(n_roughness))
    t = np.linspace(math.sqrt(ggx.COS_VIEW_MIN), 1.0, int(n_cos))
    return r, t * t


def _legendre(x: np.ndarray, bands: int) -> np.ndarray:
    """(…, B) P_l(x) · √((2l+1)/4π): Y_l0 of the angle whose cosine is x."""
    out = np.empty(x.shape + (bands,))
    out[..., 0] = 1.0
    if bands > 1:
        out[..., 1] = x
    for l in range(2, bands):
        out[..., l] = ((2 * l - 1) * x * out[..., l - 1] - (l - 1) * out[..., l - 2]) / l
    return out * np.sqrt((2 * np.arange(bands) + 1) / (4 * math.pi))


def slice_nodes(roughness: float, cos_o: float, nodes=TABLE_NODES):
    """Directions and the measures of ρ_A dω and ρ_B dω at them (n = +Z, v in the x–z plane, +x side).

    Returns
    -------
    l : (K, 3) unit; mass_a, mass_b : (K,) with ``Σ mass·g(l) ≈ ∫ ρ_{A,B}(l)·g(l) dω_l``.
    """
    a = float(ggx.alpha_of(roughness))
    mu = float(max(cos_o, ggx.COS_VIEW_MIN))
    h, w = ggx.h_quadrature(a, *nodes, cos_o=mu)
    v = ggx.view_local(mu)
    vh = h @ v
    l = 2.0 * vh[:, None] * h - v
    keep = (vh > 0.0) & (l[:, 2] > 0.0)
    l, w, vh, hz = l[keep], w[keep], vh[keep], h[keep, 2]
    mass = w * ggx.g1(mu, a) * ggx.g1_over_cos(l[:, 2], a) * vh / (mu * hz)
    ws = ggx.schlick_weight(vh)
    return l, mass * (1.0 - ws), mass * ws


def dominant_angle(l: np.ndarray, mass: np.ndarray) -> float:
    """θ of the first moment ``Σ mass·l`` from n (+Z), positive toward r (−x)."""
    m = mass @ l                                  # m_z > 0: the slice lives above the horizon
    return float(math.atan(-m[0] / m[2]))


def _axis(theta_d: float) -> np.ndarray:
    return np.array([-math.sin(theta_d), 0.0, math.cos(theta_d)])


def _captured(l: np.ndarray, mass: np.ndarray, theta: float, bands: int) -> float:
    z = mass @ _legendre(l @ _axis(theta), bands)
    return float(z @ z)


def fit_angle(l: np.ndarray, mass: np.ndarray, bands: int, theta_r: float) -> float:
    """θ_d in [−0.2, θ_r + 0.2] maximizing ``Σ_{l<B} z_l²`` about it: a 25-point scan, then golden section."""
    grid_t = np.linspace(-0.2, theta_r + 0.2, 25)
    vals = [_captured(l, mass, t, bands) for t in grid_t]
    k = int(np.argmax(vals))
    lo, hi = grid_t[max(k - 1, 0)], grid_t[min(k + 1, grid_t.size - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = _captured(l, mass, a, bands), _captured(l, mass, b, bands)
    for _ in range(30):
        if fa > fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = _captured(l, mass, a, bands)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = _captured(l, mass, b, bands)
    return float(0.5 * (lo + hi))


#: Quadrature nodes the axis search uses (the coefficients then use the table's).
FIT_NODES = (48, 96)


def project(roughness: float, cos_o: float, bands: int = TABLE_BANDS, nodes=TABLE_NODES):
    """One table entry for ``bands`` bands by quadrature: ``(θ_d, z_A (TABLE_BANDS,), z_B (TABLE_BANDS,))``."""
    mu = max(float(cos_o), ggx.COS_VIEW_MIN)
    lf, fa, fb = slice_nodes(roughness, mu, FIT_NODES)
    theta = fit_angle(lf, fa + fb, bands, math.acos(mu))
    l, ma, mb = slice_nodes(roughness, mu, nodes)
    y = _legendre(l @ _axis(theta), TABLE_BANDS)
    return theta, ma @ y, mb @ y


def project_axes(roughness: float, cos_o: float, bands: int = TABLE_BANDS, nodes=TABLE_NODES):
    """The m-complete lobe's weights (module docs) by quadrature: ``w_A, w_B`` (axis_count(bands),)."""
    mu = max(float(cos_o), ggx.COS_VIEW_MIN)
    l, ma, mb = slice_nodes(roughness, mu, nodes)
    y = eval_basis(l, bands)
    out = []
    for mass in (ma, mb):
        rho = mass @ y
        out.append(np.concatenate([np.linalg.lstsq(axis_matrix(b), rho[b * b:(b + 1) ** 2], rcond=None)[0]
                                   for b in range(bands)]))
    return out[0], out[1]


def zonal_loss(roughness: float, cos_o: float, bands: int, f0: float = 1.0, theta_d: float | None = None,
               nodes=TABLE_NODES) -> float:
    r"""Relative L2 error of the zonal fit inside the band limit, ``√(1 − Σ z_l²/Σ ρ_lm²)`` (l < bands).

    ρ = F0·ρ_A + ρ_B; the fit about ``theta_d`` from n toward r (default
    :func:`fit_angle`'s; r itself is at ``acos μ``).
    """
    mu = max(float(cos_o), ggx.COS_VIEW_MIN)
    if theta_d is None:
        lf, fa, fb = slice_nodes(roughness, mu, FIT_NODES)
        theta_d = fit_angle(lf, fa + fb, bands, math.acos(mu))
    l, ma, mb = slice_nodes(roughness, mu, nodes)
    mass = f0 * ma + mb
    z = mass @ _legendre(l @ _axis(float(theta_d)), bands)
    full = mass @ eval_basis(l, bands)
    return float(math.sqrt(max(0.0, 1.0 - np.sum(z * z) / np.sum(full * full))))


def build(n_roughness: int = 33, n_cos: int = 33, nodes=TABLE_NODES, report=None) -> dict:
    """The whole table (see the module docs), by :func:`project` at every node and band count."""
    rough, cos_v = grid(n_roughness, n_cos)
    theta = np.zeros((rough.size, cos_v.size, TABLE_BANDS))
    za = np.zeros((rough.size, cos_v.size, TABLE_BANDS, TABLE_BANDS))
    zb = np.zeros_like(za)
    axes = build_axes(rough, cos_v)
    for i, r in enumerate(rough):
        for j, mu in enumerate(cos_v):
            l, ma, mb = slice_nodes(r, mu, nodes)
            lf, fa, fb = slice_nodes(r, mu, FIT_NODES)
            for b in range(1, TABLE_BANDS + 1):
                theta[i, j, b - 1] = fit_angle(lf, fa + fb, b, math.acos(mu))
                y = _legendre(l @ _axis(theta[i, j, b - 1]), TABLE_BANDS)
                za[i, j, b - 1], zb[i, j, b - 1] = ma @ y, mb @ y
        if report is not None:
            report(i + 1, rough.size)
    f32 = np.float32
    return {"roughness": rough, "cos_view": cos_v, "theta_d": theta.astype(f32), "zonal_a": za.astype(f32),
            "zonal_b": zb.astype(f32), **axes, "nodes": np.asarray(nodes)}


def build_axes(rough: np.ndarray, cos_v: np.ndarray, nodes=AXIS_NODES) -> dict:
    """``axes_a``, ``axes_b`` (R, M, axis_count(TABLE_BANDS)) float32: :func:`project_axes` at every node."""
    wa = np.zeros((rough.size, cos_v.size, axis_count(TABLE_BANDS)))
    wb = np.zeros_like(wa)
    for i, r in enumerate(rough):
        for j, mu in enumerate(cos_v):
            wa[i, j], wb[i, j] = project_axes(r, mu, TABLE_BANDS, nodes)
    return {"axes_a": wa.astype(np.float32), "axes_b": wb.astype(np.float32)}


@dataclass(frozen=True)
class LobeTable:
    """The stored table (module docs)."""

    roughness: np.ndarray
    cos_view: np.ndarray
    theta_d: np.ndarray
    zonal_a: np.ndarray
    zonal_b: np.ndarray
    axes_a: np.ndarray
    axes_b: np.ndarray


@functools.lru_cache(maxsize=2)
def load_table(path: str | None = None) -> LobeTable:
    """The table of ``path`` (default :data:`TABLE_PATH`)."""
    with np.load(TABLE_PATH if path is None else path) as f:
        return LobeTable(*(np.array(f[k]) for k in ("roughness", "cos_view", "theta_d", "zonal_a", "zonal_b",
                                                     "axes_a", "axes_b")))


def _locate(nodes: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.clip(x, nodes[0], nodes[-1])
    i = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, nodes.size - 2)
    return i, (x - nodes[i]) / (nodes[i + 1] - nodes[i])


def lookup(roughness, cos_o, bands: int, table: LobeTable | None = None):
    """Bilinear table values for ``bands`` bands at (N,) roughness and n·v: ``θ_d (N,), z_A, z_B (N, bands)``.

    n·v is interpolated in √μ (the node spacing); both are clipped to the table's range.
    """
    t = load_table() if table is None else table
    bilerp = _table_interpolator(t, roughness, cos_o, bands)
    b = bands - 1
    return (bilerp(t.theta_d[..., b].astype(np.float64)), bilerp(t.zonal_a[..., b, :bands].astype(np.float64)),
            bilerp(t.zonal_b[..., b, :bands].astype(np.float64)))


def _table_interpolator(t: LobeTable, roughness, cos_o, bands: int):
    """The bilinear interpolation of (R, M, …) table arrays at (N,) roughness and n·v (in √μ), clipped."""
    if not 1 <= bands <= TABLE_BANDS:
        raise ValueError(f"the GGX lobe table holds 1 to {TABLE_BANDS} bands, {bands} asked")
    r = np.atleast_1d(np.asarray(roughness, np.float64))
    mu = np.atleast_1d(np.asarray(cos_o, np.float64))
    r, mu = np.broadcast_arrays(r, mu)
    i, fr = _locate(t.roughness, r)
    j, fm = _locate(np.sqrt(t.cos_view), np.sqrt(np.clip(mu, 0.0, 1.0)))

    def bilerp(a):
        w = [(1 - fr) * (1 - fm), (1 - fr) * fm, fr * (1 - fm), fr * fm]
        cells = [a[i, j], a[i, j + 1], a[i + 1, j], a[i + 1, j + 1]]
        if a.ndim == 3:
            w = [x[:, None] for x in w]
        return sum(x * c for x, c in zip(w, cells))
    return bilerp


def lookup_axes(roughness, cos_o, bands: int, table: LobeTable | None = None):
    """Bilinear m-complete weights for ``bands`` bands at (N,) roughness and n·v: ``w_A, w_B (N, axis_count)``."""
    t = load_table() if table is None else table
    bilerp = _table_interpolator(t, roughness, cos_o, bands)
    n = axis_count(bands)
    return bilerp(t.axes_a[..., :n].astype(np.float64)), bilerp(t.axes_b[..., :n].astype(np.float64))


def reflection_tangent(n: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) the unit tangent of r = reflect(−v, n) (any tangent at v = n), v clamped as the lobe is."""
    v = ggx.clamp_view(n, v)
    mu = np.sum(n * v, axis=1, keepdims=True)
    fallback, _ = orthonormal_frames(n)
    return unit(mu * n - v, fallback)


def lobe_sh_axes(n: np.ndarray, v: np.ndarray, roughness, f0: np.ndarray, bands: int,
                 table: LobeTable | None = None) -> np.ndarray:
    r"""Per-point SH of the m-complete GGX slice, RGB: ``ρ_lm,c = Σ_{j≤l} (F0_c w_A,lj + w_B,lj)·y_lm(d_j)``.

    Arguments and result as :func:`lobe_sh` (module docs, "The m-complete lobe").
    """
    n = unit(np.atleast_2d(np.asarray(n, np.float64)))
    v = unit(np.atleast_2d(np.asarray(v, np.float64)))
    n, v = (np.ascontiguousarray(x) for x in np.broadcast_arrays(n, v))
    mu = np.sum(n * ggx.clamp_view(n, v), axis=1)
    wa, wb = lookup_axes(np.broadcast_to(np.asarray(roughness, np.float64), mu.shape), mu, bands, table)
    f0 = np.broadcast_to(np.asarray(f0, np.float64), (n.shape[0], 3))
    tang = reflection_tangent(n, v)
    out = np.zeros((n.shape[0], bands * bands, 3))
    for j in range(bands):
        th = AXIS_ANGLES[j]
        y = eval_basis(math.cos(th) * n + math.sin(th) * tang, bands)                     # (N, B²)
        for b in range(j, bands):
            k = axis_count(b) + j
            w = f0 * wa[:, k, None] + wb[:, k, None]                                        # (N, 3)
            out[:, b * b:(b + 1) ** 2] += y[:, b * b:(b + 1) ** 2, None] * w[:, None, :]
    return out


def dominant_direction(n: np.ndarray, v: np.ndarray, theta_d: np.ndarray) -> np.ndarray:
    """(N, 3) unit ``d = cos θ_d·n + sin θ_d·t``, t the unit tangent of r = reflect(−v, n) (any at v = n)."""
    n = np.asarray(n, np.float64)
    v = ggx.clamp_view(n, np.asarray(v, np.float64))
    mu = np.sum(n * v, axis=1, keepdims=True)
    fallback, _ = orthonormal_frames(n)                 # any tangent at v = n (θ_d = 0 there)
    tang = unit(mu * n - v, fallback)                   # r − (r·n)n = −(v − (v·n)n)
    th = np.asarray(theta_d, np.float64)[:, None]
    return np.cos(th) * n + np.sin(th) * tang


def lobe_sh(n: np.ndarray, v: np.ndarray, roughness, f0: np.ndarray, bands: int,
            table: LobeTable | None = None) -> np.ndarray:
    r"""Per-point SH of the GGX slice from the table, RGB: ``ρ_lm,c = √(4π/(2l+1))·(F0_c z_A,l + z_B,l)·y_lm(d)``.

    Parameters
    ----------
    n, v : (N, 3) unit normals and directions toward the viewer.
    roughness : float or (N,)
    f0 : (3,) or (N, 3)
    bands : int, ≤ :data:`TABLE_BANDS`

    Returns
    -------
    (N, B², 3) float64
    """
    n = np.atleast_2d(np.asarray(n, np.float64))
    v = np.atleast_2d(np.asarray(v, np.float64))
    mu = np.sum(n * ggx.clamp_view(n, v), axis=1)
    theta, za, zb = lookup(np.broadcast_to(np.asarray(roughness, np.float64), mu.shape), mu, bands, table)
    f0 = np.broadcast_to(np.asarray(f0, np.float64), (n.shape[0], 3))
    scale = np.sqrt(4 * math.pi / (2 * np.arange(bands) + 1))
    z = f0[:, None, :] * za[:, :, None] + zb[:, :, None]                     # (N, B, 3)
    z = z * scale[None, :, None]
    y = eval_basis(dominant_direction(n, v, theta), bands)                    # (N, B²)
    return y[:, :, None] * np.moveaxis(expand_bands(np.moveaxis(z, 1, -1)), -1, 1)


def shade_table(L: np.ndarray, T: np.ndarray, n: np.ndarray, v: np.ndarray, material, *,
                albedo: np.ndarray | None = None, table: LobeTable | None = None) -> np.ndarray:
    r"""The renderer's GGX shading expression in float64 (``LOBE_GGX 1`` of ``glsl/prt.glsl``).

    ``Lo = (1−m)(1−F)·albedo/π·Σ_i L_i T_i + F0·Σ C L T ρ_A + Σ C L T ρ_B``,
    ``F = Schlick(F0, n·v)`` at the clamped n·v, ρ_A and ρ_B the table's m-complete
    lobe (:func:`lobe_sh_axes` with F0 = 0 and the difference at F0 = 1). A clearcoat
    (:func:`prtusd.shmath.brdf.clearcoat`, weight c > 0) adds ``c·Σ C L T ρ_c``, ρ_c the
    same lobe at ``clearcoatRoughness`` and the clearcoat's F0 (white: one lobe for
    every channel). Arguments as :func:`prtusd.shmath.brdf.shade_reference`; returns (N, 3) float64.
    """
    L = np.asarray(L, np.float64)
    T2 = np.atleast_2d(np.asarray(T, np.float64))
    n2 = unit(np.atleast_2d(np.asarray(n, np.float64)))
    v2 = unit(np.atleast_2d(np.asarray(v, np.float64)))
    count = max(T2.shape[0], n2.shape[0], v2.shape[0])
    T2, n2, v2 = (np.broadcast_to(x, (count, x.shape[1])) for x in (T2, n2, v2))
    bands = int(round(math.sqrt(L.shape[0])))
    a = np.broadcast_to(np.asarray(material.diffuse_color if albedo is None else albedo, np.float64), (count, 3))
    f0 = brdf.fresnel_f0(material, a)
    F = brdf.schlick(f0, np.sum(n2 * ggx.clamp_view(n2, v2), axis=1))
    diffuse = brdf.diffuse_weight(material, F) * a / math.pi * (T2 @ L)
    rho_b = lobe_sh_axes(n2, v2, material.roughness, np.zeros(3), bands, table)[..., 0]
    rho_a = lobe_sh_axes(n2, v2, material.roughness, np.ones(3), bands, table)[..., 0] - rho_b
    out = diffuse + f0 * triple.triple_product(L, T2, rho_a) + triple.triple_product(L, T2, rho_b)
    weight, rough_c, f0_c = brdf.clearcoat(material)
    if weight > 0.0:
        rho_c = lobe_sh_axes(n2, v2, rough_c, np.full(3, f0_c), bands, table)[..., 0]
        out = out + weight * triple.triple_product(L, T2, rho_c)
    return out
