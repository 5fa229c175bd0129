"""Adaptive sampling of T0: rays saved, throughput and error against a long fixed bake.

    .venv/bin/python benchmarks/adaptive.py [--stage stages/demo.usda] [--sphere] [--resolution 256]
        [--samples 256] [--reference 2048] [--tolerances 0.01 0.005 0.002] [--subset 512] [--jobs N]

For every mesh of the stage (and, with ``--sphere``, of
:func:`prtusd.testing.stages.sphere_over_plane`), at ``--resolution`` with fresh
xatlas UVs, :func:`prtusd.bake.transfer.transfer_tile` over all covered texels in
:data:`prtusd.bake.settings.TILE_TEXELS` tiles on ``--jobs`` threads:

- ``fixed``: every texel ``--samples`` rays;
- ``tol X``: adaptive with tolerance X and the default first round
  ``n0 = max(16, samples // 8)``; ``tol X n0=M``: the same with
  ``min_samples = ceil(0.89 / X)`` (where that is under the cap), the
  first-round size above which a texel whose n0 rays all missed an
  occluder errs by less than X on T_00 (``bake.transfer_tile``'s notes).

Columns: rays per texel (mean), rays saved against the fixed bake, Mrays/s
(rays traced ÷ wall time of the tiles: SH evaluation and sums included),
that wall time,
the RMS and max error over all coefficients of up to ``--subset`` evenly
spread texels against a ``--reference``-ray fixed bake of the same texels
(another seed, so its error is independent), and that reference's own RMS
standard error (its i.i.d. noise estimate: an upper bound on the floor
under every RMS figure). ``stop@n0`` is the share of texels that stopped
after the first round with zero observed variance.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def mesh_inputs(scene, resolution: int):
    """Per mesh: (path, positions, geo normals, normals, texel indices, prim key) of its covered texels."""
    from prtusd.geometry import gbuffer
    from prtusd.geometry import uv_atlas as uvmod
    from prtusd.shmath import sampling

    out = []
    for mesh in scene.meshes:
        g = gbuffer.rasterize(mesh, uvmod.generate_uvs(mesh, resolution).uv, resolution)
        flat = np.flatnonzero(g.mask.ravel())
        out.append((mesh.path, g.position.reshape(-1, 3)[flat], g.geo_normal.reshape(-1, 3)[flat],
                    g.normal.reshape(-1, 3)[flat].astype(np.float64), flat.astype(np.int64),
                    sampling.string_key(mesh.path)))
    return out


def bake_texels(tracer, inputs, index, samples: int, bands: int, seed: int, pool, **kw):
    """transfer_tile over ``index`` (covered-texel positions) in fixed tiles; (array, seconds)."""
    from prtusd.bake import settings as bake
    from prtusd.bake import transfer
    from prtusd.shmath import zonal as zonal_m

    _, pos, geo, nrm, flat, key = inputs
    zonal = zonal_m.clamped_cosine_zonal(bands)

    def work(start):
        sl = index[start:start + bake.TILE_TEXELS]
        return transfer.transfer_tile(tracer, pos[sl], geo[sl], nrm[sl].copy(), flat[sl], samples, bands, seed, key,
                                  zonal, **kw)
    t0 = time.perf_counter()
    parts = list(pool.map(work, range(0, len(index), bake.TILE_TEXELS)))
    return np.concatenate(parts), time.perf_counter() - t0


def run_stage(label: str, stage: str, args, pool) -> list[dict]:
    from prtusd.bake import transfer
    from prtusd.geometry.raytrace import Tracer
    from prtusd.usd import stage as scenemod

    scene = scenemod.read_scene(stage)
    tracer = Tracer(scene)
    bands = args.bands
    rows = []
    for inputs in mesh_inputs(scene, args.resolution):
        count = len(inputs[4])
        every = np.arange(count)
        subset = np.unique(np.linspace(0, count - 1, min(args.subset, count)).astype(np.int64))
        ref, _ = bake_texels(tracer, inputs, subset, args.reference, bands, args.seed + 1, pool)
        ref_c, ref_nu, _ = transfer.split_tile(ref, bands)
        ref_se = math.sqrt(ref_nu.sum() / ref_c.size)
        modes = [("fixed", {})]
        for tol in args.tolerances:
            modes.append((f"tol {tol:g}", {"tolerance": tol}))
            safe = math.ceil(0.89 / tol)
            if safe < args.samples:
                modes.append((f"tol {tol:g} n0={safe}", {"tolerance": tol, "min_samples": safe}))
        for name, kw in modes:
            arr, seconds = bake_texels(tracer, inputs, every, args.samples, bands, args.seed, pool, **kw)
            coeffs, noise, rays = transfer.split_tile(arr, bands)
            n0 = kw.get("min_samples", min(args.samples, max(16, args.samples // 8)))
            err = coeffs[subset].astype(np.float64) - ref_c
            rows.append({
                "stage": label, "mesh": inputs[0].rsplit("/", 1)[-1], "texels": count, "mode": name,
                "rays_per_texel": float(rays.mean()), "saved": 1.0 - rays.sum() / (count * args.samples),
                "mrays_s": rays.sum() / seconds / 1e6, "seconds": seconds, "rms": float(np.sqrt(np.mean(err ** 2))),
                "max": float(np.abs(err).max()), "ref_se": ref_se,
                "stop_n0": float(np.mean((rays == n0) & (noise.sum(axis=1) == 0))) if kw else float("nan"),
            })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default=str(ROOT / "stages" / "demo.usda"))
    ap.add_argument("--sphere", action="store_true", help="also the sphere over a floor (stagegen)")
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--samples", type=int, default=256, help="fixed count and adaptive cap")
    ap.add_argument("--bands", type=int, default=5)
    ap.add_argument("--reference", type=int, default=2048, help="rays of the reference bake")
    ap.add_argument("--tolerances", type=float, nargs="+", default=[0.01, 0.005, 0.002])
    ap.add_argument("--subset", type=int, default=512, help="texels per mesh compared with the reference")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()

    import prtusd  # noqa: F401  (schema registration before any stage opens)
    from prtusd.testing import stages as stagegen

    rows = []
    with ThreadPoolExecutor(args.jobs) as pool, tempfile.TemporaryDirectory() as tmp:
        rows += run_stage(Path(args.stage).stem, args.stage, args, pool)
        if args.sphere:
            rows += run_stage("sphere", str(stagegen.sphere_over_plane(Path(tmp) / "sphere.usda")), args, pool)

    print(f"resolution {args.resolution}, cap {args.samples} rays, {args.bands} bands, reference "
          f"{args.reference} rays (seed {args.seed + 1}), {args.jobs} threads")
    head = (f"{'stage':8} {'mesh':8} {'texels':>6} {'mode':18} {'rays/tx':>7} {'saved':>6} {'Mrays/s':>7} "
            f"{'wall s':>6} {'RMS err':>8} {'max err':>8} {'ref SE':>8} {'stop@n0':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        stop = "" if math.isnan(r["stop_n0"]) else f"{r['stop_n0']:.0%}"
        print(f"{r['stage']:8} {r['mesh']:8} {r['texels']:6d} {r['mode']:18} {r['rays_per_texel']:7.1f} "
              f"{r['saved']:6.1%} {r['mrays_s']:7.2f} {r['seconds']:6.2f} {r['rms']:8.5f} {r['max']:8.4f} "
              f"{r['ref_se']:8.5f} {stop:>7}")
    totals = {}
    for r in rows:
        t = totals.setdefault(r["mode"], [0.0, 0.0])
        t[0] += r["rays_per_texel"] * r["texels"]
        t[1] += r["seconds"]
    rays0, wall0 = totals["fixed"]
    print("over every mesh, against fixed: " + ", ".join(
        f"{m}: {1 - v[0] / rays0:.1%} rays saved, {v[1] / wall0:.2f}x the time"
        for m, v in totals.items() if m != "fixed"))


if __name__ == "__main__":
    main()
