"""Throughput of the Monte Carlo reference (``prtusd reference``) on the bundled stage.

    .venv/bin/python benchmarks/reference.py [--stage stages/demo.usda] [--width 256] [--height 144]
                                             [--spp 16] [--jobs N] [--repeat 3]

Prints, for ``--bounces 0`` and ``--bounces 1``:

- samples/s = width × height × spp ÷ the wall time of the tracing (scene
  reading, BVH build and camera setup excluded; the median of ``--repeat``
  runs);
- rays/s = every ray traced (primary, shadow and bounce) over the same time;
- rays per sample.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default=str(ROOT / "stages" / "demo.usda"))
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--height", type=int, default=144)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=3, help="runs per setting; the median is reported")
    args = ap.parse_args()

    from prtusd.reference import ReferenceSettings, render

    print(f"stage      {args.stage}")
    print(f"image      {args.width}x{args.height}   spp {args.spp}   jobs {args.jobs}")
    print(f"{'bounces':>8} {'seconds':>9} {'k samples/s':>12} {'M rays/s':>9} {'rays/sample':>12}")
    for bounces in (0, 1):
        settings = ReferenceSettings(width=args.width, height=args.height, spp=args.spp, bounces=bounces,
                                     jobs=args.jobs)
        runs = [render(args.stage, settings) for _ in range(args.repeat)]
        seconds = float(np.median([r.seconds for r in runs]))
        samples = args.width * args.height * args.spp
        rays = runs[0].rays
        print(f"{bounces:>8} {seconds:>9.2f} {samples / seconds / 1e3:>12.0f} {rays / seconds / 1e6:>9.2f} "
              f"{rays / samples:>12.2f}")


if __name__ == "__main__":
    main()
