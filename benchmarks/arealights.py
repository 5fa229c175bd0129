#!/usr/bin/env python3
"""The dome + sun + rect-light stage: each light alone, ``prtusd render`` (diffuse) against ``prtusd reference``.

    .venv/bin/python benchmarks/arealights.py                  # 240x135, 5 bands, 256 spp
    .venv/bin/python benchmarks/arealights.py --size 96x54 --spp 64 --samples 64 --resolution 64

Stage: :func:`prtusd.testing.arealights.dome_sun_rect` (a sphere r 0.6 0.25
above a floor of half-size 2, albedo 0.8). Rows: the smooth dome alone, the
10° sun alone (its default path, sharp), the 2×2 rect light far from the
prims, the 0.8×0.8 rect light close to the sphere, and all three together.
Each is baked (fixed ``--resolution``/``--samples``, bounces 0), rendered with
``--method diffuse`` and compared with ``reference --model diffuse`` (direct
light only, black background): relative RMSE ``‖render − reference‖/‖reference‖``
over the frame, and per prim (the pixels whose primId is the prim). The
reference's own relative standard error is printed beside each row.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd import reference  # noqa: E402
from prtusd.bake.pipeline import bake_stage  # noqa: E402
from prtusd.bake.settings import BakeSettings  # noqa: E402
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.testing import meshes  # noqa: E402
from prtusd.testing.arealights import dome_sun_rect  # noqa: E402

CASES = {"dome": dict(dome=True, sun=False, rect=None), "sun": dict(dome=False, sun=True, rect=None),
         "rect (far)": dict(dome=False, sun=False, rect="far"), "rect (close)": dict(dome=False, sun=False, rect="close"),
         "dome + sun + rect (far)": dict(dome=True, sun=True, rect="far")}


def rel_rmse(test: np.ndarray, ref: np.ndarray, mask=None) -> float:
    if mask is not None:
        test, ref = test[mask], ref[mask]
    return float(np.sqrt(np.sum((test - ref) ** 2)) / np.sqrt(np.sum(ref ** 2)))


def measure(folder: Path, args, gl) -> list[tuple]:
    width, height = (int(v) for v in args.size.lower().split("x"))
    sky = meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(32, 64, sun_radiance=0.0), half=False)
    rows = []
    for name, case in CASES.items():
        if args.only and name not in args.only:
            continue
        stage = dome_sun_rect(folder / f"{name.split()[0]}_{len(rows)}.usda", sky=sky, **case)
        baked = folder / f"baked_{len(rows)}.usda"
        bake_stage(str(stage), str(baked), BakeSettings.fixed(resolution=args.resolution, samples=args.samples,
                                                               bands=args.bands, jobs=args.jobs))
        ref = reference.render(stage, reference.ReferenceSettings(width=width, height=height, spp=args.spp,
                                                                  jobs=args.jobs, model="diffuse", background="black"))
        with Renderer(baked, RenderSettings(width=width, height=height, method="diffuse", msaa=args.msaa,
                                            background="black"), gl=gl) as r:
            frame = r.render()
        img = frame.color[..., :3].astype(np.float64)
        R = ref.color.astype(np.float64)
        noise = float(np.sqrt(np.sum(ref.stderr.astype(np.float64) ** 2)) / np.sqrt(np.sum(R ** 2)))
        prim = np.asarray(frame.aovs["primId"]).reshape(img.shape[:2])
        per = [rel_rmse(img, R, prim == i) for i in (0, 1)]
        rows.append((name, rel_rmse(img, R), per[0], per[1], noise))
        if args.images:
            from prtusd.store.images import write_image
            write_image(Path(args.images) / f"{len(rows)}_render.png", img)
            write_image(Path(args.images) / f"{len(rows)}_reference.png", R)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="240x135")
    p.add_argument("--bands", type=int, default=5)
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--spp", type=int, default=256)
    p.add_argument("--jobs", type=int, default=0)
    p.add_argument("--msaa", type=int, default=4)
    p.add_argument("--only", nargs="*", default=None)
    p.add_argument("--images", default=None, help="write render/reference PNGs into this folder")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp, GLContext() as gl:
        rows = measure(Path(tmp), args, gl)
    print(f"\n{args.size}, render --method diffuse (MSAA {args.msaa}, {args.bands} bands, bake {args.resolution}², "
          f"{args.samples} rays) vs reference --model diffuse ({args.spp} spp)")
    print("\n| lights | frame | floor | sphere | reference noise |")
    print("|---|---|---|---|---|")
    for name, f, floor, sphere, noise in rows:
        print(f"| {name} | {f:.3f} | {floor:.3f} | {sphere:.3f} | {noise:.3f} |")


if __name__ == "__main__":
    main()
