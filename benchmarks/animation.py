#!/usr/bin/env python3
"""The per-frame cost of a sequence with one moving prim, next to the same stage standing still.

    .venv/bin/python benchmarks/animation.py                      # 24 frames, 30 props
    .venv/bin/python benchmarks/animation.py --props 100 --segments 32 --repeats 3

:func:`prtusd.testing.moving.moving_stage` (the ball moving every frame,
``--props`` static spheres) and its static twin (the ball's frame-1 place
only), each baked once (``--scope asset`` keeps the ball an asset of its
own, so only the floor's freshness depends on it); then ``Renderer.render``
over frames 1–24 of both, the two renderers' frames alternated so that
both see the same machine load, wall clock per frame. Prints the median
per-frame time after the first (warm-up) frame of each, their ratio, and
the frames the renderer calls the floor stale on (the ball above it:
frames 9–16).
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
from prtusd.bake import BakeSettings  # noqa: E402
from prtusd.bake.assetscope import bake_assets  # noqa: E402
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.testing.moving import FRAMES, moving_stage  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--props", type=int, default=30)
    ap.add_argument("--segments", type=int, default=24)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--repeats", type=int, default=1, help="sequences per stage (times pooled)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp, GLContext() as gl:
        outs = {}
        for name, static in (("moving", False), ("static", True)):
            stage = moving_stage(Path(tmp) / f"{name}.usda", static=static, component=True, props=args.props,
                                 segments=args.segments)
            outs[name] = Path(tmp) / f"{name}_baked.usda"
            bake_assets(str(stage), str(outs[name]), BakeSettings(resolution=32, samples=16, bands=3, time=1.0))
        times = {name: [] for name in outs}
        stale = []
        settings = RenderSettings(width=args.width, height=args.width * 9 // 16)
        for _ in range(args.repeats):
            renderers = {name: Renderer(str(out), settings, None, gl=gl) for name, out in outs.items()}
            try:
                for i, frame in enumerate(FRAMES):
                    for name, r in renderers.items():
                        t = time.perf_counter()
                        got = r.render(float(frame))
                        if i:                                   # the first frame is the warm-up
                            times[name].append(time.perf_counter() - t)
                        if name == "moving" and "/World/Floor" in got.stale_prims and frame not in stale:
                            stale.append(frame)
            finally:
                for r in renderers.values():
                    r.close()
    med = {name: statistics.median(v) for name, v in times.items()}
    print(f"{args.props} props of {args.segments} segments, {len(FRAMES)} frames, {args.width} px wide")
    print(f"  median per frame (after warm-up): moving {med['moving'] * 1e3:.1f} ms, static {med['static'] * 1e3:.1f} ms,"
          f" ratio {med['moving'] / med['static']:.2f}")
    print(f"  floor stale on frames: {stale}")


if __name__ == "__main__":
    main()
