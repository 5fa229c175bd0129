#!/usr/bin/env python3
"""What the per-prim area lights cost: their SH at N prim centres, batched against one point at a time.

    .venv/bin/python benchmarks/arealight_cost.py [--prims 2000] [--repeat 5] [--bands 5]

A 4×4 RectLight (:data:`prtusd.testing.arealights.RECT_CLOSE`'s) seen from N
centres 30 to 31 units away (far: 8² elements) and from N/10 centres within 2
units (close: up to 64²), with
:func:`prtusd.shmath.lighting.area_light_coefficients` (what the renderer
calls, batched, the grid per point) and with ``light_coefficients(light,
at=p)`` per point (the 64² grid each time: the baseline). Medians over
``--repeat`` runs, ms per prim, and the largest difference relative to the
baseline's largest coefficient.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.shmath.lighting import area_light_coefficients, light_coefficients  # noqa: E402
from prtusd.testing.arealights import dome_sun_rect  # noqa: E402
from prtusd.usd.stage import read_scene  # noqa: E402


def timed(fn, repeat: int) -> tuple[float, np.ndarray]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--prims", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--bands", type=int, default=5)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene = read_scene(dome_sun_rect(Path(tmp) / "s.usda", dome=False, sun=False, rect="close"))
    light = scene.lights.area[0]
    rng = np.random.default_rng(0)
    cases = {"far": rng.random((args.prims, 3)) - np.array([0.0, 30.0, 0.0]),
             "close": rng.random((max(1, args.prims // 10), 3)) * 4.0 - 2.0}
    print(f"4x4 RectLight, {args.bands} bands, median of {args.repeat}")
    print("| centres | count | batched ms/prim | one by one ms/prim | ratio | max rel. difference |")
    print("|---|---|---|---|---|---|")
    for name, pts in cases.items():
        t_new, new = timed(lambda: area_light_coefficients(scene.lights, pts, args.bands), args.repeat)
        some = pts[:200]
        t_old, old = timed(lambda: np.stack([light_coefficients(light, args.bands, at=q) for q in some]), args.repeat)
        per_new, per_old = 1e3 * t_new / len(pts), 1e3 * t_old / len(some)
        diff = float(np.abs(new[:len(some)] - old).max() / np.abs(old).max())
        print(f"| {name} | {len(pts)} | {per_new:.3f} | {per_old:.3f} | {per_old / per_new:.1f} | {diff:.1e} |")


if __name__ == "__main__":
    main()
