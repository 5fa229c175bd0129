"""Bake throughput against raw Embree occlusion throughput on the same geometry.

    .venv/bin/python benchmarks/bake.py [--stage STAGE | --cheap] [--resolution 1024] [--samples 256]
                                        [--jobs N] [--repeat 3] [--kernels numba,numpy]

Prints, for the stage (the bundled demo by default; ``--cheap`` builds the
cheap-ray scene, a 2-triangle 60×60 floor under a floating sphere, where
most rays escape) and each T0 kernel backend (``PRTUSD_KERNELS``,
:mod:`prtusd.bake.kernels`):

- bake rays/s = covered texels × samples ÷ wall time of the whole
  ``prtusd bake`` command (a subprocess: stage reading, UVs, G-buffer,
  rays, SH projection, dilation, EXR and layer writing all included), the
  median of ``--repeat`` runs, and the same over the T0 phase alone;
- raw rays/s = embreex ``OCCLUDED`` queries on the same triangles, the same
  number of threads, batches of the bake's size, on the bake's own rays (the
  same texels' surface points and directions, up to 40 M of them, drawn evenly
  from every mesh), generated before the clock starts (median of as many runs);
- their ratios (the targets: ≥ 0.85 on the demo, ≥ 0.75 on the cheap-ray scene), and
  the same per CPU second (the bake subprocess's user + system time against the
  raw run's), which other jobs sharing the machine move far less than wall time;
- the phase breakdown of the median run (the bake's own ``timings``: read, UVs,
  plan, G-buffer, T0 — tracing with the writer thread's decisions, dilation and
  EXR writing overlapped —, the layer commit, and the process start-up);
- the numba kernels' first-call compile time in a fresh cache, and their load
  time from a warm one: both kept out of the steady-state figures (the bakes
  run on a warm cache).

The writer thread's steps are printed beside the phases as ``writerDecide``
(the texture's decisions: bands, analytic test, precision choice),
``writerDilate``, ``writerPrecision`` and ``writerExr``; they run while the
tiles trace, and ``writerWait`` is what the bake waited for the last texture
after its last tile.

``--t1`` measures the T1 pass instead, on an open scene (the cheap-ray scene:
most rays escape) and an enclosed one (a sphere inside a box open at +z,
its walls facing in: most rays hit): per round one ``prtusd bake --bounces 1``
per backend, then bare embreex closest-hit ``intersect`` (``output=1``) on the
bake's own rays. Printed: T1 phase ÷ T0 phase (the bake's ``timings``,
target ≤ 1.5), and T1 phase rays/s ÷ bare intersect rays/s (target ≥ 0.8).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def raw_rays(stage: str, resolution: int, samples: int, rays: int, batch: int):
    """The bake's own rays for Embree alone: the same texels' surface points (UV
    G-buffers at the bake's resolution, texels drawn evenly from every mesh's
    covered texels), the same directions; (tracer, batches of ``batch`` rays)."""
    from prtusd.geometry import gbuffer
    from prtusd.geometry import uv_atlas as uvmod
    from prtusd.geometry.raytrace import Tracer
    from prtusd.shmath import sampling
    from prtusd.usd import stage as scenemod

    scene = scenemod.read_scene(stage)
    tracer = Tracer(scene)
    bufs = [gbuffer.rasterize(m, uvmod.generate_uvs(m, resolution).uv, resolution) for m in scene.meshes]
    covered = np.array([int(g.mask.sum()) for g in bufs])
    share = rays / samples / covered.sum()          # fraction of every mesh's texels traced
    origins, dirs = [], []
    for mesh, g in zip(scene.meshes, bufs):
        flat = np.flatnonzero(g.mask.ravel())
        flat = flat[np.linspace(0, len(flat) - 1, max(1, int(len(flat) * min(share, 1.0)))).astype(int)]
        n = g.normal.reshape(-1, 3)[flat].astype(np.float64)
        p = g.position.reshape(-1, 3)[flat]
        geo = g.geo_normal.reshape(-1, 3)[flat]
        key = sampling.string_key(mesh.path)
        dirs.append(sampling.texel_directions(samples, 0, key, flat, n).reshape(-1, 3))
        origins.append(np.repeat(tracer.offset(p, geo, n), samples, axis=0))
    origins, dirs = np.concatenate(origins), np.concatenate(dirs)
    return tracer, [(origins[i:i + batch], dirs[i:i + batch]) for i in range(0, len(dirs), batch)]


def raw_intersect(tracer, batches, jobs: int) -> float:
    """Rays per second of embreex closest-hit ``run(..., output=1)`` on ``batches`` over ``jobs`` threads."""
    rays = sum(len(b[0]) for b in batches)
    with ThreadPoolExecutor(jobs) as pool:
        t0 = time.perf_counter()
        list(pool.map(lambda b: tracer.intersect(*b), batches))
        return rays / (time.perf_counter() - t0)


def enclosed_stage(path: Path) -> str:
    """A sphere (radius 0.4) inside a 2×2×2 box whose five walls face in, open at +z."""
    from prtusd.testing import stages
    from prtusd.testing.meshes import MeshData, box, uv_sphere

    b = stages.StageBuilder(path)
    walls = b.material("WallMat", diffuse_color=(0.8, 0.8, 0.8), roughness=0.5, metallic=0.0)
    ball = b.material("BallMat", diffuse_color=(0.7, 0.6, 0.5), roughness=0.3, metallic=0.0)
    bx = box(1.0)
    faces = bx.face_vertex_indices.reshape(6, 4)[[0, 1, 2, 3, 5], ::-1]     # reversed: facing in; no +z wall
    b.mesh("Room", MeshData(bx.points, np.full(5, 4), faces.ravel()), material=walls)
    b.mesh("Ball", uv_sphere(0.4, segments=32, rings=16), material=ball)
    b.dome(intensity=1.0)
    return str(b.save())


def t1_main(args, scratch: str) -> None:
    """The T1 pass against the T0 pass and bare closest-hit Embree (module docs, ``--t1``)."""
    from prtusd.bake.settings import TILE_TEXELS
    from prtusd.testing import stages

    scenes = {"open": str(stages.sphere_over_plane(Path(scratch) / "open.usda", half_size=30.0)),
              "enclosed": enclosed_stage(Path(scratch) / "enclosed.usda")}
    backends = args.kernels.split(",")
    print(f"resolution       {args.resolution}   samples {args.samples}   jobs {args.jobs}   --bounces 1")
    print(f"load average     {' '.join(f'{x:.1f}' for x in os.getloadavg())} (before)")
    for label, stage in scenes.items():
        small = argparse.Namespace(**{**vars(args), "resolution": 64, "samples": 8})
        for name in backends:                      # compile or load every kernel before the clock
            bake_once(stage, small, name, scratch, f"{label}-warm-{name}", bounces=1)
        runs = {name: [] for name in backends}
        tracer = batches = None
        for i in range(args.repeat):
            for name in backends:
                wall, doc = bake_once(stage, args, name, scratch, f"{label}{name}{i}", bounces=1)
                if tracer is None:
                    rays = doc["texels"] * args.samples
                    tracer, batches = raw_rays(stage, args.resolution, args.samples, min(rays, 20_000_000),
                                               TILE_TEXELS * args.samples)
                runs[name].append((doc, raw_intersect(tracer, batches, args.jobs)))
        for name in backends:
            got = runs[name]
            rays = got[0][0]["texels"] * args.samples
            pass_ratio = [d["timings"]["interreflection"] / d["timings"]["transfer"] for d, _ in got]
            hit_ratio = [rays / d["timings"]["interreflection"] / raw for d, raw in got]
            t1 = np.median([d["timings"]["interreflection"] for d, _ in got])
            t0 = np.median([d["timings"]["transfer"] for d, _ in got])
            print(f"[{label}, {name}] texels {got[0][0]['texels']}   T0 {t0:.2f} s   T1 {t1:.2f} s   "
                  f"T1/T0 {np.median(pass_ratio):.2f} (rounds: " + ", ".join(f"{r:.2f}" for r in pass_ratio) + ")")
            print(f"[{label}, {name}] T1 rays/s {rays / t1 / 1e6:.2f} M; bare intersect "
                  f"{np.median([r for _, r in got]) / 1e6:.2f} M; ratio {np.median(hit_ratio):.2f} (rounds: "
                  + ", ".join(f"{r:.2f}" for r in hit_ratio) + ")")
    print(f"load average     {' '.join(f'{x:.1f}' for x in os.getloadavg())} (after)")


def raw_throughput(tracer, batches, jobs: int) -> tuple[float, float]:
    """Rays per second and per CPU second of embreex ``OCCLUDED`` on ``batches`` over ``jobs`` threads
    (rays generated before the clock)."""
    rays = sum(len(b[0]) for b in batches)
    with ThreadPoolExecutor(jobs) as pool:
        t0, c0 = time.perf_counter(), time.process_time()
        list(pool.map(lambda b: tracer.occluded(*b), batches))
        return rays / (time.perf_counter() - t0), rays / (time.process_time() - c0)


def compile_times() -> tuple[float, float]:
    """Seconds of :func:`prtusd.bake.kernels.warm_up` in a subprocess: in an empty cache (compiling), then warm."""
    code = ("import time; from prtusd.bake import kernels; t = time.perf_counter(); kernels.warm_up(); "
            "print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as tmp:
        cold = float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                                    env={**os.environ, "NUMBA_CACHE_DIR": tmp}).stdout)
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)    # the cache the bakes use
    warm = float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout)
    return cold, warm


def bake_once(stage: str, args, kernels: str, tmp: str, tag: str, bounces: int = 0) -> tuple[float, dict]:
    """Wall time and ``bake --json`` document of one fresh bake on ``kernels``."""
    out = Path(tmp) / tag / "baked.usda"       # a fresh OUT: a second bake into one is incremental
    cmd = [str(Path(sys.executable).parent / "prtusd"), "bake", stage, "-o", str(out),
           "--resolution", str(args.resolution), "--samples", str(args.samples),
           "--jobs", str(args.jobs), "--bounces", str(bounces), "--json", "--quiet"]
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True, env={**os.environ, "PRTUSD_KERNELS": kernels})
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    doc = json.loads(proc.stdout)
    doc["cpuSeconds"] = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    return time.perf_counter() - t0, doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default=str(ROOT / "stages" / "demo.usda"))
    ap.add_argument("--cheap", action="store_true", help="the cheap-ray scene (a 60×60 floor under a sphere)")
    ap.add_argument("--resolution", type=int, default=1024)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=1, help="bake and raw runs; the medians are reported")
    ap.add_argument("--kernels", default="numba,numpy", help="T0 kernel backends to bake with, in order")
    ap.add_argument("--t1", action="store_true", help="the T1 pass on an open and an enclosed scene (module docs)")
    args = ap.parse_args()
    if args.t1:
        with tempfile.TemporaryDirectory() as scratch:
            t1_main(args, scratch)
        return
    from prtusd.bake.settings import TILE_TEXELS
    from prtusd.testing import stages

    with tempfile.TemporaryDirectory() as scratch:
        stage = args.stage
        if args.cheap:
            stage = str(stages.sphere_over_plane(Path(scratch) / "cheap.usda", half_size=30.0))
        cold, warm = compile_times()
        print(f"stage            {stage}")
        print(f"resolution       {args.resolution}   samples {args.samples}   jobs {args.jobs}")
        print(f"numba compile    {cold:.2f} s first call (empty cache), {warm:.2f} s from the cache")
        backends = args.kernels.split(",")
        runs = {name: [] for name in backends}        # (wall, doc, raw rays/s of the same round)
        tracer = batches = None
        for i in range(args.repeat):                  # raw and bakes interleaved: other load hits them alike
            for name in backends:
                wall, doc = bake_once(stage, args, name, scratch, f"{name}{i}")
                if tracer is None:
                    rays = doc["texels"] * args.samples
                    tracer, batches = raw_rays(stage, args.resolution, args.samples, min(rays, 40_000_000),
                                               TILE_TEXELS * args.samples)
                runs[name].append((wall, doc, raw_throughput(tracer, batches, args.jobs)))
        raws = [r[2][0] for name in backends for r in runs[name]]
        print(f"covered texels   {runs[backends[0]][0][1]['texels']}")
        print(f"raw embree /s    {np.median(raws) / 1e6:.2f} M (median of {len(raws)}, one after each bake)")
        for name in backends:
            got = runs[name]
            rays = got[0][1]["texels"] * args.samples
            ratio = [rays / w / raw[0] for w, _, raw in got]
            t0_ratio = [rays / d["timings"]["transfer"] / raw[0] for _, d, raw in got]
            cpu_ratio = [rays / d["cpuSeconds"] / raw[1] for _, d, raw in got]
            i = int(np.argsort([w for w, _, _ in got])[len(got) // 2])
            wall, doc, _ = got[i]
            t = doc["timings"]
            print(f"[{name}] bake wall time   {wall:.2f} s (median of {len(got)}: "
                  + ", ".join(f"{w:.1f}" for w, _, _ in got) + ")")
            print(f"[{name}] bake rays/s      {rays / wall / 1e6:.2f} M end to end; ratio to raw {np.median(ratio):.2f} "
                  "(median of the rounds: " + ", ".join(f"{r:.2f}" for r in ratio) + ")")
            print(f"[{name}] T0 phase rays/s  {rays / t['transfer'] / 1e6:.2f} M; ratio to raw {np.median(t0_ratio):.2f}")
            print(f"[{name}] per CPU second   ratio to raw {np.median(cpu_ratio):.2f} (the bake's CPU time against Embree's)")
            phases = [(key, t.get(key, 0.0)) for key in ("read", "uv", "plan", "gbuffer", "transfer", "write")]
            phases.append(("start-up", wall - t["total"]))
            print(f"[{name}] phases           " + ", ".join(f"{key} {sec:.2f} s ({100 * sec / wall:.0f}%)"
                                                          for key, sec in phases))
            writer = [(key, sec) for key, sec in sorted(t.items()) if key.startswith("writer")]
            print(f"[{name}] writer thread    " + ", ".join(f"{key[7:]} {sec:.2f} s ({100 * sec / wall:.0f}%)"
                                                          for key, sec in writer)
                  + " (all but the wait overlap the tracing)")


if __name__ == "__main__":
    main()
