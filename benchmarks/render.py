#!/usr/bin/env python3
"""Frames per second of ``prtusd render`` at 1920×1080, per method and shading.

    .venv/bin/python benchmarks/render.py                 # the table, 1920x1080
    .venv/bin/python benchmarks/render.py --width 640 --frames 3 --stage S.usda

Stage: by default the paper's setup made here, a sphere over a 2-triangle
floor under the bundled sky, the floor carrying a synthetic transfer texture
of ``--resolution`` texels (prtusd.testing.synthetic: the closed-form
visibility of the sphere), the sphere unbaked (unshadowed SH fallback); or
any (baked) ``--stage``.

Each configuration renders one warm-up frame (shader compilation, uploads),
then ``--frames`` timed frames at the same time code. A frame's time is
the wall clock of ``Renderer.render`` (scene sync, the passes, readback);
the pass shares come from GL timer queries around the depth pre-pass, the
shading pass and the resolve (glFinish-bracketed wall clock where the
driver reports no valid query) and the wall clock of the readback. With
timer queries each pass ends in a sync, so the timed frames run slightly
slower than untimed ones; FPS is measured on separate untimed frames.
Methods that are not implemented yet are listed as such.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.core.errors import PrtError  # noqa: E402
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.methods import METHOD_NAMES
from prtusd.testing import stages as stagegen  # noqa: E402
from prtusd.testing import synthetic  # noqa: E402


def default_stage(folder: Path, resolution: int, bands: int) -> Path:
    sky = HERE.parent / "stages" / "env" / "sky.exr"
    stage = stagegen.sphere_over_plane(folder / "sop.usda", environment=sky)
    transfer = synthetic.sphere_occluded([0.0, 1.0, 0.0], 0.5, bands=bands, order=48)
    return synthetic.write_overlay(stage, folder / "sop_baked.usda", {"/World/Floor": transfer}, bands=bands,
                                   resolution=resolution)


def measure(stage, gl, method: str, shading: str, args) -> dict:
    settings = RenderSettings(width=args.width, height=args.height, method=method, shading=shading, msaa=args.msaa)
    with Renderer(stage, settings, gl=gl) as r:
        r.render()                                      # warm-up: compile, upload
        walls = []
        for _ in range(args.frames):
            t0 = time.perf_counter()
            r.render(aovs=("color",))
            walls.append(time.perf_counter() - t0)
        parts = [r.render(timed=True, aovs=("color",)).timings for _ in range(args.frames)]
        bytes_ = r.delegate.texture_bytes
    wall = statistics.median(walls)
    total = sum(statistics.median(getattr(p, k) for p in parts) for k in ("depth", "shading", "resolve", "readback"))
    share = {k: statistics.median(getattr(p, k) for p in parts) / total for k in ("depth", "shading", "resolve",
                                                                                     "readback")}
    return {"fps": 1.0 / wall, "ms": 1e3 * wall, "share": share, "texture_mb": bytes_ / 2 ** 20}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", help="A (baked) stage; default: the synthetic sphere over a floor.")
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--frames", type=int, default=3, help="Timed frames per configuration (median).")
    ap.add_argument("--msaa", type=int, default=4)
    ap.add_argument("--resolution", type=int, default=256, help="Synthetic transfer texture size.")
    ap.add_argument("--bands", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp, GLContext() as gl:
        stage = args.stage or default_stage(Path(tmp), args.resolution, args.bands)
        print(f"{gl.renderer} · GL {gl.version}")
        print(f"{args.width}x{args.height}, {args.msaa}x MSAA, {args.bands} bands, stage {Path(stage).name}")
        print(f"{'method':<8} {'shading':<9} {'FPS':>7} {'ms/frame':>9} {'depth':>7} {'shading':>8} {'resolve':>8} "
              f"{'readback':>9}")
        for method in METHOD_NAMES:
            for shading in ("fragment", "vertex"):
                try:
                    m = measure(stage, gl, method, shading, args)
                except PrtError as exc:
                    if "not implemented yet" not in str(exc):
                        raise
                    print(f"{method:<8} {shading:<9} {'not yet':>7}")
                    continue
                s = m["share"]
                print(f"{method:<8} {shading:<9} {m['fps']:7.2f} {m['ms']:9.1f} {s['depth']:7.1%} {s['shading']:8.1%} "
                      f"{s['resolve']:8.1%} {s['readback']:9.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
