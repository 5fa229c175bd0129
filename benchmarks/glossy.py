#!/usr/bin/env python3
"""Glossy PRT speed: diffuse, TP (sparse, dense) and TPFL, per fragment and per vertex; Figure 2.

    .venv/bin/python benchmarks/glossy.py                           # 1920x1080 and 480x270, build/figure2.png
    .venv/bin/python benchmarks/glossy.py --sizes 640x360 --frames 1 --out /tmp/fig2.png
    .venv/bin/python benchmarks/glossy.py --bake --resolution 512   # a real bake instead of the synthetic one

Scene: prtusd.testing.synthetic.glossy_figure2 — a metallic sphere (roughness
0.4) over a 2-triangle metallic floor (roughness 0.35) under a procedural
sky, the floor carrying a ``--resolution``² transfer texture of 5 bands
holding the sphere's exact shadow (``--bake``: the same stage baked by
``prtusd.bake.bake_stage``, both meshes textured).

Each configuration renders one warm-up frame (shader compilation, uploads),
then ``--frames`` untimed frames (the *fastest* wall clock of
``Renderer.render``, colour readback included, gives FPS: other processes on
a shared machine only ever slow a frame down, so the minimum is the least
noisy estimate; the load average is printed before and after) and one frame
with GL timer queries for the share of the shading pass. Configurations whose
estimated frame time exceeds ``--budget`` seconds at a size are skipped
there (the dense k³ loop at 1080p on llvmpipe) and printed as such.

Printed: the FPS table per size; the ratios TP sparse / dense and TPFL / TP
(fragment); the lobe windows' effect on a mirror-like floor (most negative
glossy value and share of negative pixels, TPFL per fragment); and the
Figure 2 panels (TP and TPFL, vertex and fragment) rendered side by side at
``--panel-width`` with their FPS at the first size into ``--out`` (PNG).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store.images import write_image  # noqa: E402
from prtusd.testing import synthetic  # noqa: E402

CONFIGS = [  # (label, method, shading, tp_variant)
    ("diffuse", "diffuse", "fragment", "sparse"),
    ("diffuse", "diffuse", "vertex", "sparse"),
    ("tp", "tp", "fragment", "sparse"),
    ("tp", "tp", "vertex", "sparse"),
    ("tp-dense", "tp", "fragment", "dense"),
    ("tp-dense", "tp", "vertex", "dense"),
    ("tpfl", "tpfl", "fragment", "sparse"),
    ("tpfl", "tpfl", "vertex", "sparse"),
]
PANELS = [("tp", "vertex"), ("tp", "fragment"), ("tpfl", "vertex"), ("tpfl", "fragment")]


def parse_size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def make_stage(folder: Path, args) -> Path:
    if args.stage:
        return Path(args.stage)
    baked = synthetic.glossy_figure2(folder, bands=5, resolution=args.resolution, order=48)
    if not args.bake:
        return baked
    from prtusd.bake.pipeline import bake_stage
    from prtusd.bake.settings import BakeSettings

    out = folder / "figure2_bake.usda"
    bake_stage(str(folder / "figure2.usda"), str(out),
               BakeSettings(resolution=args.resolution, samples=args.samples, bands=5))
    return out


def measure(stage, gl, method, shading, variant, size, frames, budget, window="none", estimate=None):
    """FPS and the shading pass's share of one configuration, or None when over budget."""
    if estimate is not None and estimate > budget:
        return None
    settings = RenderSettings(width=size[0], height=size[1], method=method, shading=shading,
                              tp_variant=variant, lobe_window=window)
    with Renderer(stage, settings, gl=gl) as r:
        t0 = time.perf_counter()
        r.render(aovs=("color",))                         # warm-up: compile, upload
        first = time.perf_counter() - t0
        walls = []
        frame = None
        for _ in range(frames):
            t0 = time.perf_counter()
            frame = r.render(aovs=("color",))
            walls.append(time.perf_counter() - t0)
        timed = r.render(timed=True, aovs=("color",)).timings
    wall = min(walls)
    return {"fps": 1.0 / wall, "ms": 1e3 * wall, "first_s": first,
            "shading_share": timed.shading / max(timed.total, 1e-12), "frame": frame}


def table(stage, gl, sizes, args) -> dict:
    results = {}
    for size in sizes:
        print(f"\n{size[0]}x{size[1]}, 4x MSAA, 5 bands")
        print(f"{'method':<9} {'shading':<9} {'FPS':>8} {'ms/frame':>10} {'shading pass':>13} {'first frame':>12}")
        for label, method, shading, variant in CONFIGS:
            # Per-pixel cost scales with the pixel count: estimate from the previous size.
            est = None
            prev = results.get((label, shading, "prev"))
            if prev is not None:
                est = prev["ms"] / 1e3 * (size[0] * size[1]) / prev["pixels"]
            m = measure(stage, gl, method, shading, variant, size, args.frames, args.budget, estimate=est)
            if m is None:
                print(f"{label:<9} {shading:<9} {'skipped':>8}   (≈{est:.0f} s/frame over --budget {args.budget:g})")
                continue
            m["pixels"] = size[0] * size[1]
            results[(label, shading, size)] = m
            results[(label, shading, "prev")] = m
            print(f"{label:<9} {shading:<9} {m['fps']:8.3f} {m['ms']:10.1f} {m['shading_share']:13.1%} "
                  f"{m['first_s']:11.2f}s", flush=True)
        ratios = []
        for a, b, name in (("tp", "tp-dense", "TP sparse / dense"), ("tpfl", "tp", "TPFL / TP")):
            ra, rb = results.get((a, "fragment", size)), results.get((b, "fragment", size))
            if ra and rb:
                ratios.append(f"{name} (fragment): {ra['fps'] / rb['fps']:.1f}x")
        if ratios:
            print("  " + "; ".join(ratios))
    return results


def windows(stage, gl, size, args) -> None:
    print(f"\nlobe windows, TPFL per fragment, mirror-like floor and sphere (roughness 0.05), {size[0]}x{size[1]}")
    with tempfile.TemporaryDirectory() as tmp:
        mirror = synthetic.glossy_figure2(Path(tmp), resolution=64, order=32, sphere_roughness=0.05,
                                          floor_roughness=0.05)
        print(f"{'window':<8} {'FPS':>8} {'min Lo':>9} {'negative px':>12}")
        for window in ("none", "hann", "lanczos"):
            m = measure(mirror, gl, "tpfl", "fragment", "sparse", size, args.frames, 1e9, window=window)
            rgb = m["frame"].color[..., :3]
            covered = m["frame"].color[..., 3] > 0
            neg = (rgb.min(axis=-1) < 0) & covered
            print(f"{window:<8} {m['fps']:8.3f} {rgb.min():9.4f} {neg.sum() / covered.sum():12.2%}")


def figure2(stage, gl, results, first_size, args) -> None:
    import OpenImageIO as oiio

    panels = []
    for method, shading in PANELS:
        settings = RenderSettings(width=args.panel_width, method=method, shading=shading)
        with Renderer(stage, settings, gl=gl) as r:
            frame = r.render(aovs=("color",))
        rgb = np.clip(frame.color[..., :3], 0.0, None)
        m = results.get((method, shading, first_size))
        fps = f"{m['fps']:.2f} FPS at {first_size[0]}x{first_size[1]}" if m else "not measured"
        buf = oiio.ImageBuf(oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, oiio.FLOAT))
        buf.set_pixels(oiio.ROI(0, rgb.shape[1], 0, rgb.shape[0]), np.ascontiguousarray(rgb, np.float32))
        size = max(12, args.panel_width // 24)
        oiio.ImageBufAlgo.render_text(buf, 8, size + 4, f"{method.upper()} per {shading}", size, "", (1, 1, 1))
        oiio.ImageBufAlgo.render_text(buf, 8, 2 * size + 10, fps, size, "", (1, 1, 1))
        panels.append(buf.get_pixels(oiio.FLOAT).reshape(rgb.shape))
    strip = np.concatenate(panels, axis=1)
    rgba = np.concatenate([strip, np.ones(strip.shape[:2] + (1,), np.float32)], axis=-1)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    path = write_image(args.out, rgba, "color", 0.0)
    print(f"\nFigure 2 panels (TP vertex, TP fragment, TPFL vertex, TPFL fragment): {path}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", help="A baked stage instead of the glossy Figure 2 scene.")
    ap.add_argument("--bake", action="store_true", help="Bake the scene with prtusd.bake instead of synthetically.")
    ap.add_argument("--samples", type=int, default=64, help="Rays per texel of --bake.")
    ap.add_argument("--resolution", type=int, default=256, help="Transfer texture size.")
    ap.add_argument("--sizes", default="1920x1080,480x270", help="Frame sizes, WxH, comma-separated.")
    ap.add_argument("--frames", type=int, default=3, help="Timed frames per configuration (the fastest counts).")
    ap.add_argument("--budget", type=float, default=60.0,
                    help="Skip a configuration at a size when its estimated frame takes longer (seconds).")
    ap.add_argument("--panel-width", type=int, default=480, help="Width of each Figure 2 panel.")
    ap.add_argument("--out", default="build/figure2.png", help="The Figure 2 PNG (default build/figure2.png).")
    ap.add_argument("--no-windows", action="store_true", help="Skip the lobe-window measurement.")
    args = ap.parse_args()
    # Smallest size first: its per-pixel costs estimate the larger sizes (and the --budget skips).
    sizes = sorted((parse_size(s) for s in args.sizes.split(",")), key=lambda s: s[0] * s[1])
    with tempfile.TemporaryDirectory() as tmp, GLContext() as gl:
        stage = make_stage(Path(tmp), args)
        print(f"{gl.renderer} · GL {gl.version}; stage {Path(stage).name}, transfer {args.resolution}²; "
              f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        results = table(stage, gl, sizes, args)
        if not args.no_windows:
            windows(stage, gl, sizes[0], args)
        figure2(stage, gl, results, sizes[-1], args)
        print(f"load average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
