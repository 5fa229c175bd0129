#!/usr/bin/env python3
"""Frames per second of ``prtusd render`` at 1920×1080, per method and shading, with the frame's breakdown.

    .venv/bin/python benchmarks/render.py                 # the table, 1920x1080
    .venv/bin/python benchmarks/render.py --width 640 --frames 3 --stage S.usda
    .venv/bin/python benchmarks/render.py --methods diffuse,tpfl,tpfl-texture --shadings fragment

Stage: by default the paper's setup made here, a sphere over a 2-triangle
floor under the bundled sky, the floor carrying a synthetic transfer texture
of ``--resolution`` texels (prtusd.testing.synthetic: the closed-form
visibility of the sphere) and the sphere its unshadowed transfer
(``--unbaked-sphere``: none, the SH fallback, which texture-space TPFL
cannot take: per-fragment TPFL there); or any (baked) ``--stage``.

Each configuration renders one warm-up frame (shader compilation, uploads),
then ``--frames`` rounds in which every configuration renders one untimed and
one timed frame in turn (the machine's load drifts alike for all), at the
same time code, colour alone (what ``render --aov color`` reads). A frame's time is the wall clock of
``Renderer.render`` (scene sync, the passes, readback); FPS is measured on
untimed frames. The breakdown comes from separate frames with GL timer
queries around the depth pre-pass, the shading pass, the dome pass (the
background's radiance per uncovered pixel) and the resolve (the colour blit;
glFinish-bracketed wall clock where the driver reports no valid query; each
pass then ends in a sync) and the wall clock of the readback; ``other`` is
the untimed frame's wall time less the timed phases (scene sync, uniforms,
Python; negative where the load moved between the two sets of frames).
``non-shading`` is (depth + resolve + readback) over all five phases: the
dome pass is the background's shading and counts as shading.
``x diffuse`` is FPS over the diffuse row of the same shading, measured in
the same run. Medians throughout; the machine is shared, so read the ratios.

Last, the cost of a light change for texture-space TPFL: a stage whose
floor and sphere carry ``--light-resolution``² transfer textures, the light
scaled (a new light version) and the scene synced; the compute pass alone
(``TextureSpaceStats.last_ms``, glFinish-bracketed) and the whole sync
(the per-prim light blocks and TPFL matrices included).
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

import numpy as np  # noqa: E402
from pxr import Sdf, Usd, UsdGeom, Vt  # noqa: E402

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.core.errors import PrtError  # noqa: E402
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.render.methods import METHOD_NAMES  # noqa: E402
from prtusd.testing import stages as stagegen  # noqa: E402
from prtusd.testing import synthetic  # noqa: E402

PHASES = ("depth", "shading", "dome", "resolve", "readback")


def sphere_st(path: Path) -> None:
    """Give the stage's sphere a non-overlapping per-corner ``st`` (longitude, latitude; the seam's faces apart)."""
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Sphere"))
    points = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
    corners = points[np.asarray(mesh.GetFaceVertexIndicesAttr().Get())]
    d = corners - points.mean(axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u = (np.arctan2(d[:, 0], d[:, 2]) / (2 * np.pi)) % 1.0
    v = np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi
    face = np.repeat(np.arange(counts.size), counts)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    span = np.maximum.reduceat(u, starts) - np.minimum.reduceat(u, starts)
    seam = span[face] > 0.5
    u = np.where(seam, np.where(u < 0.5, u + 1.0, u), u)
    st = np.stack([np.where(seam, 0.55 + 0.5 * (u - 0.9), 0.5 * u), 1.0 - v], axis=1)
    pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    pv.Set(Vt.Vec2fArray.FromNumpy(st.astype(np.float32)))
    stage.GetRootLayer().Save()


def default_stage(folder: Path, resolution: int, bands: int, baked_sphere: bool = True) -> Path:
    sky = HERE.parent / "stages" / "env" / "sky.exr"
    stage = stagegen.sphere_over_plane(folder / "sop.usda", environment=sky)
    transfers = {"/World/Floor": synthetic.sphere_occluded([0.0, 1.0, 0.0], 0.5, bands=bands, order=48)}
    if baked_sphere:
        sphere_st(stage)
        transfers["/World/Sphere"] = synthetic.unshadowed(bands)
    return synthetic.write_overlay(stage, folder / f"sop_baked_{resolution}.usda", transfers, bands=bands,
                                   resolution=resolution)


def measure(stage, gl, configs: list[tuple[str, str]], args) -> dict:
    """Per (method, shading): FPS and the breakdown, the configurations interleaved frame by frame."""
    renderers = {}
    try:
        for method, shading in configs:
            settings = RenderSettings(width=args.width, height=args.height, method=method, shading=shading,
                                      msaa=args.msaa)
            try:
                renderers[method, shading] = r = Renderer(stage, settings, gl=gl)
            except PrtError as exc:
                if "not implemented yet" not in str(exc):
                    raise
                continue
            r.render(aovs=("color",))                   # warm-up: compile, upload (u computed)
        walls = {c: [] for c in renderers}
        parts = {c: [] for c in renderers}
        for _ in range(args.frames):                    # a round renders every configuration: load drifts cancel
            for c, r in renderers.items():
                t0 = time.perf_counter()
                r.render(aovs=("color",))
                walls[c].append(time.perf_counter() - t0)
                parts[c].append(r.render(timed=True, aovs=("color",)).timings)
        out = {}
        for c, r in renderers.items():
            wall = statistics.median(walls[c])
            phase = {k: statistics.median(getattr(p, k) for p in parts[c]) for k in PHASES}
            total = sum(phase.values())
            space = r.delegate.texture_space
            out[c] = {"fps": 1.0 / wall, "ms": 1e3 * wall, "phase_ms": {k: 1e3 * v for k, v in phase.items()},
                      "other_ms": 1e3 * (wall - total),
                      "non_shading": (total - phase["shading"] - phase["dome"]) / total,
                      "texture_mb": r.delegate.texture_bytes / 2 ** 20,
                      "u_mb": (space.nbytes if space is not None else 0) / 2 ** 20}
        return out
    finally:
        for r in renderers.values():
            r.close()


def light_change(folder: Path, gl, args) -> dict:
    """ms of a light change for texture-space TPFL at ``--light-resolution``² (module docs)."""
    stage = default_stage(folder, args.light_resolution, args.bands)
    settings = RenderSettings(width=320, height=180, method="tpfl-texture", msaa=args.msaa)
    with Renderer(stage, settings, gl=gl) as r:
        r.render(aovs=("color",))
        d = r.delegate
        compute, sync = [], []
        for i in range(args.frames + 1):
            d.set_light_coefficients(d.light_sh * (1.0 + 0.01 * (i + 1)), d.light_scale)
            t0 = time.perf_counter()
            r.sync(None)
            sync.append(1e3 * (time.perf_counter() - t0))
            compute.append(d.texture_space.stats.last_ms)
        texels = sum(e.size[0] * e.size[1] for e in d.texture_space.entries.values())
        u_mb = d.texture_space.nbytes / 2 ** 20
    return {"compute_ms": statistics.median(compute[1:]), "sync_ms": statistics.median(sync[1:]),
            "texels": texels, "u_mb": u_mb}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", help="A (baked) stage; default: the synthetic sphere over a floor.")
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--frames", type=int, default=3, help="Timed frames per configuration (median).")
    ap.add_argument("--msaa", type=int, default=4)
    ap.add_argument("--resolution", type=int, default=256, help="Synthetic transfer texture size.")
    ap.add_argument("--bands", type=int, default=5)
    ap.add_argument("--methods", default=",".join(METHOD_NAMES))
    ap.add_argument("--shadings", default="fragment,vertex")
    ap.add_argument("--unbaked-sphere", action="store_true", help="Leave the default stage's sphere unbaked.")
    ap.add_argument("--light-resolution", type=int, default=1024,
                    help="Texture size of the light-change measurement (0 skips it).")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp, GLContext() as gl:
        stage = args.stage or default_stage(Path(tmp), args.resolution, args.bands, not args.unbaked_sphere)
        print(f"{gl.renderer} · GL {gl.version}")
        print(f"{args.width}x{args.height}, {args.msaa}x MSAA, {args.bands} bands, stage {Path(stage).name}")
        print(f"{'method':<13} {'shading':<9} {'FPS':>6} {'x diffuse':>9} {'ms/frame':>9} "
              + " ".join(f"{k:>9}" for k in PHASES) + f" {'other':>7} {'non-shading':>11} {'T MB':>6} {'u MB':>6}")
        configs = [(m, sh) for m in args.methods.split(",") for sh in args.shadings.split(",")]
        results = measure(stage, gl, configs, args)
        for method, shading in configs:
            m = results.get((method, shading))
            if m is None:
                print(f"{method:<13} {shading:<9} {'not yet':>6}")
                continue
            base = results.get(("diffuse", shading))
            ratio = m["fps"] / base["fps"] if base else float("nan")
            phases = " ".join(f"{m['phase_ms'][k]:6.1f} ms" for k in PHASES)
            print(f"{method:<13} {shading:<9} {m['fps']:6.2f} {ratio:9.2f} {m['ms']:9.1f} {phases} "
                  f"{m['other_ms']:4.0f} ms {m['non_shading']:11.1%} {m['texture_mb']:6.1f} {m['u_mb']:6.1f}")
        if args.light_resolution:
            lc = light_change(Path(tmp), gl, args)
            print(f"light change, texture-space TPFL, {lc['texels'] / 2 ** 20:.2f} M texels "
                  f"({args.light_resolution}² floor and sphere, u {lc['u_mb']:.1f} MB): compute pass "
                  f"{lc['compute_ms']:.1f} ms, whole sync {lc['sync_ms']:.1f} ms (medians of {args.frames})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
