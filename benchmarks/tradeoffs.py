#!/usr/bin/env python3
"""Refresh the measured tables of docs/tradeoffs.md from a ``prtusd bench`` folder.

    .venv/bin/python benchmarks/tradeoffs.py build/bench docs/tradeoffs.md

(``make bench`` runs ``prtusd bench stages/demo.usda -o build/bench/demo …``
and then this.) Reads ``build/bench/demo/results.csv`` — the rows of the view
benched last —, the cached reference frames and the kept PRT frames; runs
the **lobe sweep** (below) into ``build/bench/lobe-<roughness>/`` (cached
like any bench); and replaces what lies between ``<!-- bench:begin -->``
and ``<!-- bench:end -->`` in the document with:

- the full table and the trends of ``results.md`` (:mod:`prtusd.tools.bench`);
- the error **per prim** of the demo's band sweep (every method against its
  reference, over each prim's fully covered pixels, found with the primId
  AOV), beside each prim's roughness;
- the lobe sweep: a metallic sphere over a metallic floor
  (:func:`prtusd.testing.stages.sphere_over_plane`) under a **constant** dome,
  whose SH is exact in one coefficient, so the only band limit left is the
  glossy lobe's (Σ C L T ρ = L₀/√(4π) Σ T_j ρ_j): TPFL against the full
  reference for bands 2–6 at several roughnesses.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.render.engine import Renderer, RenderSettings  # noqa: E402
from prtusd.render.methods import by_name
from prtusd.store.images import read_image  # noqa: E402
from prtusd.tools import bench, bench_plan, bench_report  # noqa: E402

BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
LOBE_ROUGHNESS = (0.25, 0.5, 0.8)
LOBE_SWEEP = dict(samples=(256,), bands=(2, 3, 4, 5, 6), resolution=(64,), precision=("float",),
                  methods=("tpfl",), width=160, ref_spp=1024)


def prim_ids(folder: Path, row: dict) -> tuple[np.ndarray, dict, dict]:
    """(H, W) prim ids of the view, id → prim path, prim path → roughness."""
    from prtusd.usd.stage import read_scene

    layer = folder / "bakes" / row["key"] / "baked.usda"
    settings = RenderSettings(width=row["width"], height=row["height"], method="diffuse", msaa=1)
    with Renderer(str(layer), settings) as r:
        ids = r.render(aovs=("primId",)).aovs["primId"][..., 0]
        names = {m.prim_id: m.path for m in r.index.current.meshes}
    scene = read_scene(str(layer))
    rough = {m.path: float(scene.materials[int(m.face_material[0])].roughness) for m in scene.meshes}
    return ids, names, rough


def per_prim_table(folder: Path, rows: list[dict]) -> str:
    """Band sweep: debiased RMSE per prim and method (module docs)."""
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["samples"], r["resolution"], r["precision"]), []).append(r)
    sweep = max(groups.values(), key=lambda g: len({r["bands"] for r in g}))
    bands = sorted({r["bands"] for r in sweep})
    if len(bands) < 2:
        return ""
    ids, names, rough = prim_ids(folder, sweep[0])
    view = rows[0]["view"]
    refs = {}
    lines = ["| prim | roughness | method | " + " | ".join(f"B = {b}" for b in bands) + " |",
             "|:---|---:|:---|" + "---:|" * len(bands)]
    for pid, path in sorted(names.items(), key=lambda kv: -rough[kv[1]]):
        for method in bench_plan.unique(r["method"] for r in sweep):
            model = by_name(method).reference_model
            if model not in refs:
                with np.load(folder / "reference" / f"{model}-{view}.npz") as z:
                    refs[model] = {k: z[k] for k in ("color", "alpha", "stderr")}
            ref = refs[model]
            cells = []
            for b in bands:
                row = next((r for r in sweep if r["bands"] == b and r["method"] == method), None)
                frame = read_image(folder / "frames" / view / f"{row['key']}.{method}.exr") if row else None
                if frame is None:
                    cells.append("–")
                    continue
                mask = (ids == pid) & (frame[..., 3] == 1.0) & (ref["alpha"] == 1.0)
                if not mask.any():
                    cells.append("–")
                    continue
                d = frame[..., :3][mask].astype(np.float64) - ref["color"][mask]
                mse = float(np.mean(d * d)) - float(np.mean(ref["stderr"][mask].astype(np.float64) ** 2))
                cells.append(f"{math.sqrt(max(mse, 0.0)):.4f}")
            lines.append(f"| {path} | {rough[path]:.2f} | {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def lobe_table(folder: Path) -> str:
    """The lobe sweep (module docs), run or reused, as a table of RMSE with the reference's noise removed."""
    from prtusd.shmath import zonal
    from prtusd.testing import stages as stagegen

    lines = ["| roughness | cosⁿ exponent | " + " | ".join(f"B = {b}" for b in LOBE_SWEEP["bands"]) + " |",
             "|---:|---:|" + "---:|" * len(LOBE_SWEEP["bands"])]
    for roughness in LOBE_ROUGHNESS:
        out = folder / f"lobe-{roughness:g}"
        out.mkdir(parents=True, exist_ok=True)
        stage = stagegen.sphere_over_plane(out / "stage.usda", segments=48, rings=24, roughness=roughness,
                                           metallic=1.0)
        rows = bench.run_bench(str(stage), str(out), bench.BenchSettings(**LOBE_SWEEP)).rows
        cells = [f"{next(r for r in rows if r['bands'] == b)['rmse_debiased']:.4f}" for b in LOBE_SWEEP["bands"]]
        lines.append(f"| {roughness:g} | {zonal.roughness_to_exponent(roughness):.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="The bench folder (demo/ holds prtusd bench's output).")
    ap.add_argument("doc", type=Path, help="The Markdown document holding the bench markers.")
    args = ap.parse_args()
    demo = args.folder / "demo"
    rows = bench.read_rows(demo / "results.csv")
    if not rows:
        print(f"no rows in {demo / 'results.csv'}", file=sys.stderr)
        return 2
    view = rows[-1]["view"]
    rows = [r for r in rows if r["view"] == view]
    frames = demo / "frames" / view
    r0 = rows[0]
    body = [BEGIN, "",
            f"Stage `{r0['stage']}`, {r0['width']}×{r0['height']} px, reference {r0['ref_spp']} spp, converged "
            f"bakes {r0['converged_samples']} rays per texel, prtusd {r0['version']} (view `{view}`).", "",
            "### All settings", "",
            "Pareto: `t` / `b` marks the front of RMSE against bake time / texture bytes, per method.", "",
            bench_report.markdown_table(rows), "", "### Trends", "",
            bench_report.markdown_trends(rows, frames), ""]
    prims = per_prim_table(demo, rows)
    if prims:
        body += ["### Band sweep per prim (RMSE against the reference, its noise removed)", "", prims, ""]
    lobe = LOBE_SWEEP
    body += ["### Lobe sweep: constant dome, metallic sphere and floor (TPFL, RMSE with the reference's noise "
             "removed)", "",
             f"{lobe['samples'][0]} rays per texel, {lobe['resolution'][0]}² texels, {lobe['width']} px wide, "
             f"reference {lobe['ref_spp']} spp.", "", lobe_table(args.folder), ""]
    body.append(END)
    text = args.doc.read_text()
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        print(f"{args.doc} has no {BEGIN} … {END} markers", file=sys.stderr)
        return 2
    args.doc.write_text(pattern.sub(lambda _: "\n".join(body), text))
    print(f"updated {args.doc} from {len(rows)} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
