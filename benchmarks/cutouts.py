#!/usr/bin/env python3
"""The cost of cutouts in the bake's visibility: occlusion queries through a striped card.

    .venv/bin/python benchmarks/cutouts.py                 # 2^20 rays, 5 repeats
    .venv/bin/python benchmarks/cutouts.py --rays 262144 --repeats 9

A floor, a card standing over it and a ball behind (tests/test_materials.py's cutout stage): cosine
rays from a floor patch under the card, :meth:`prtusd.geometry.raytrace.Tracer.occluded` with the
card cut (``opacityThreshold`` 0.5 on a striped alpha: the opaque scene's occlusion query, then the
closest-hit loop on the card's own scene) next to the baseline of the same card opaque (threshold 0:
one occlusion query), in the same run, alternated. Prints the medians and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from prtusd.geometry.raytrace import Tracer
from prtusd.shmath.sampling import cosine_directions
from prtusd.testing import looks
from prtusd.testing.meshes import plane, uv_sphere
from prtusd.testing.stages import StageBuilder
from prtusd.usd.stage import open_stage, read_scene


def card_scene(folder: Path, threshold: float):
    import OpenImageIO as oiio   # noqa: PLC0415 - benchmark-only
    png = folder / "stripes.png"
    px = np.full((1, 16, 4), 255, np.uint8)
    px[0, 1::2, 3] = 0
    out = oiio.ImageOutput.create(str(png))
    spec = oiio.ImageSpec(16, 1, 4, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)
    out.open(str(png), spec)
    out.write_image(px)
    out.close()
    b = StageBuilder(folder / f"card_{threshold}.usda")
    mat = b.material("Card")
    looks.texture_input(b, mat, "opacity", png, output="a", wrap="clamp")
    looks.surface_input(b, mat, "opacityThreshold", float(threshold))
    b.mesh("Floor", plane(2.0))
    b.mesh("Card", plane(0.5, up_axis="Z", center=(0.0, 0.75, 0.0)), material=mat)
    b.mesh("Ball", uv_sphere(0.35, segments=24, rings=12), translate=(0.2, 0.35, -0.8))
    b.dome(intensity=1.0)
    return read_scene(open_stage(str(b.save())))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1 << 20)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tracers = {name: Tracer(card_scene(Path(tmp), t)) for name, t in (("opaque", 0.0), ("cut", 0.5))}
    rng = np.random.default_rng(1)
    pts = np.stack([rng.uniform(-0.3, 0.3, args.rays), np.full(args.rays, 1e-3),
                    rng.uniform(0.05, 0.35, args.rays)], 1).astype(np.float32)
    dirs = cosine_directions(rng.random((args.rays, 1, 2)), np.tile([0.0, 1.0, 0.0], (args.rays, 1)))[:, 0]
    dirs = np.ascontiguousarray(dirs, np.float32)
    times = {name: [] for name in tracers}
    hits = {}
    for _ in range(args.repeats + 1):
        for name, tracer in tracers.items():
            t0 = time.perf_counter()
            hits[name] = tracer.occluded(pts, dirs)
            times[name].append(time.perf_counter() - t0)
    med = {name: statistics.median(v[1:]) for name, v in times.items()}
    for name in tracers:
        print(f"{name:7s} {med[name] * 1e3:8.1f} ms  {args.rays / med[name] / 1e6:6.2f} Mrays/s  "
              f"occluded {hits[name].mean():.3f}")
    print(f"cut / opaque time ratio {med['cut'] / med['opaque']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
