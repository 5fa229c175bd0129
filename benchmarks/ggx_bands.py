#!/usr/bin/env python3
"""The GGX lobe's roughness × bands table: TPFL against ``prtusd reference`` on the metal ball, with bytes and FPS.

    .venv/bin/python benchmarks/ggx_bands.py --out /tmp/ggx_bands          # the docs' table (cached in --out)
    .venv/bin/python benchmarks/ggx_bands.py --roughness 0.4 --bands 3,5 --ref-spp 64 --width 160   # quick

Scene: :mod:`prtusd.testing.metalball` (a metal ball, r 1, 0.25 above a
2-triangle floor, under a dome band-limited to l ≤ 2). One bake per band
count (``BakeSettings.fixed``: ``--resolution``² texels, ``--samples`` rays,
half), shared by every roughness: T0 holds no material, so each roughness is
a layer over the bake that sets the ball's ``inputs:roughness`` (what an
artist's edit does; nothing goes stale). One reference per roughness
(``--ref-spp``, its per-pixel standard error kept), cached in ``--out``.

Printed, per roughness and band count: the relative RMSE over the ball's
pixels (silhouette excluded, :func:`prtusd.testing.metalball.ball_mask`)
with the reference's noise removed (:func:`~prtusd.testing.metalball.ball_error`),
and the band count the rule picks: **the smallest B within 1.25× of the
row's best**. Beside it, measured in the same run: the Phong lobe (TPFL
``--lobe phong``) at each band count, the baseline the GGX lobe replaces.
Per band count: the transfer textures' bytes (as stored, both meshes) and
TPFL's frames per second with either lobe (median of ``--frames`` frames
after a warm-up, at ``--width``, on whatever OpenGL the machine has; the
Phong lobe is the baseline of the GGX lobe's per-fragment table and B basis
evaluations).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from pxr import Sdf  # noqa: E402

from prtusd import reference  # noqa: E402
from prtusd.bake import pipeline  # noqa: E402
from prtusd.bake import settings as bake  # noqa: E402
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.testing import metalball  # noqa: E402

PICK_RATIO = 1.25


def look(base: Path, out: Path, roughness: float) -> Path:
    """A layer over ``base`` that sets the ball's roughness."""
    layer = Sdf.Layer.CreateNew(str(out))
    layer.subLayerPaths.append(base.name)
    shader = Sdf.CreatePrimInLayer(layer, "/World/Looks/SphereMat/PreviewSurface")
    shader.specifier = Sdf.SpecifierOver
    for p in ("/World", "/World/Looks", "/World/Looks/SphereMat"):
        layer.GetPrimAtPath(p).specifier = Sdf.SpecifierOver
    attr = Sdf.AttributeSpec(shader, "inputs:roughness", Sdf.ValueTypeNames.Float)
    attr.default = float(roughness)
    layer.Save()
    return out


def texture_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*.exr"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/prtusd_ggx_bands")
    ap.add_argument("--roughness", default="0.2,0.4,0.7,1.0")
    ap.add_argument("--bands", default="3,4,5,6,7,8")
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--ref-spp", type=int, default=512)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rough = [float(x) for x in args.roughness.split(",")]
    bands = [int(x) for x in args.bands.split(",")]
    stage = metalball.metal_ball(out / "ball.usda", 0.5)
    refs = {}
    for r in rough:
        path = out / f"ref-r{r}-w{args.width}-s{args.ref_spp}.npz"
        if not path.is_file():
            img = reference.render(str(look(stage, out / f"look-r{r}.usda", r)),
                                   reference.ReferenceSettings(width=args.width, spp=args.ref_spp, background="black",
                                                               jobs=args.jobs, seed=1))
            np.savez(path, color=img.color, stderr=img.stderr)
            print(f"reference r={r}: {img.seconds:.0f} s", file=sys.stderr, flush=True)
        with np.load(path) as z:
            refs[r] = (z["color"], z["stderr"])
    h, w = refs[rough[0]][0].shape[:2]
    mask = metalball.ball_mask(stage, w, h)
    err = {}
    cost = {}
    with GLContext() as gl:
        for b in bands:
            baked = out / f"baked-b{b}-r{args.resolution}-s{args.samples}.usda"
            if not baked.is_file():
                t0 = time.perf_counter()
                pipeline.bake_stage(str(stage), str(baked), bake.BakeSettings.fixed(
                    resolution=args.resolution, samples=args.samples, bands=b, precision="half", seed=0,
                    jobs=args.jobs, time=None))
                print(f"bake B={b}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            fps = {}
            for r in rough:
                layer = look(baked, out / f"look-b{b}-r{r}.usda", r)
                for lobe in ("ggx", "phong"):
                    rs = RenderSettings(width=w, height=h, method="tpfl", lobe=lobe, background="black")
                    with Renderer(str(layer), rs, gl=gl) as ren:
                        frame = ren.render(aovs=("color",)).color
                        if lobe not in fps:
                            walls = []
                            for _ in range(args.frames):
                                t0 = time.perf_counter()
                                ren.render(aovs=("color",))
                                walls.append(time.perf_counter() - t0)
                            fps[lobe] = 1.0 / statistics.median(walls)
                    err[r, b, lobe] = metalball.ball_error(frame, refs[r][0], mask, refs[r][1])[1]
            cost[b] = (texture_bytes(Path(str(baked).replace(".usda", ".textures"))), fps)
    noise = {r: float(np.sqrt(np.mean(refs[r][1][..., :3][mask] ** 2)) / np.sqrt(np.mean(refs[r][0][..., :3][mask] ** 2)))
             for r in rough}
    print(f"TPFL (GGX lobe) vs prtusd reference, metal ball, {w}x{h}, {args.resolution}² texels, {args.samples} rays, "
          f"reference {args.ref_spp} spp; relative RMSE over the ball, reference noise removed; Phong lobe in ()")
    print("| roughness | " + " | ".join(f"B={b}" for b in bands) + " | pick (≤ 1.25× best) | ref noise |")
    print("|---|" + "---|" * len(bands) + "---|---|")
    for r in rough:
        row = [err[r, b, "ggx"] for b in bands]
        best = min(row)
        pick = next(b for b, e in zip(bands, row) if e <= PICK_RATIO * best)
        cells = [f"{100 * err[r, b, 'ggx']:.2f}% ({100 * err[r, b, 'phong']:.1f}%)" for b in bands]
        print(f"| {r} | " + " | ".join(cells) + f" | {pick} | {100 * noise[r]:.2f}% |")
    print("| MB (stored) | " + " | ".join(f"{cost[b][0] / 2 ** 20:.2f}" for b in bands) + " | | |")
    print("| TPFL FPS GGX (Phong) | " + " | ".join(f"{cost[b][1]['ggx']:.1f} ({cost[b][1]['phong']:.1f})"
                                                  for b in bands) + " | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
