#!/usr/bin/env python3
"""What a normal map costs and gains in the renderer: a bevelled-tile floor under a sun and the sky.

    .venv/bin/python benchmarks/normal_maps.py                      # 256x144, 9 frames, reference 128 spp
    .venv/bin/python benchmarks/normal_maps.py --size 480x270 --frames 15 --spp 256

The floor of stages/pbr.usda (prtusd/testing/pbrstage.py: diffuse, roughness and a tangent-space normal
map, ×3 tiling) with the sun low so the bevels catch it, drawn by ``Renderer.render`` (``--method tp``,
unbaked: the transfer is the unshadowed cosine) with the normal map, next to the same floor without it
(the baseline), frames alternated, median wall time of each; then each frame's relative RMSE against
``prtusd reference`` of the normal-mapped floor (the reference bends its shading normal per hit).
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

from prtusd import reference
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing import looks, meshes
from prtusd.testing.meshes import plane
from prtusd.testing.pbrstage import _textures
from prtusd.testing.stages import StageBuilder


def floor(folder: Path, normal_map: bool, sky: Path) -> Path:
    tex = _textures(folder / "textures")
    b = StageBuilder(folder / f"floor_{int(normal_map)}.usda")
    mat = b.material("Tiles", roughness=0.5)
    tiling = ((3.0, 3.0), 0.0, (0.0, 0.0))
    looks.texture_input(b, mat, "diffuseColor", tex["tiles_diffuse"], transform=tiling)
    looks.texture_input(b, mat, "roughness", tex["tiles_roughness"], output="r", source_color_space="raw",
                        transform=tiling)
    if normal_map:
        looks.texture_input(b, mat, "normal", tex["tiles_normal"], source_color_space="raw",
                            scale=(2, 2, 2, 1), bias=(-1, -1, -1, 0), transform=tiling)
    b.mesh("Floor", plane(2.0), material=mat)
    b.dome(intensity=0.3, texture=sky)
    b.distant(intensity=3.0, angle=1.0, normalize=True, direction=(0.8, 0.35, 0.3))
    b.camera(eye=(0.0, 2.2, 2.6), target=(0.0, 0.0, 0.0))
    return b.save()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="256x144")
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--spp", type=int, default=128)
    args = ap.parse_args(argv)
    w, h = map(int, args.size.split("x"))
    kw = dict(width=w, height=h, background="black")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sky = meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(32, 64))
        paths = {"normal map": floor(folder, True, sky), "no normal map": floor(folder, False, sky)}
        ref = reference.render(paths["normal map"], reference.ReferenceSettings(spp=args.spp, **kw)).color
        R = ref[..., :3].astype(np.float64)
        renderers = {k: Renderer(p, RenderSettings(method="tp", **kw), None) for k, p in paths.items()}
        times = {k: [] for k in renderers}
        frames = {}
        try:
            for _ in range(args.frames + 1):
                for k, r in renderers.items():
                    t0 = time.perf_counter()
                    frames[k] = r.render()
                    times[k].append(time.perf_counter() - t0)
        finally:
            for r in renderers.values():
                r.close()
    base = statistics.median(times["no normal map"][1:])
    for k in renderers:
        med = statistics.median(times[k][1:])
        c = frames[k].color[..., :3].astype(np.float64)
        err = math.sqrt(np.sum((c - R) ** 2) / np.sum(R ** 2))
        print(f"{k:14s} {med * 1e3:8.1f} ms/frame ({med / base:.2f}x)  rel. RMSE vs reference {err:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
