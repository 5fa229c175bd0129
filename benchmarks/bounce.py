#!/usr/bin/env python3
"""One-bounce inter-reflections: T1's bake time against T0's, and the render cost of the extra fetch.

    .venv/bin/python benchmarks/bounce.py                              # 480x270 and 1920x1080, 256², 64 rays
    .venv/bin/python benchmarks/bounce.py --resolution 128 --samples 32 --sizes 480x270 --frames 2
    .venv/bin/python benchmarks/bounce.py --stage my_baked.usda        # a stage already baked with --bounces 1

Scene: :func:`prtusd.testing.stages.sphere_over_plane` (sphere radius 0.5, 0.25
above a 2-triangle floor, albedo 0.85, roughness 0.5) under a constant dome,
baked twice by :func:`prtusd.bake.bake_stage` with the same settings
(``--resolution``, ``--samples``, ``--bands``, ``--jobs``): ``bounces=0`` (T0
alone) and ``bounces=1`` (T0 then T1).

Bake, printed: the wall time of each bake, the phase times of the 1-bounce
bake (``BakeResult.timings``: ``transfer`` = T0's rays, ``interreflection``
= T1's rays plus the shading of every hit from the T0 textures) and the
ratios T1 / T0 (phases) and (bounces 1) / (bounces 0) (whole bakes), rays
per second of each phase, and the texture bytes (T1 holds 3× T0's
coefficients).

Render, printed per size (4× MSAA, fragment shading unless ``--shadings``
says more): FPS of each method with ``bounces`` 0 and 1 and their ratio (the
cost of fetching T1 — one RGBA layer for ``diffuse``, ``3·⌈k/4⌉`` for TP and
TPFL — and of ``Σ T1_i ρ_i``), and the GPU bytes of the textures. As in
benchmarks/glossy.py, each renderer draws a warm-up frame, then ``--frames``
frames of which the *fastest* wall clock (colour readback included) gives
the FPS; the two renderers of a pair (bounces 0 and 1) stay open and draw
their frames alternately, so load from other processes on a shared machine
slows both alike and the ratio stays meaningful. A configuration whose
estimated frame time (from the smaller size) exceeds ``--budget`` seconds
is skipped there. The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.bake.pipeline import bake_stage  # noqa: E402
from prtusd.bake.settings import BakeSettings
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.render.methods import METHOD_NAMES
from prtusd.testing import stages as stagegen  # noqa: E402

METHODS = METHOD_NAMES


def parse_size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def bakes(folder: Path, args) -> Path:
    """Bake the scene with 0 and 1 bounces; print the times; return the 1-bounce overlay."""
    src = stagegen.sphere_over_plane(folder / "bounce.usda", radius=0.5, height=0.75, half_size=1.5,
                                     sphere_color=(0.85, 0.85, 0.85), floor_color=(0.85, 0.85, 0.85),
                                     roughness=0.5)
    results = {}
    for bounces in (0, 1):
        settings = BakeSettings(resolution=args.resolution, samples=args.samples, bands=args.bands,
                                jobs=args.jobs, bounces=bounces)
        out = folder / f"bounce_b{bounces}.usda"
        t0 = time.perf_counter()
        results[bounces] = bake_stage(str(src), str(out), settings)
        results[bounces].wall = time.perf_counter() - t0
    zero, one = results[0], results[1]
    phases = one.timings
    t0_s, t1_s = phases.get("transfer", float("nan")), phases.get("interreflection", float("nan"))
    rays_t0 = sum(m.rays for m in zero.meshes)
    print(f"\nbake: {args.resolution}², {args.samples} rays per texel, {args.bands} bands, "
          f"{zero.texels} covered texels, jobs {args.jobs or os.cpu_count()}")
    print(f"{'bake':<26} {'seconds':>9} {'Mrays/s':>9}")
    t0_alone = zero.timings.get("transfer", zero.wall)
    print(f"{'bounces 0 (T0), whole':<26} {zero.wall:9.2f} {rays_t0 / t0_alone / 1e6:9.2f}")
    print(f"{'bounces 1, whole':<26} {one.wall:9.2f}")
    print(f"{'  T0 phase':<26} {t0_s:9.2f} {rays_t0 / t0_s / 1e6:9.2f}")
    print(f"{'  T1 phase':<26} {t1_s:9.2f} {rays_t0 / t1_s / 1e6:9.2f}")
    print(f"  T1 / T0 (phases): {t1_s / t0_s:.2f}x; bounces 1 / bounces 0 (whole bakes): {one.wall / zero.wall:.2f}x")
    b = one.bytes
    print(f"  textureBytes {b.get('textureBytes', 0) / 2**20:.1f} MiB (bounces 1) against "
          f"{zero.bytes.get('textureBytes', 0) / 2**20:.1f} MiB (bounces 0)")
    return folder / "bounce_b1.usda"


def measure_pair(stage, gl, method, shading, size, frames):
    """FPS with bounces 0 and 1 of one configuration, frames interleaved (module docs)."""
    renderers = [Renderer(stage, RenderSettings(width=size[0], height=size[1], method=method, shading=shading,
                                                bounces=b), gl=gl) for b in (0, 1)]
    try:
        for r in renderers:
            r.render(aovs=("color",))                   # warm-up: compile, upload
        walls = [[], []]
        for _ in range(frames):
            for b, r in enumerate(renderers):
                t0 = time.perf_counter()
                r.render(aovs=("color",))
                walls[b].append(time.perf_counter() - t0)
        return [{"fps": 1.0 / min(w), "ms": 1e3 * min(w), "bytes": r.delegate.texture_bytes,
                 "pixels": size[0] * size[1]} for w, r in zip(walls, renderers)]
    finally:
        for r in renderers:
            r.close()


def renders(stage, gl, sizes, args) -> None:
    shadings = [s.strip() for s in args.shadings.split(",") if s.strip()]
    prev: dict = {}
    for size in sizes:
        print(f"\nrender {size[0]}x{size[1]}, 4x MSAA, {args.bands} bands")
        print(f"{'method':<8} {'shading':<9} {'FPS b0':>9} {'FPS b1':>9} {'b1/b0':>7} {'MiB b0':>7} {'MiB b1':>7}")
        for shading in shadings:
            for method in METHODS:
                key = (method, shading)
                if key in prev:
                    est = prev[key]["ms"] / 1e3 * size[0] * size[1] / prev[key]["pixels"]
                    if est > args.budget:
                        print(f"{method:<8} {shading:<9} {'skipped':>9}   (≈{est:.0f} s/frame, over --budget "
                              f"{args.budget:g} s)")
                        continue
                zero, one = measure_pair(stage, gl, method, shading, size, args.frames)
                prev[key] = one
                print(f"{method:<8} {shading:<9} {zero['fps']:9.3f} {one['fps']:9.3f} {one['fps'] / zero['fps']:7.2f} "
                      f"{zero['bytes'] / 2**20:7.1f} {one['bytes'] / 2**20:7.1f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", help="A stage baked with --bounces 1 (skips the bakes).")
    ap.add_argument("--resolution", type=int, default=256, help="Texture size of the bakes.")
    ap.add_argument("--samples", type=int, default=64, help="Rays per texel of the bakes.")
    ap.add_argument("--bands", type=int, default=5, help="SH bands of the bakes.")
    ap.add_argument("--jobs", type=int, default=0, help="Bake threads (0: every core).")
    ap.add_argument("--sizes", default="480x270,1920x1080", help="Frame sizes, WxH, comma-separated.")
    ap.add_argument("--shadings", default="fragment", help="fragment and/or vertex, comma-separated.")
    ap.add_argument("--frames", type=int, default=3, help="Timed frames per configuration (the fastest counts).")
    ap.add_argument("--budget", type=float, default=30.0,
                    help="Skip a configuration at a size when its estimated frame takes longer (seconds).")
    args = ap.parse_args()
    sizes = sorted((parse_size(s) for s in args.sizes.split(",")), key=lambda s: s[0] * s[1])
    with tempfile.TemporaryDirectory() as tmp, GLContext() as gl:
        print(f"{gl.renderer} · GL {gl.version}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        stage = Path(args.stage) if args.stage else bakes(Path(tmp), args)
        renders(stage, gl, sizes, args)
        print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
