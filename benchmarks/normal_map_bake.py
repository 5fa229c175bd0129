#!/usr/bin/env python3
"""What baking about the normal-mapped normal costs and gains: the bevelled-tile floor under the sky.

    .venv/bin/python benchmarks/normal_map_bake.py                  # 160x90, bake 64² x 64 rays, 3 bakes
    .venv/bin/python benchmarks/normal_map_bake.py --map tilt                                  # a constant tilt

The normal-mapped floor of benchmarks/normal_maps.py (stages/pbr.usda's tiles, ×3 tiling) lit by the
sky alone (no sun: the dome's light is what T0 carries), baked twice in the same run: with the bake's
cosine about the mapped normal (prtusd/bake/normalmap.py, what ``prtusd bake`` does) and, the
baseline, about the interpolated normal (``bend_normals`` switched off in this process). Prints the
median bake time of each and the relative RMSE of each baked frame (``--method diffuse`` and ``tp``)
against ``prtusd reference`` of the normal-mapped floor.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from prtusd import reference
from prtusd.bake import normalmap, pipeline
from prtusd.bake import settings as bake
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing import looks, meshes
from prtusd.testing.meshes import plane
from prtusd.testing.pbrstage import _textures
from prtusd.testing.stages import StageBuilder


def tilt_map(path: Path, x: float = 0.6) -> Path:
    """A constant tangent-space normal (x, 0, √(1 − x²)) as an 8-bit PNG (encoded (n + 1)/2)."""
    px = np.empty((4, 4, 3), np.uint8)
    px[...] = np.round((np.array([x, 0.0, math.sqrt(1.0 - x * x)]) + 1.0) * 0.5 * 255).astype(np.uint8)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(4, 4, 3, "uint8"))
    out.write_image(px)
    out.close()
    return path


def floor(folder: Path, sky: Path, normal_map: bool = True, kind: str = "tiles") -> Path:
    tex = _textures(folder / "textures")
    if kind == "tilt":
        tex["tiles_normal"] = tilt_map(folder / "tilt.png")
    b = StageBuilder(folder / f"floor_{int(normal_map)}.usda")
    mat = b.material("Tiles", roughness=0.5)
    tiling = ((3.0, 3.0), 0.0, (0.0, 0.0))
    looks.texture_input(b, mat, "diffuseColor", tex["tiles_diffuse"], transform=tiling)
    if normal_map:
        looks.texture_input(b, mat, "normal", tex["tiles_normal"], source_color_space="raw",
                            scale=(2, 2, 2, 1), bias=(-1, -1, -1, 0), transform=tiling)
    b.mesh("Floor", plane(2.0), material=mat)
    b.dome(intensity=1.0, texture=sky)
    b.camera(eye=(0.0, 2.2, 2.6), target=(0.0, 0.0, 0.0))
    return b.save()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="160x90")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--bakes", type=int, default=3)
    ap.add_argument("--spp", type=int, default=128)
    ap.add_argument("--map", choices=("tiles", "tilt"), default="tiles",
                    help="the bevelled tiles' map, or a constant 37° tilt (x = 0.6) over the whole floor")
    args = ap.parse_args(argv)
    w, h = map(int, args.size.split("x"))
    kw = dict(width=w, height=h, background="black")
    settings = bake.BakeSettings.fixed(resolution=args.resolution, samples=args.samples, bands=3, jobs=2)
    bend = normalmap.bend_normals
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # a broad, soft sun (the light 3 bands hold; the reference converges on it)
        sky = meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(32, 64, sun_radiance=3.0, sun_angle_deg=30.0))
        stage = floor(folder, sky, kind=args.map)
        ref = reference.render(stage, reference.ReferenceSettings(spp=args.spp, model="diffuse", **kw)).color
        R = ref[..., :3].astype(np.float64)
        flat = reference.render(floor(folder, sky, False, args.map), reference.ReferenceSettings(spp=args.spp, model="diffuse",
                                                                                        **kw)).color
        F = flat[..., :3].astype(np.float64)
        # where the map changes the reference's diffuse by over 10 % (the bevels): the gain is measured there
        bevels = np.linalg.norm(R - F, axis=-1) > 0.1 * np.linalg.norm(F, axis=-1)
        times, errors, frames = {}, {}, {}
        pipeline.bake_stage(str(stage), str(folder / "warm.usda"), settings)      # compile the kernels first
        for name, fn in (("mapped normal", bend), ("interpolated", lambda *a, **k: None)):
            normalmap.bend_normals = fn
            out = folder / f"{name.split()[0]}.usda"
            times[name] = []
            for _ in range(args.bakes):
                t0 = time.perf_counter()
                pipeline.bake_stage(str(stage), str(out), settings, force=True)
                times[name].append(time.perf_counter() - t0)
            for method in ("diffuse", "tp"):
                with Renderer(out, RenderSettings(method=method, **kw), None) as r:
                    c = r.render().color[..., :3].astype(np.float64)
                errors[(name, method)] = math.sqrt(np.sum((c - R) ** 2) / np.sum(R ** 2))
                errors[(name, method, "bevels")] = math.sqrt(np.sum((c - R)[bevels] ** 2) / np.sum(R[bevels] ** 2))
                frames[(name, method)] = c
        normalmap.bend_normals = bend
        flat_out = folder / "flat_baked.usda"          # the same bake of the floor without a map: the error floor
        pipeline.bake_stage(str(folder / "floor_0.usda"), str(flat_out), settings)
        with Renderer(flat_out, RenderSettings(method="diffuse", **kw), None) as r:
            c = r.render().color[..., :3].astype(np.float64)
        flat_error = math.sqrt(np.sum((c - F) ** 2) / np.sum(F ** 2))
    base = statistics.median(times["interpolated"])
    for name in times:
        med = statistics.median(times[name])
        print(f"{name:14s} bake {med:6.2f} s ({med / base:.2f}x)  rel. RMSE vs reference (all / moved pixels): "
              f"diffuse {errors[(name, 'diffuse')]:.3f} / {errors[(name, 'diffuse', 'bevels')]:.3f}, "
              f"tp {errors[(name, 'tp')]:.3f} / {errors[(name, 'tp', 'bevels')]:.3f}")
    print(f"pixels the map moves by > 10 %: {int(bevels.sum())} of {bevels.size}; the map moves the reference by "
          f"{math.sqrt(np.sum((R - F) ** 2) / np.sum(F ** 2)):.3f} relative RMSE")
    print(f"without a map (stage and reference): diffuse {flat_error:.3f}, the error of everything else")
    for method in ("diffuse", "tp"):
        a, b = frames[("mapped normal", method)], frames[("interpolated", method)]
        print(f"{method}: the two bakes' frames differ by {math.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2)):.3f} "
              "relative RMSE")
    return 0


if __name__ == "__main__":
    sys.exit(main())
