"""One baked asset referenced twice against stage-scope bakes of the same set: the per-copy table.

    .venv/bin/python benchmarks/reference_twice.py [--samples 256] [--resolution 64] [--bands 4] [--keep DIR]

Writes the groove asset, its twin shot and the solo layers of
:mod:`prtusd.testing.shot` in a temporary folder (``--keep``: in DIR),
bakes the asset alone (``prtusd bake asset.usda -o asset_baked.usda``,
stage scope, seed 0), writes the shot referencing that bake twice (never
re-baked) and bakes the twin shot (the same set on the unbaked asset) in
stage scope with seeds 0 and 1, and each copy alone (the other deactivated,
seed 0). It checks the shot is fresh (``prtusd check`` exits 0, every copy
fresh for ``inspect --json`` and the renderer), renders everything at
240×135 (diffuse) and prints per copy, over the copy's pixels (primId AOV):

- ``vs seed0`` / ``vs seed1``: relative RMSE of the reference-twice render
  against the stage-scope bakes;
- ``seeds``: relative RMSE of seed 1 against seed 0 (the noise floor);
- ``ratio``: ``vs seed0 / seeds`` (the bound is 1.5);
- ``residual``: the copy baked alone against the two-copy bake, same seed:
  what the other copy's occlusion changes (mutual occlusion).

Then the same with copy A moved in front of copy B (``shot.NEAR_COPY_A``,
within B's reach): the state ``inspect`` gives each copy of that shot, and
the residual a copy within reach has (the reason such a copy must read stale).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.render.context import GLContext  # noqa: E402
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.testing import shot  # noqa: E402

PRTUSD = [sys.executable, "-m", "prtusd"]


def run(*args) -> subprocess.CompletedProcess:
    got = subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)
    return got


def bake(*args) -> None:
    got = run("bake", *args)
    if got.returncode != 0:
        raise SystemExit(f"prtusd bake {' '.join(map(str, args))} failed:\n{got.stderr}")


def render(gl, stage: Path, stale_ok: bool = False):
    with Renderer(str(stage), RenderSettings(width=240, height=135, aov="primId"), None, gl=gl) as r:
        frame = r.render(None)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
    if (frame.stale_prims and not stale_ok) or frame.fallback_prims:
        raise SystemExit(f"{stage.name}: stale {frame.stale_prims}, fallback {frame.fallback_prims}")
    return frame, ids


def measure(root: Path, settings: list[str], copies=(shot.COPY_A, shot.COPY_B)) -> tuple[list[dict], dict]:
    inputs = shot.write_inputs(root, copies)
    bake(inputs["asset"], "-o", root / "asset_baked.usda", *settings)
    stage = shot.write_shot(root, copies)
    for out, (name, extra) in shot.STAGE_BAKES.items():
        bake(inputs[name], "-o", root / f"{out}.usda", *settings, *extra)
    check = run("check", stage)
    states = {m["path"]: m["prt"]["state"] for m in json.loads(run("inspect", stage, "--json").stdout)["meshes"]}
    near = copies[0] != shot.COPY_A
    if not near and (check.returncode != 0 or set(states.values()) != {"fresh"}):
        raise SystemExit(f"the shot is not fresh: check {check.returncode}, inspect {states}\n{check.stdout}")
    frames = {}
    with GLContext() as gl:
        for name in ("shot", *shot.STAGE_BAKES):
            frames[name], got = render(gl, root / f"{name}.usda", stale_ok=near and name == "shot")
            ids = got if name == "shot" else ids
    return shot.copy_table(frames, ids), states


def table(rows: list[dict]) -> None:
    for r in rows:
        print(f"{r['copy']:<7} {r['pixels']:>6} {r['vs_seed0']:>9.5f} {r['vs_seed1']:>9.5f} {r['seeds']:>8.5f} "
              f"{r['ratio']:>6.2f} {r['residual']:>9.5f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--bands", type=int, default=4)
    ap.add_argument("--keep", type=Path, help="write the stages and bakes here (kept)")
    args = ap.parse_args()
    settings = ["--resolution", str(args.resolution), "--samples", str(args.samples), "--bands", str(args.bands)]
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep.absolute() if args.keep else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        rows, _ = measure(root, settings)
        near_rows, near_states = measure(root / "near", settings, (shot.NEAR_COPY_A, shot.COPY_B))
    print(f"reference twice vs stage scope, 240x135 diffuse, {args.resolution}^2 texels, "
          f"{args.samples} samples, {args.bands} bands (relative RMSE over each copy's pixels)")
    header = f"{'copy':<7} {'pixels':>6} {'vs seed0':>9} {'vs seed1':>9} {'seeds':>8} {'ratio':>6} {'residual':>9}"
    print(header)
    table(rows)
    print(f"\ncopy A at {shot.NEAR_COPY_A[1]}, in front of copy B (the shot's states: "
          + ", ".join(f"{p.split('/')[2]} {s}" for p, s in sorted(near_states.items())) + ")")
    print(header)
    table(near_rows)
    bad = [r["copy"] for r in rows if not r["vs_seed0"] <= 1.5 * r["seeds"]]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
