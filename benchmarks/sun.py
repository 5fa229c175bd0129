#!/usr/bin/env python3
"""A 1° sun plus a smooth sky, PRT path and sharp path: ``prtusd render`` (diffuse) against ``prtusd reference``.

    .venv/bin/python benchmarks/sun.py                     # 240x135, bands 3 5 8, 256 spp
    .venv/bin/python benchmarks/sun.py --bands 5 --spp 64 --resolution 128 --samples 128
    .venv/bin/python benchmarks/sun.py --cost-only          # the shadow pass's cost at 1920x1080

Scene: a sphere (radius 1) floating 0.25 above a 2-triangle floor (half-size
4), both Lambertian albedo 0.8, under a DistantLight of ``angle`` 1°
(``normalize`` on, illuminance ``--sun`` at normal incidence, elevation
``--elevation``) plus a DomeLight with a smooth latlong sky
(:func:`prtusd.testing.meshes.sky_image` without its sun). Each band count is
baked once (``bounces`` 0, fixed ``--resolution``/``--samples``), then
rendered with ``--method diffuse --sun prt`` and every ``--light-window``, and
with ``--sun sharp`` (the sun's direct term by shadow map, the sky by PRT);
the reference
is ``--model diffuse``, direct light only, ``--spp`` paths per pixel. Both
on a black background, so the frame's figures are the geometry's.

Printed per row: relative RMSE ``‖render − reference‖/‖reference‖`` over the
frame and over the **shadow region**: the covered pixels whose surface faces
the sun (``n·d > 0.05``, the renderer's normal AOV) and whose visibility
``V = (sun-only reference) / (ρ/π·E·n·d)`` is below 0.98 (the sun-only
reference sees the same camera rays). The row "sky only" renders the last
bake with the sun made invisible (what prtusd did before DistantLight was read); "sky PRT + exact
sun" adds the sun-only reference to that render: the floor of a sharp path
that takes the sun's direct term exactly (shadow map) and the sky by PRT
(the sky-only render uses the largest ``--bands`` baked). The reference's
own noise is printed as its relative standard error over the frame.

Cost: ``--cost`` (after the table) or ``--cost-only`` renders the last bake at
``--cost-size`` (1920x1080) with ``--sun prt`` and ``--sun sharp``, timed
(GL timer queries, or glFinish-bracketed wall clock on llvmpipe): the median
over ``--repeat`` frames (the two paths in turn) of the shadow pass, the shading pass and the
whole frame.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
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
from prtusd.render.shadow import SHADOW_MAP_SIZE  # noqa: E402
from prtusd.testing import meshes  # noqa: E402
from prtusd.testing.stages import StageBuilder  # noqa: E402
from prtusd.usd.stage import open_stage  # noqa: E402
from pxr import UsdGeom  # noqa: E402

ALBEDO = 0.8
WINDOWS = ("none", "hann", "lanczos")


def sun_dir(elevation_deg: float, azimuth_deg: float = -60.0) -> np.ndarray:
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(e) * math.sin(a), math.sin(e), -math.cos(e) * math.cos(a)])


def build(path: Path, args, *, sun: bool, sky: Path | None) -> Path:
    b = StageBuilder(path)
    mat = b.material("Grey", diffuse_color=(ALBEDO,) * 3, specular_color=(0.0, 0.0, 0.0), roughness=1.0)
    b.mesh("Floor", meshes.plane(4.0), material=mat)
    b.mesh("Sphere", meshes.uv_sphere(1.0, segments=64, rings=32), material=mat, translate=(0.0, 1.25, 0.0))
    if sun:
        b.distant(intensity=args.sun, angle=args.angle, normalize=True, direction=sun_dir(args.elevation))
    if sky is not None:
        b.dome(texture=sky)
    b.camera(eye=(0.0, 3.2, 7.5), target=(0.0, 0.9, 0.0))
    return b.save()


def rel_rmse(test: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    d, r = test[mask], ref[mask]
    return float(np.sqrt(np.sum((d - r) ** 2)) / np.sqrt(np.sum(r ** 2)))


def cost(baked: Path, args, gl) -> dict:
    """{path: (median shadow-pass, shading-pass, frame ms)} at ``--cost-size``, ``--sun prt`` and ``sharp``
    rendered in turn (a shared machine's load falls on both alike)."""
    width, height = (int(v) for v in args.cost_size.lower().split("x"))
    renderers = {path: Renderer(baked, RenderSettings(width=width, height=height, method="diffuse", msaa=args.msaa,
                                                      sun=path, background="black"), gl=gl)
                 for path in ("prt", "sharp")}
    timings = {path: [] for path in renderers}
    try:
        for r in renderers.values():
            r.render(timed=True, aovs=("color",))            # compiles and uploads
        for _ in range(args.repeat):
            for path, r in renderers.items():
                timings[path].append(r.render(timed=True, aovs=("color",)).timings)
    finally:
        for r in renderers.values():
            r.close()
    return {path: tuple(1e3 * float(np.median([getattr(t, k) for t in ts])) for k in ("shadow", "shading", "total"))
            for path, ts in timings.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="240x135")
    p.add_argument("--bands", type=int, nargs="+", default=[3, 5, 8])
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--spp", type=int, default=256)
    p.add_argument("--sun", type=float, default=6.0, help="sun illuminance at normal incidence")
    p.add_argument("--elevation", type=float, default=45.0)
    p.add_argument("--angle", type=float, default=1.0, help="the DistantLight's angle (degrees)")
    p.add_argument("--jobs", type=int, default=0)
    p.add_argument("--msaa", type=int, default=4)
    p.add_argument("--cost", action="store_true", help="also time the shadow pass at --cost-size")
    p.add_argument("--cost-only", action="store_true", help="only time the shadow pass (no reference)")
    p.add_argument("--cost-size", default="1920x1080")
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sky = meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(64, 128, sun_radiance=0.0), half=False)
        full = build(folder / "sun_sky.usda", args, sun=True, sky=sky)
        sun_only = build(folder / "sun_only.usda", args, sun=True, sky=None)
        if args.cost_only:
            baked = folder / "sun_sky_cost.usda"
            bake_stage(str(full), str(baked), BakeSettings.fixed(resolution=args.resolution, samples=args.samples,
                                                                 bands=args.bands[0], jobs=args.jobs))
            with GLContext() as gl:
                print_cost(cost(baked, args, gl), args, gl)
            return

        t0 = time.perf_counter()
        ref_kw = dict(width=width, height=height, spp=args.spp, jobs=args.jobs, model="diffuse", background="black")
        ref = reference.render(full, reference.ReferenceSettings(**ref_kw))
        ref_sun = reference.render(sun_only, reference.ReferenceSettings(**ref_kw))
        t_ref = time.perf_counter() - t0
        R = ref.color.astype(np.float64)
        noise = float(np.sqrt(np.sum(ref.stderr.astype(np.float64) ** 2)) / np.sqrt(np.sum(R ** 2)))

        rows = []
        with GLContext() as gl:
            settings = dict(width=width, height=height, method="diffuse", msaa=args.msaa, background="black")
            shadow = None
            for bands in args.bands:
                baked = folder / f"sun_sky_b{bands}.usda"
                t1 = time.perf_counter()
                bake_stage(str(full), str(baked), BakeSettings.fixed(resolution=args.resolution, samples=args.samples,
                                                                     bands=bands, jobs=args.jobs))
                t_bake = time.perf_counter() - t1
                for window in WINDOWS + ("sharp",):
                    path = dict(sun="sharp") if window == "sharp" else dict(sun="prt", light_window=window)
                    with Renderer(baked, RenderSettings(**path, **settings), gl=gl) as r:
                        frame = r.render()
                    img = frame.color[..., :3].astype(np.float64)
                    if shadow is None:
                        cover = (frame.color[..., 3] == 1.0) & (ref.alpha == 1.0)
                        cos = frame.aovs["normal"].astype(np.float64) @ sun_dir(args.elevation)
                        unocc = ALBEDO / math.pi * args.sun * cos
                        with np.errstate(divide="ignore", invalid="ignore"):
                            vis = ref_sun.color[..., 1].astype(np.float64) / unocc
                        shadow = cover & (cos > 0.05) & (vis < 0.98)
                        frame_mask = np.ones(cover.shape, bool)
                    label = {"sharp": "sharp (shadow map)", "none": "PRT"}.get(window, f"PRT, {window}")
                    rows.append((f"{bands}", label, rel_rmse(img, R, frame_mask), rel_rmse(img, R, shadow),
                                 t_bake))
            costs = cost(baked, args, gl) if args.cost else None   # before the sun is switched off below
            no_sun = open_stage(baked)           # the last bake with its sun switched off (in the stage cache)
            UsdGeom.Imageable(no_sun.GetPrimAtPath("/World/Sun")).MakeInvisible()
            with Renderer(no_sun, RenderSettings(sun="prt", **settings), gl=gl) as r:
                img = r.render().color[..., :3].astype(np.float64)
            rows.append(("-", "sky only", rel_rmse(img, R, frame_mask), rel_rmse(img, R, shadow), 0.0))
            exact_sun = img + ref_sun.color.astype(np.float64)
            rows.append((f"{args.bands[-1]}", "sky PRT + exact sun", rel_rmse(exact_sun, R, frame_mask),
                         rel_rmse(exact_sun, R, shadow), 0.0))
            renderer = gl.renderer

    print(f"\n{args.angle:g}° sun (E = {args.sun:g}, elevation {args.elevation:g}°, normalize on) + smooth sky; "
          f"{width}x{height}, render --method diffuse (MSAA {args.msaa}) vs reference --model diffuse "
          f"({args.spp} spp, {t_ref:.0f} s for both references, its relative standard error {noise:.4f}); "
          f"bake {args.resolution}², {args.samples} rays; shadow region {int(shadow.sum())} px")
    print("\n| bands | path | rel. RMSE frame | rel. RMSE shadow region |")
    print("|---|---|---|---|")
    for bands, window, f, s, _t in rows:
        print(f"| {bands} | {window} | {f:.3f} | {s:.3f} |")
    if costs is not None:
        print_cost(costs, args, None, renderer)


def print_cost(costs: dict, args, gl, renderer: str | None = None) -> None:
    renderer = renderer or gl.renderer
    bands = args.bands[0] if args.cost_only else args.bands[-1]
    print(f"\ncost at {args.cost_size} (MSAA {args.msaa}, bands {bands}, {renderer}; shadow map "
          f"{SHADOW_MAP_SIZE}², median of {args.repeat} frames):")
    for path, (shadow_ms, shading_ms, frame_ms) in costs.items():
        print(f"  --sun {path}: shadow pass {shadow_ms:.1f} ms, shading pass {shading_ms:.1f} ms, "
              f"frame {frame_ms:.1f} ms")


if __name__ == "__main__":
    main()
