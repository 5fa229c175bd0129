"""What isolating xatlas in a child process costs: UVs of a stage's meshes, through the child and in-process.

    .venv/bin/python benchmarks/uv_isolation.py [--stage stages/demo.usda] [--resolution 256] [--repeat 5]

Prints, for every mesh of the stage and for all of them, the median wall
time of :func:`prtusd.geometry.uv_atlas.generate_uvs` over ``--repeat``
runs two ways, measured alternately in this one process:

- ``child``: as prtusd runs it, every xatlas job sent to the child process
  of :mod:`prtusd.geometry.xatlas_client` (pickled arrays over pipes);
- ``in-process``: the same jobs run by the child's own
  :func:`prtusd.geometry.xatlas_worker.execute` here, on atlases kept alive
  until the benchmark ends (destroying one can deadlock: the client's module
  docs), i.e. the former keep-alive work-around;

their ratio, the number of xatlas jobs per run, and the start-up of a fresh
child (its first job after the previous child was stopped), apart. Both ways
give the same UVs (asserted).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import xatlas

from prtusd.geometry import uv_atlas, xatlas_client, xatlas_worker
from prtusd.usd import stage as scenemod

ROOT = Path(__file__).resolve().parent.parent
_kept: list = []          # in-process atlases are never destroyed (see module docs)
REAL = xatlas_client.generate


def in_process(meshes, chart=None, pack=None, fit=None, timeout=None):
    """:func:`xatlas_client.generate`'s contract, run here."""
    atlas = xatlas.Atlas()
    _kept.append(atlas)
    info, got = xatlas_worker.execute(atlas, {"meshes": meshes, "chart": dict(chart or {}),
                                              "pack": dict(pack or {}), "fit": fit})
    return xatlas_client.Generated(meshes=got, **info)


class Counting:
    """Counts the jobs a generate function is given."""

    def __init__(self, fn) -> None:
        self.fn, self.jobs = fn, 0

    def __call__(self, *args, **kwargs):
        self.jobs += 1
        return self.fn(*args, **kwargs)


def timed(generate, mesh, resolution: int):
    uv_atlas.xatlas_client.generate = generate
    t0 = time.perf_counter()
    result = uv_atlas.generate_uvs(mesh, resolution)
    return time.perf_counter() - t0, result.uv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default=str(ROOT / "stages" / "demo.usda"))
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    scene = scenemod.read_scene(args.stage)
    child = Counting(REAL)
    local = Counting(in_process)
    try:
        timed(child, scene.meshes[0], args.resolution)          # start the child before the clock
        times = {m.path: {"child": [], "in-process": []} for m in scene.meshes}
        for _ in range(args.repeat):
            for mesh in scene.meshes:
                tc, uv_c = timed(child, mesh, args.resolution)
                tl, uv_l = timed(local, mesh, args.resolution)
                np.testing.assert_array_equal(uv_c, uv_l)
                times[mesh.path]["child"].append(tc)
                times[mesh.path]["in-process"].append(tl)
        starts = []
        for _ in range(args.repeat):
            xatlas_client._discard(False)                        # the next job starts a fresh child
            t0 = time.perf_counter()
            REAL([("mesh", np.zeros((3, 3), np.float32) + np.eye(3, dtype=np.float32),
                                     np.array([[0, 1, 2]], np.uint32))])
            starts.append(time.perf_counter() - t0)
    finally:
        uv_atlas.xatlas_client.generate = REAL

    jobs = child.jobs - 1
    print(f"{args.stage}: generate_uvs at {args.resolution}², median of {args.repeat}; "
          f"{jobs // args.repeat} xatlas jobs per run")
    print(f"{'mesh':<24} {'child s':>9} {'in-process s':>13} {'ratio':>7}")
    total_c = total_l = 0.0
    for path, t in times.items():
        c, l = statistics.median(t["child"]), statistics.median(t["in-process"])
        total_c, total_l = total_c + c, total_l + l
        print(f"{path:<24} {c:9.3f} {l:13.3f} {c / l:7.2f}")
    print(f"{'all':<24} {total_c:9.3f} {total_l:13.3f} {total_c / total_l:7.2f}")
    print(f"per job: {(total_c - total_l) / max(jobs // args.repeat, 1) * 1e3:.2f} ms more through the child; "
          f"a fresh child's first job: {statistics.median(starts):.3f} s (median of {args.repeat})")


if __name__ == "__main__":
    main()
