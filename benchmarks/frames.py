#!/usr/bin/env python3
"""Per-frame wall time of ``prtusd render --frames`` against ``Renderer.render`` in the same run.

    .venv/bin/python benchmarks/frames.py                       # 1920x1080, demo bake if made, png and exr
    .venv/bin/python benchmarks/frames.py --stage S.usda --frames 9 --method tpfl --ext png

The CLI runs twice as a subprocess, ``--frames 1:1`` and ``--frames 1:N``;
its per-frame time is ``(wall(N) − wall(1)) / (N − 1)``, so start-up, stage
load, shader compilation and uploads cancel and what is left is what every
further frame costs: the scene sync at the next time code, the frame,
readback, encoding and writing. ``Renderer.render``'s frame time is the
median of ``N`` warm frames in this process (``aovs=("color",)``, what the
CLI reads back), measured just before and just after each pair of CLI
runs; each ratio pairs the figures taken together, and the medians over
``--repeat`` such rounds are printed (the machine may be shared). Beside
each wall time stands the CPU time of all the process's threads (llvmpipe's
included) for the same frames: the work a frame costs, which a loaded
machine's scheduling does not change as much.

Stage: ``--stage``, else ``build/demo/demo_baked.usda`` when ``make demo``
made it, else the synthetic sphere over a floor of ``benchmarks/render.py``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402

DEMO = HERE.parent / "build" / "demo" / "demo_baked.usda"


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cli_wall(stage, out: Path, frames: int, args, ext: str, tree: Path = HERE.parent) -> tuple[float, float]:
    """(wall clock, CPU seconds of all its threads) of one ``prtusd render --frames 1:frames`` subprocess."""
    cmd = [sys.executable, "-m", "prtusd", "render", str(stage), "-o", str(out / f"f.####.{ext}"), "--frames",
           f"1:{frames}", "--width", str(args.width), "--height", str(args.height), "--method", args.method,
           "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0, c0 = time.perf_counter(), _children_cpu()
    subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=tree)     # -m finds the cwd's prtusd first
    return time.perf_counter() - t0, _children_cpu() - c0


def render_frame_time(stage, args) -> tuple[float, float]:
    """(median wall clock, median CPU seconds of the process's threads) of a warm ``Renderer.render``."""
    settings = RenderSettings(width=args.width, height=args.height, method=args.method)
    with GLContext() as gl, Renderer(str(stage), settings, gl=gl) as r:
        r.render(1.0, aovs=("color",))                     # warm-up: compile, upload
        walls, cpus = [], []
        for i in range(args.frames):
            t0, c0 = time.perf_counter(), time.process_time()
            r.render(2.0 + i, aovs=("color",))
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", help="A (baked) stage; default: the demo bake, else the synthetic sphere.")
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--frames", type=int, default=9, help="Frames of the long CLI run (and timed render frames).")
    ap.add_argument("--method", default="diffuse")
    ap.add_argument("--ext", action="append", choices=("png", "exr"), help="Output format(s); default both.")
    ap.add_argument("--repeat", type=int, default=3, help="CLI runs per figure (median).")
    ap.add_argument("--compare-tree", type=Path, help="Also time the CLI of another checkout (e.g. a git worktree "
                                                      "of an older commit) in the same rounds.")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.stage:
            stage = Path(args.stage).resolve()
        elif DEMO.exists():
            stage = DEMO
        else:
            from render import default_stage
            stage = default_stage(tmp, 256, 5)
        print(f"stage {stage}, {args.width}x{args.height}, {args.method}, {args.frames} frames, "
              f"{args.repeat} interleaved repeats (medians)")
        exts = args.ext or ("png", "exr")
        trees = [("", HERE.parent)] + ([(f" ({args.compare_tree.name})", args.compare_tree.resolve())]
                                       if args.compare_tree else [])
        rows = [(ext, label, tree) for ext in exts for label, tree in trees]
        frame, frame_cpu = [], []
        per, ratio, cpu, cpu_ratio = ({r[:2]: [] for r in rows} for _ in range(4))
        for _ in range(args.repeat):                 # interleaved: each ratio pairs figures taken together
            for ext, label, tree in rows:
                f0 = render_frame_time(stage, args)
                one = cli_wall(stage, tmp, 1, args, ext, tree)
                many = cli_wall(stage, tmp, args.frames, args, ext, tree)
                f1 = render_frame_time(stage, args)
                frame += [f0[0], f1[0]]
                frame_cpu += [f0[1], f1[1]]
                key = (ext, label)
                per[key].append((many[0] - one[0]) / (args.frames - 1))
                cpu[key].append((many[1] - one[1]) / (args.frames - 1))
                ratio[key].append(per[key][-1] / statistics.mean([f0[0], f1[0]]))
                cpu_ratio[key].append(cpu[key][-1] / statistics.mean([f0[1], f1[1]]))
        print(f"{'':40} {'wall ms/frame':>14} {'ratio':>7} {'CPU ms/frame':>13} {'ratio':>7}")
        print(f"{'Renderer.render':40} {1e3 * statistics.median(frame):14.1f} {'':7} "
              f"{1e3 * statistics.median(frame_cpu):13.1f}")
        for key in per:
            name = f"render --frames 1:{args.frames} -o .{key[0]}{key[1]}"
            print(f"{name:40} {1e3 * statistics.median(per[key]):14.1f} "
                  f"{statistics.median(ratio[key]):6.2f}x {1e3 * statistics.median(cpu[key]):13.1f} "
                  f"{statistics.median(cpu_ratio[key]):6.2f}x")
        print(f"load average {os.getloadavg()[0]:.1f} at the end (on a shared machine, the CPU ratio is the steadier)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
