"""What the build-pipeline backends cost: Dask workers 1/2/4 and 3 farm shards + merge, against one bake.

    .venv/bin/python benchmarks/pipeline.py [--stage stages/demo.usda] [--resolution 128] [--samples 64]
                                            [--bands 3] [--bounces 0]

Prints two tables (wall seconds, and ratios):

- **Dask scaling**: the same bake on a ``LocalCluster`` of 1, 2 and 4
  single-thread worker processes (``--scheduler local``), next to the
  one-thread and two-thread local bakes. ``tiles`` is the time from the
  first task sent to the last tile gathered (the part that scales);
  ``wall`` adds the cluster's start (worker processes import pxr, Embree,
  OpenImageIO), planning (UVs, G-buffers) and writing. On a 2-core machine
  2 workers should approach 2× on ``tiles``; 4 workers can only add
  overhead (more processes, each opening the stage, on the same 2 cores).
- **Shard overhead**: 3 shards run one after the other on this machine
  plus ``prtusd merge``, against one bake with the same threads. Every
  shard repeats the plan (stage read, UVs, G-buffers of every mesh being
  baked), so the sum exceeds the single bake by about 2× the plan time;
  the merge adds reading the parts and the dilation and writing the single
  bake does anyway.

Every run also checks the outputs equal the single bake's, byte for byte.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def tree(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and ".shard-" not in p.as_posix()}


def timed_bake(stage, out, settings, **kw):
    from prtusd.bake import pipeline

    t = time.perf_counter()
    result = pipeline.bake_stage(str(stage), str(out), settings, **kw)
    return time.perf_counter() - t, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stage", default=str(ROOT / "stages" / "demo.usda"))
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--bands", type=int, default=3)
    parser.add_argument("--bounces", type=int, default=0)
    args = parser.parse_args()

    from prtusd.bake import shard
    from prtusd.bake.settings import BakeSettings

    base = dict(resolution=args.resolution, samples=args.samples, bands=args.bands, bounces=args.bounces)
    work = Path(tempfile.mkdtemp(prefix="prtusd-bench-pipeline-"))
    try:
        print(f"stage {args.stage}, {args.resolution}² texels, {args.samples} samples, {args.bands} bands, "
              f"bounces {args.bounces}, {os.cpu_count()} cores\n")
        rows = []
        wall1, ref = timed_bake(args.stage, work / "t1" / "b.usda", BakeSettings(**base, jobs=1))
        reference = tree(work / "t1")
        rows.append(("local, 1 thread", wall1, ref.timings.get("transfer", 0.0) + ref.timings.get("interreflection", 0.0), True))
        wall2, r2 = timed_bake(args.stage, work / "t2" / "b.usda", BakeSettings(**base, jobs=2))
        rows.append(("local, 2 threads", wall2, r2.timings.get("transfer", 0.0) + r2.timings.get("interreflection", 0.0),
                     tree(work / "t2") == reference))
        for n in (1, 2, 4):
            wall, r = timed_bake(args.stage, work / f"d{n}" / "b.usda", BakeSettings(**base, jobs=n), scheduler="local")
            tiles = r.timings.get("transfer", 0.0) + r.timings.get("interreflection", 0.0)
            rows.append((f"dask, {n} worker{'s' if n > 1 else ''}", wall, tiles, tree(work / f"d{n}") == reference))
        print(f"rays per bake: {ref.rays:,}   texels: {ref.texels:,}")
        print(f"{'backend':<18} {'wall s':>8} {'tiles s':>8} {'tiles vs 1 worker':>18} {'same bytes':>11}")
        one = rows[2][2]
        for name, wall, tiles, same in rows:
            print(f"{name:<18} {wall:8.2f} {tiles:8.2f} {one / tiles if tiles else 0:17.2f}x {str(same):>11}")

        print("\nshards (3, run one after the other, jobs=2) + merge against one bake (jobs=2)")
        settings = BakeSettings(**base, jobs=2)
        out = work / "farm" / "b.usda"
        rounds = 2 if args.bounces else 1
        shard_times, merge_times = [], []
        for _ in range(rounds):
            folders = []
            for i in (1, 2, 3):
                t = time.perf_counter()
                r = shard.bake_shard(args.stage, str(out), settings, i, 3)
                shard_times.append(time.perf_counter() - t)
                folders.append(r.shard["folder"])
            t = time.perf_counter()
            shard.merge_shards(str(out), folders)
            merge_times.append(time.perf_counter() - t)
        total = sum(shard_times) + sum(merge_times)
        farm = sum(max(shard_times[3 * r:3 * r + 3]) + merge_times[r] for r in range(rounds))
        print(f"{'single bake':<22} {wall2:8.2f} s")
        label = "3 shards (sum)" if rounds == 1 else "3 shards x 2 rounds"
        print(f"{label:<22} {sum(shard_times):8.2f} s  ({', '.join(f'{s:.2f}' for s in shard_times)})")
        print(f"{'merge' if rounds == 1 else 'merge x 2 rounds':<22} {sum(merge_times):8.2f} s")
        print(f"{'shards + merge':<22} {total:8.2f} s  = {total / wall2:.2f}x the single bake (the work)")
        print(f"{'farm wall (3 machines)':<22} {farm:8.2f} s  = {farm / wall2:.2f}x the single bake "
              "(slowest shard + merge, per round)")
        print(f"{'same bytes':<22} {tree(out.parent) == tree(work / 't2')}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
