#!/usr/bin/env python3
"""The cost of shading every prim in its own frame: the per-prim light rotation, TPFL's matrices, a frame.

    .venv/bin/python benchmarks/light_rotation.py                   # all three tables
    .venv/bin/python benchmarks/light_rotation.py --counts 1,100,10000 --bands 5 --prims 1,100

1. **Light rotation per frame** (CPU): the dome's (k, 3) SH rotated into N
   distinct prim frames, ``L' = D(Rᵀ)·L``, by
   :func:`prtusd.render.primlight.lights_in_frames` (one batched quadrature,
   :func:`prtusd.shmath.sh.rotate_coefficients`), next to the baseline of
   one ``sh.rotation_matrix(R) @ L`` per prim (what a per-prim loop costs),
   and the packing of the N ``LightSH`` blocks.
2. **TPFL matrices per distinct rotation**: ``M_c = Σ_i C_ijk L'_i`` for N
   rotated lights in one product (:func:`prtusd.render.glossy.tpfl_blocks_bytes`)
   next to one :func:`~prtusd.render.glossy.tpfl_block_bytes` per light, and
   the bytes of the table (aligned std140 blocks) against the unpadded
   ``3·k²·4`` bytes; plus the whole :meth:`PrimLightTable.update` (CPU and
   the upload) when every prim turned.
3. **A frame**: ``--prims`` balls (one draw each) with world-frame records
   (R = I: the light block copied as is) against object-frame records of
   distinct random rotations, same textures, same camera, wall clock of
   ``Renderer.render`` (median of ``--frames``, the two renderers'
   frames alternated so that both see the same machine load), per method.

Tables 1 and 2 give the best of ``--repeats`` runs (one warm-up first).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.render.glossy import tpfl_block_bytes, tpfl_blocks_bytes  # noqa: E402
from prtusd.render.gpu import aligned, light_block_size, light_blocks_bytes  # noqa: E402
from prtusd.render.primlight import PrimLightTable, lights_in_frames  # noqa: E402
from prtusd.shmath import sh  # noqa: E402
from prtusd.testing import meshes, synthetic  # noqa: E402
from prtusd.testing import stages as stagegen  # noqa: E402


def random_rotations(n: int, seed: int = 1) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, 3, 3)))
    return q * np.sign(np.linalg.det(q))[:, None, None]


def best(fn, repeats: int) -> float:
    """Best (least) seconds of ``fn()`` over ``repeats`` runs, after one warm-up: on a shared machine
    the least is the cost, the rest is other processes."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def rotation_table(counts, bands: int, repeats: int) -> list[str]:
    light = np.random.default_rng(0).normal(size=(bands * bands, 3))
    rows = ["| prims (distinct R) | batched rotation | + LightSH packing | per-prim rotation_matrix loop | speed-up |",
            "| ---: | ---: | ---: | ---: | ---: |"]
    for n in counts:
        rs = random_rotations(n)
        t_batch = best(lambda: lights_in_frames(light, rs), repeats)
        rotated = lights_in_frames(light, rs)
        t_pack = best(lambda: light_blocks_bytes(rotated, 1.0, rs, aligned(light_block_size(bands), 256)), repeats)
        loop_n = min(n, 1000)
        t_loop = best(lambda: [sh.rotation_matrix(r, bands) @ light for r in rs[:loop_n]], 1) * n / loop_n
        note = "" if loop_n == n else f" (×{n // loop_n} of {loop_n})"
        rows.append(f"| {n:,} | {1e3 * t_batch:.3f} ms | {1e3 * t_pack:.3f} ms | {1e3 * t_loop:.2f} ms{note} "
                    f"| {t_loop / t_batch:.0f}× |")
    return rows


def tpfl_table(counts, bands: int, repeats: int, gl) -> list[str]:
    light = np.random.default_rng(0).normal(size=(bands * bands, 3))
    k = bands * bands
    table = PrimLightTable(gl.ctx, bands, tpfl=True)
    rows = [f"| distinct R | batched M (CPU) | per-light tpfl_block_bytes | table bytes (stride {table.tpfl_stride}) "
            f"| unpadded 3·k²·4 | PrimLightTable.update, every prim turned (CPU + upload) |",
            "| ---: | ---: | ---: | ---: | ---: | ---: |"]
    for n in counts:
        rs = random_rotations(n)
        rotated = lights_in_frames(light, rs)
        t_batch = best(lambda: tpfl_blocks_bytes(rotated, table.tpfl_stride), repeats)
        loop_n = min(n, 500)
        t_loop = best(lambda: [tpfl_block_bytes(x) for x in rotated[:loop_n]], 1) * n / loop_n
        version = [0]

        def update():
            version[0] += 1
            table.update(light, 1.0, np.swapaxes(rs, 1, 2), version[0])
            gl.ctx.finish()

        t_update = best(update, max(1, repeats // 2))
        rows.append(f"| {n:,} | {1e3 * t_batch:.2f} ms | {1e3 * t_loop:.2f} ms | {n * table.tpfl_stride / 1e6:.2f} MB "
                    f"| {n * 3 * k * k * 4 / 1e6:.2f} MB | {1e3 * t_update:.1f} ms ({table.nbytes / 1e6:.1f} MB on "
                    f"the GPU) |")
    table.release()
    return rows


def ball_stage(folder: Path, prims: int, bands: int, frame: str) -> Path:
    """``prims`` balls on a grid, each with its own random rotation, under the sky; hand-made transfer."""
    sky = meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(16, 32))
    b = stagegen.StageBuilder(folder / f"balls_{frame}.usda")
    mat = b.material("M", diffuse_color=(0.7, 0.6, 0.5), roughness=0.3, metallic=0.5)
    side = int(np.ceil(np.sqrt(prims)))
    rng = np.random.default_rng(2)
    for i in range(prims):
        angles = rng.uniform(-180.0, 180.0, 3)
        b.mesh(f"Ball{i}", meshes.uv_sphere(0.4, segments=12, rings=6, st=True), material=mat,
               translate=(i % side - side / 2, 0.0, i // side - side / 2), rotate_xyz=angles)
    b.dome(texture=sky)
    b.camera(eye=(0.0, 1.2 * side, 1.3 * side), target=(0.0, 0.0, 0.0))
    stage = b.save()
    fn = synthetic.unshadowed(bands)
    return synthetic.write_overlay(stage, folder / f"balls_{frame}_baked.usda",
                                   {f"/World/Ball{i}": fn for i in range(prims)}, bands=bands, resolution=8,
                                   frame=frame)


def frame_table(prim_counts, bands: int, frames: int, width: int, gl, folder: Path) -> list[str]:
    rows = ["| prims | method | world frame (R = I) | object frame (distinct R) | difference |",
            "| ---: | --- | ---: | ---: | ---: |"]
    for n in prim_counts:
        stages = {}
        for frame in ("world", "object"):
            sub = folder / f"{frame}{n}"
            sub.mkdir()
            stages[frame] = ball_stage(sub, n, bands, frame)
        for method in ("diffuse", "tp", "tpfl"):
            settings = RenderSettings(width=width, height=width * 9 // 16, method=method, bands=bands)
            renderers = {frame: Renderer(stage, settings, gl=gl) for frame, stage in stages.items()}
            walls = {frame: [] for frame in renderers}
            try:
                for r in renderers.values():
                    r.render(aovs=("color",))                     # warm-up: compile, upload
                for _ in range(frames):                           # alternate: both see the same load
                    for frame, r in renderers.items():
                        t0 = time.perf_counter()
                        r.render(aovs=("color",))
                        gl.ctx.finish()
                        walls[frame].append(time.perf_counter() - t0)
            finally:
                for r in renderers.values():
                    r.close()
            ms = {frame: 1e3 * statistics.median(w) for frame, w in walls.items()}
            rows.append(f"| {n} | {method} | {ms['world']:.1f} ms | {ms['object']:.1f} ms "
                        f"| {ms['object'] - ms['world']:+.1f} ms |")
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="1,100,10000", help="Distinct rotations of tables 1 and 2.")
    ap.add_argument("--prims", default="1,100", help="Balls of the frame table.")
    ap.add_argument("--bands", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--width", type=int, default=320)
    args = ap.parse_args()
    counts = [int(c) for c in args.counts.split(",") if c]
    prims = [int(c) for c in args.prims.split(",") if c]
    with GLContext() as gl:
        print(f"bands {args.bands} (k = {args.bands ** 2}), OpenGL {gl.renderer}\n")
        print("Light rotation into every prim's frame, per frame (CPU):\n")
        print("\n".join(rotation_table(counts, args.bands, args.repeats)))
        print("\nTPFL matrices, one per distinct rotation:\n")
        print("\n".join(tpfl_table(counts, args.bands, args.repeats, gl)))
        if prims:
            print(f"\nA frame at {args.width}x{args.width * 9 // 16}, 4x MSAA (Renderer.render wall clock, median of "
                  f"{args.frames}):\n")
            with tempfile.TemporaryDirectory() as tmp:
                print("\n".join(frame_table(prims, args.bands, args.frames, args.width, gl, Path(tmp))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
