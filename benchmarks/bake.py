"""Bake throughput against raw Embree occlusion throughput on the same geometry.

    .venv/bin/python benchmarks/bake.py [--stage stages/demo.usda] [--resolution 1024] [--samples 256] [--jobs N]

Prints, for the stage:

- bake rays/s = covered texels × samples ÷ wall time of the whole
  ``prtusd bake`` command (a subprocess: stage reading, UVs, G-buffer,
  rays, SH projection, dilation, EXR and layer writing all included);
- raw rays/s = embreex ``OCCLUDED`` queries on the same triangles, the same
  number of threads, batches of the bake's size, on the bake's own rays (the
  same texels' surface points and directions, up to 40 M of them, drawn evenly
  from every mesh), generated before the clock starts;
- their ratio (the issue's target: at least 0.70).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def raw_throughput(stage: str, resolution: int, samples: int, rays: int, jobs: int, batch: int) -> float:
    """Embree alone on the bake's own rays: the same texels' surface points
    (UV G-buffers at the bake's resolution, texels drawn evenly from every
    mesh's covered texels), the same directions, generated before the clock."""
    from prtusd.geometry import gbuffer
    from prtusd.geometry import uv_atlas as uvmod
    from prtusd.geometry.raytrace import Tracer
    from prtusd.shmath import sampling
    from prtusd.usd import stage as scenemod

    scene = scenemod.read_scene(stage)
    tracer = Tracer(scene)
    bufs = [gbuffer.rasterize(m, uvmod.generate_uvs(m, resolution).uv, resolution) for m in scene.meshes]
    covered = np.array([int(g.mask.sum()) for g in bufs])
    share = rays / samples / covered.sum()          # fraction of every mesh's texels traced
    origins, dirs = [], []
    for mesh, g in zip(scene.meshes, bufs):
        flat = np.flatnonzero(g.mask.ravel())
        flat = flat[np.linspace(0, len(flat) - 1, max(1, int(len(flat) * min(share, 1.0)))).astype(int)]
        n = g.normal.reshape(-1, 3)[flat].astype(np.float64)
        p = g.position.reshape(-1, 3)[flat]
        geo = g.geo_normal.reshape(-1, 3)[flat]
        key = sampling.string_key(mesh.path)
        dirs.append(sampling.texel_directions(samples, 0, key, flat, n).reshape(-1, 3))
        origins.append(np.repeat(tracer.offset(p, geo, n), samples, axis=0))
    origins, dirs = np.concatenate(origins), np.concatenate(dirs)
    batches = [(origins[i:i + batch], dirs[i:i + batch]) for i in range(0, len(dirs), batch)]
    with ThreadPoolExecutor(jobs) as pool:
        t0 = time.perf_counter()
        list(pool.map(lambda b: tracer.occluded(*b), batches))
        return len(dirs) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default=str(ROOT / "stages" / "demo.usda"))
    ap.add_argument("--resolution", type=int, default=1024)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=1, help="bake runs; the median is reported")
    args = ap.parse_args()

    walls, doc = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            out = Path(tmp) / f"run{i}" / "baked.usda"     # a fresh OUT: a second bake into one is incremental
            cmd = [str(Path(sys.executable).parent / "prtusd"), "bake", args.stage, "-o", str(out),
                   "--resolution", str(args.resolution), "--samples", str(args.samples),
                   "--jobs", str(args.jobs), "--json", "--quiet"]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            doc = json.loads(proc.stdout)
    wall = float(np.median(walls))
    rays = doc["texels"] * args.samples
    bake_rate = rays / wall
    from prtusd.bake.settings import TILE_TEXELS

    raw_rate = raw_throughput(args.stage, args.resolution, args.samples, min(rays, 40_000_000), args.jobs,
                              TILE_TEXELS * args.samples)
    print(f"stage            {args.stage}")
    print(f"resolution       {args.resolution}   samples {args.samples}   jobs {args.jobs}")
    print(f"covered texels   {doc['texels']}")
    print(f"bake wall time   {wall:.2f} s (median of {len(walls)})")
    print(f"bake rays/s      {bake_rate / 1e6:.2f} M")
    print(f"raw embree /s    {raw_rate / 1e6:.2f} M")
    print(f"ratio            {bake_rate / raw_rate:.2f}")


if __name__ == "__main__":
    main()
