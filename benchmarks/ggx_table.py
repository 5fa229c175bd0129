#!/usr/bin/env python3
"""Write prtusd/shmath/ggx_lobe.npz (the GGX lobe's SH tables) and measure what the zonal fit and the lookup lose.

    .venv/bin/python benchmarks/ggx_table.py                 # build the table (33 × 33 nodes), then measure
    .venv/bin/python benchmarks/ggx_table.py --measure-only  # the loss figures of the stored table

The table is :func:`prtusd.shmath.ggx_table.build` at its default grid and
quadrature (:data:`prtusd.shmath.ggx_table.TABLE_NODES`); ``make`` does not run
this. Printed afterwards:

- **Zonal fit loss**: :func:`prtusd.shmath.ggx_table.zonal_loss`, the relative
  L2 error of the zonal fit inside the band limit (F = 1), about the
  fitted d (the table's), the lobe's first-moment direction and the
  reflection r (a zonal lobe centred as the Phong lobe is), at bands 3, 5, 8.
- **Shading**: what that costs the glossy term under l ≤ 2 lights with the
  unshadowed T, next to the band limit's own error and to the m-complete
  lobe the renderer shades (the table's axis weights, interpolated at the
  node: :func:`measure_shading`).
- **Interpolation**: the largest relative error of the bilinear lookup at
  cell midpoints against a fresh projection, per roughness row sampled.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from prtusd.core.output import atomic_output
from prtusd.shmath import ggx_table as gt
from prtusd.shmath import ggx, sh, triple, zonal

ROUGH = (0.1, 0.2, 0.4, 0.7, 1.0)
COS = (1.0, 0.7, 0.4, 0.2, 0.05)
BANDS = (3, 5, 8)


def measure_loss() -> None:
    print("zonal fit loss (relative L2 of the lobe inside the band limit, F = 1): about the fitted d / the "
          "first-moment direction / r")
    print("| roughness | n·v | " + " | ".join(f"B={b} d / moment / r" for b in BANDS) + " |")
    print("|---|---|" + "---|" * len(BANDS))
    for r in ROUGH:
        for mu in COS:
            cells = []
            l, ma, mb = gt.slice_nodes(r, mu)
            moment = gt.dominant_angle(l, ma + mb)
            for b in BANDS:
                ld = gt.zonal_loss(r, mu, b)
                lm = gt.zonal_loss(r, mu, b, theta_d=moment)
                lr = gt.zonal_loss(r, mu, b, theta_d=math.acos(mu))
                cells.append(f"{100 * ld:.1f}% / {100 * lm:.1f}% / {100 * lr:.1f}%")
            print(f"| {r} | {mu} | " + " | ".join(cells) + " |")


def measure_shading(n_lights: int = 32) -> None:
    """The glossy term ∫ L·max(0, n·ω)·ρ under random l ≤ 2 lights, unshadowed T, F0 = 1.

    exact: quadrature of the slice; PRT: Σ C L T ρ with ρ the full B-band
    projection (band limit) or the table's zonal fit about d (zonal fit).
    """
    rng = np.random.default_rng(1)
    lights = rng.normal(size=(n_lights, 9))
    lights[:, 0] = 3.0 + np.abs(lights[:, 0])            # a positive mean, as a dome's
    print("glossy term under l ≤ 2 lights, unshadowed T, F = Schlick(1): relative RMS error over "
          f"{n_lights} lights; band limit (full ρ_B vs exact) / zonal fit (zonal vs full ρ_B) / "
          "m-complete lobe from the table (vs full ρ_B)")
    print("| roughness | n·v | " + " | ".join(f"B={b}" for b in BANDS) + " |")
    print("|---|---|" + "---|" * len(BANDS))
    for r in ROUGH:
        for mu in COS:
            l, ma, mb = gt.slice_nodes(r, mu)
            mass = ma + mb
            exact = (mass * np.maximum(l[:, 2], 0.0)) @ sh.eval_basis(l, 3) @ lights.T     # (lights,)
            cells = []
            for b in BANDS:
                L = np.zeros((b * b, n_lights))
                L[:9] = lights.T
                T = zonal.unshadowed_transfer(np.array([[0.0, 0.0, 1.0]]), b)[0]
                full = mass @ sh.eval_basis(l, b)
                th, za, zb = gt.project(r, mu, b)
                zfit = zonal.rotate_zonal((za + zb)[:b], np.array([[-math.sin(th), 0.0, math.cos(th)]]))[0]
                wa, wb = gt.lookup_axes(r, mu, b)
                w = (wa + wb)[0]
                axes = np.concatenate([gt.axis_matrix(k) @ w[gt.axis_count(k):gt.axis_count(k + 1)]
                                       for k in range(b)])
                lo_full = triple.triple_product(L, T, full)
                lo_zonal = triple.triple_product(L, T, zfit)
                lo_axes = triple.triple_product(L, T, axes)
                ref = math.sqrt(np.mean(exact ** 2))
                e_band = math.sqrt(np.mean((lo_full - exact) ** 2)) / ref
                e_zonal = math.sqrt(np.mean((lo_zonal - lo_full) ** 2)) / ref
                e_axes = math.sqrt(np.mean((lo_axes - lo_full) ** 2)) / ref
                cells.append(f"{100 * e_band:.1f}% / {100 * e_zonal:.1f}% / {100 * e_axes:.2f}%")
            print(f"| {r} | {mu} | " + " | ".join(cells) + " |")


def measure_lobes(f0: float = 0.8) -> None:
    """The glossy term of a point seen at n·v with p(μ) = 2μ (a sphere's pixels), unshadowed T, 6 l ≤ 2 lights:
    relative RMS error against quadrature of the renderer's m-complete lobe (table, interpolated) and, in
    (), the zonal fit, roughness × bands."""
    mus = np.sqrt((np.arange(24) + 0.5) / 24)
    rng = np.random.default_rng(0)
    lights = [np.concatenate([[3.5], rng.normal(size=3) * 0.8, rng.normal(size=5) * 0.35]) for _ in range(6)]
    print(f"glossy term, unshadowed T, F0 = {f0}, n·v over a sphere's pixels: m-complete lobe (zonal fit)")
    print("| roughness | " + " | ".join(f"B={b}" for b in range(3, 9)) + " |")
    print("|---|" + "---|" * 6)
    n = np.array([[0.0, 0.0, 1.0]])
    for rough in (0.1, 0.2, 0.4, 0.7, 1.0):
        cells = []
        for b in range(3, 9):
            T = zonal.unshadowed_transfer(n, b).astype(np.float64)[0]
            rows = []
            for mu in mus:
                l, ma, mb = gt.slice_nodes(rough, mu, gt.AXIS_NODES)
                mass = f0 * ma + mb
                v = ggx.view_local(mu)[None]
                axes = gt.lobe_sh_axes(n, v, rough, np.full(3, f0), b)[0, :, 0]
                zfit = gt.lobe_sh(n, v, rough, np.full(3, f0), b)[0, :, 0]
                for light in lights:
                    L = np.zeros(b * b)
                    L[:9] = light
                    exact = np.sum(mass * (sh.eval_basis(l, 3) @ light) * l[:, 2])
                    rows.append((exact, float(np.ravel(triple.triple_product(L, T, axes))[0]),
                                 float(np.ravel(triple.triple_product(L, T, zfit))[0])))
            a = np.array(rows)
            rms = math.sqrt(np.mean(a[:, 0] ** 2))
            e = [math.sqrt(np.mean((a[:, c] - a[:, 0]) ** 2)) / rms for c in (1, 2)]
            cells.append(f"{100 * e[0]:.1f}% ({100 * e[1]:.0f}%)")
        print(f"| {rough} | " + " | ".join(cells) + " |", flush=True)


def measure_axes_interpolation(table) -> None:
    """The m-complete lobe's only loss inside the band limit: its bilinear lookup between nodes."""
    print("m-complete lobe: bilinear lookup at cell midpoints vs fresh projection (relative L2 of ρ, F0 = 0.04 "
          "and 1, B = 8)")
    r_nodes, mu_nodes = table.roughness, np.sqrt(table.cos_view)
    for i in (1, 3, 6, 12, 22, 31):
        r = 0.5 * (r_nodes[i] + r_nodes[i + 1])
        worst = 0.0
        for j in (0, 2, 8, 16, 31):
            mu = (0.5 * (mu_nodes[j] + mu_nodes[j + 1])) ** 2
            fa, fb = gt.project_axes(r, mu, 8, gt.AXIS_NODES)
            ia, ib = (x[0] for x in gt.lookup_axes(r, mu, 8, table))
            for f0 in (0.04, 1.0):
                def rho(w):
                    return np.concatenate([gt.axis_matrix(k) @ w[gt.axis_count(k):gt.axis_count(k + 1)]
                                           for k in range(8)])
                exact, interp = rho(f0 * fa + fb), rho(f0 * ia + ib)
                worst = max(worst, float(np.linalg.norm(interp - exact) / np.linalg.norm(exact)))
        print(f"  roughness {r:.3f}: {100 * worst:.2f}%")


def measure_interpolation(table) -> None:
    print("bilinear lookup at cell midpoints vs fresh projection (max |Δz| / max |z|, F0 = 0.04 and 1, B = 5)")
    r_nodes, mu_nodes = table.roughness, np.sqrt(table.cos_view)
    for i in (1, 3, 6, 12, 22, 31):
        r = 0.5 * (r_nodes[i] + r_nodes[i + 1])
        worst = 0.0
        for j in (0, 2, 8, 16, 31):
            mu = (0.5 * (mu_nodes[j] + mu_nodes[j + 1])) ** 2
            th, za, zb = gt.project(r, mu, 5)
            th_i, za_i, zb_i = gt.lookup(r, mu, 5, table)
            for f0 in (0.04, 1.0):
                z, zi = f0 * za[:5] + zb[:5], f0 * za_i[0] + zb_i[0]
                worst = max(worst, float(np.abs(z - zi).max() / np.abs(z).max()))
        print(f"  roughness {r:.3f}: {100 * worst:.2f}%")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--measure-only", action="store_true")
    args = ap.parse_args(argv)
    if not args.measure_only:
        started = time.perf_counter()
        table = gt.build(report=lambda i, n: print(f"  row {i}/{n}", file=sys.stderr, flush=True))
        with atomic_output(gt.TABLE_PATH) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **table)
        print(f"wrote {gt.TABLE_PATH} in {time.perf_counter() - started:.0f} s")
        gt.load_table.cache_clear()
    measure_loss()
    measure_shading()
    measure_interpolation(gt.load_table())
    measure_axes_interpolation(gt.load_table())
    measure_lobes()
    return 0


if __name__ == "__main__":
    sys.exit(main())
