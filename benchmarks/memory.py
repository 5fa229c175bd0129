#!/usr/bin/env python3
"""Texture memory of the default bake against the paper's fixed bake: bytes, bake time, error (docs/memory.md).

    .venv/bin/python benchmarks/memory.py                                  # stages/demo.usda, print the table
    .venv/bin/python benchmarks/memory.py --doc docs/memory.md             # ... and rewrite the doc's tables
    .venv/bin/python benchmarks/memory.py --stages stages/demo.usda,stages/demo_zup.usda
    .venv/bin/python benchmarks/memory.py --acceptance [--doc docs/memory.md]   # the acceptance measurement

Bakes compared (one seed, every core):

``default``
    ``BakeSettings()``: per prim resolution (texel density, memory budget),
    bands, analytic mode, adaptive sampling, precision ``auto``.
``fixed-float``
    ``BakeSettings.fixed(1024, 256, 5, "float")``: the paper's setting, fp32.
``fixed-half``
    ``BakeSettings.fixed(1024, 256, 5, "half")``. Same seed, same rays as
    fixed-float, so by default it is **not traced again**: it is fixed-float's
    folder with every texture rewritten at half precision (the values a half
    bake stores, rounded by the same OpenImageIO writer) and the layer's
    ``prt:transfer:precision`` set to ``half``; its bake time is fixed-float's.
    ``--bake-half`` bakes it for real instead.

Error: each bake's frame (``--method diffuse`` and ``tpfl``) against the
reference path tracer (:mod:`prtusd.reference`; ``model="diffuse"`` for
diffuse, ``"full"`` for TPFL) of the same camera, size and black background,
with :func:`prtusd.tools.bench_report.frame_errors` over the pixels geometry fully covers
in both frames: ``rel_rmse`` = RMSE / RMS of the reference, and the same with the reference's noise variance removed (``rel_rmse_debiased``, the
PRT frame's own distance; see :mod:`prtusd.tools.bench`). ``rel_ref_noise`` is the
reference's RMS standard error relative to its RMS.

Acceptance (``--acceptance``): on a stage built here — a sphere
(r 0.5, centre 1 up) over a 2-triangle floor of half-size 8 under a
DomeLight with stages/env/sky.exr, a camera looking down at the sphere and
its shadow, the floor filling the frame up to its far edge — the default
bake must store at most half the texture bytes of fixed-half, and each of
its frames (diffuse, TPFL) must be at most 1.25× as far from the reference
as fixed-half's, in relative RMSE both plain and debiased. ``--diagnose`` (on
by default when it fails) bakes the default with one decision forced back to
the fixed bake's (resolution 1024, 5 bands, fixed 256 rays) to show which
decision costs the error.

Everything is cached under ``--out`` (default build/memory): references by
stage content, frame width, spp and seed; bakes by stage content, settings
and the content of the package's code (:func:`code_digest`: a changed
decision rule re-bakes). Delete the folder to measure again.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))

import prtusd  # noqa: E402,F401  (registers the schema)
from prtusd.bake.pipeline import bake_stage
from prtusd.bake.settings import BakeSettings
from prtusd.render.methods import by_name
from prtusd.store import textures  # noqa: E402
from prtusd.store.record import texture_folder  # noqa: E402
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.tools import bench, bench_report

METHODS = ("diffuse", "tpfl")
#: Bakes of the comparison, in table order.
CONFIGS = ("default", "fixed-float", "fixed-half")
#: Acceptance thresholds of the per-prim decisions.
MAX_BYTES_RATIO = 0.5
MAX_ERROR_RATIO = 1.25
BEGIN, END = "<!-- memory:begin -->", "<!-- memory:end -->"
ACC_BEGIN, ACC_END = "<!-- acceptance:begin -->", "<!-- acceptance:end -->"


def log(*args) -> None:
    print(*args, flush=True)


# ----------------------------------------------------------------- settings

def settings_of(config: str, jobs: int, seed: int) -> BakeSettings:
    if config == "default":
        return BakeSettings(jobs=jobs, seed=seed)
    if config == "fixed-float":
        return BakeSettings.fixed(1024, 256, 5, "float", jobs=jobs, seed=seed)
    if config == "fixed-half":
        return BakeSettings.fixed(1024, 256, 5, "half", jobs=jobs, seed=seed)
    diag = {"default+res1024": dict(resolution=1024), "default+bands5": dict(bands=5),
            "default+fixed-rays": dict(tolerance=0.0)}
    if config in diag:
        return replace(BakeSettings(jobs=jobs, seed=seed), **diag[config])
    raise ValueError(config)


# ----------------------------------------------------------------- bakes

def code_digest() -> str:
    """SHA-256 (12 hex digits) of every ``prtusd/**/*.py`` and ``glsl/**`` file: what a bake's bytes depend on."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted([*(REPO / "prtusd").rglob("*.py"), *(p for p in (REPO / "glsl").rglob("*") if p.is_file())]):
        h.update(str(f.relative_to(REPO)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:12]


def bake(stage: Path, folder: Path, config: str, args) -> dict:
    """Bake ``config`` of ``stage`` into ``folder/<config>/baked.usda`` (cached); its figures."""
    s = settings_of(config, args.jobs, args.seed)
    digest = bench.stage_digest(stage) + "-" + code_digest()
    out = folder / config / "baked.usda"
    info_path = folder / config / "info.json"
    if info_path.is_file() and out.is_file():
        info = json.loads(info_path.read_text())
        if info.get("stage_digest") == digest and info.get("settings") == s.hashed():
            return info
    if (folder / config).exists():
        shutil.rmtree(folder / config)
    if config == "fixed-half" and not args.bake_half:
        info = convert_to_half(bake(stage, folder, "fixed-float", args), folder / config)
    else:
        log(f"  baking {config} ...")
        t0 = time.perf_counter()
        result = bake_stage(str(stage), str(out), s)
        wall = time.perf_counter() - t0
        info = {"layer": str(out), "seconds": result.seconds, "wall_s": wall, "rays": result.rays,
                "texels": result.texels, "texture_bytes": result.bytes["textureBytes"],
                "file_bytes": result.bytes["fileBytes"], "decisions": result.decisions, "converted": False}
    info.update(stage_digest=digest, settings=s.hashed(), config=config)
    info_path.write_text(json.dumps(info, indent=1, sort_keys=True))
    return info


def convert_to_half(src: dict, dest: Path) -> dict:
    """fixed-half from fixed-float: the same folder, textures rewritten as half (module docs)."""
    from pxr import Sdf

    log("  fixed-half: converting fixed-float's textures (same rays) ...")
    src_layer = Path(src["layer"])
    shutil.copytree(src_layer.parent, dest)
    layer_path = dest / src_layer.name
    total = 0
    for exr in sorted(texture_folder(layer_path).glob("*.exr")):
        tex = textures.read_sh_texture(exr)
        textures.write_sh_texture(exr, tex.data, bands=tex.bands, kind=tex.kind, precision="half",
                                  metadata=tex.metadata)
        h, w = tex.data.shape[:2]
        total += textures.texture_bytes(w, h, int(np.prod(tex.data.shape[2:])), "half")
    layer = Sdf.Layer.FindOrOpen(str(layer_path))
    for spec_path in _prim_specs(layer):
        attr = layer.GetAttributeAtPath(spec_path.AppendProperty("prt:transfer:precision"))
        if attr is not None:
            attr.default = "half"
    layer.Save()
    return {"layer": str(layer_path), "seconds": src["seconds"], "wall_s": src["wall_s"], "rays": src["rays"],
            "texels": src["texels"], "texture_bytes": total,
            "file_bytes": sum(p.stat().st_size for p in texture_folder(layer_path).glob("*.exr")),
            "decisions": src["decisions"], "converted": True}


def _prim_specs(layer):
    out = []
    layer.Traverse("/", lambda p: out.append(p) if p.IsPrimPath() else None)
    return out


# ----------------------------------------------------------------- frames and errors

def reference(stage: Path, folder: Path, model: str, args) -> dict:
    """``color, alpha, stderr, seconds`` of the reference of ``model`` (cached)."""
    from prtusd.reference import ReferenceSettings, render

    key = bench.short_key(bench.stage_digest(stage), model, args.width, args.ref_spp, args.seed)
    path = folder / "reference" / f"{model}-{key}.npz"
    if path.is_file():
        with np.load(path) as z:
            return {k: z[k] for k in ("color", "alpha", "stderr", "seconds")}
    log(f"  reference {model}, {args.ref_spp} spp ...")
    rs = ReferenceSettings(width=args.width, spp=args.ref_spp, seed=args.seed, jobs=args.jobs,
                           background="black", model=model)
    img = render(str(stage), rs)
    ref = {"color": img.color, "alpha": img.alpha, "stderr": img.stderr, "seconds": np.float64(img.seconds)}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **ref)
    return ref


def errors(layer: str, refs: dict, gl, width: int) -> dict:
    """Per method: :func:`prtusd.tools.bench_report.frame_errors` plus the relative figures of the module docs."""
    from prtusd.render.engine import Renderer, RenderSettings

    out = {}
    for method in METHODS:
        ref = refs[by_name(method).reference_model]
        with Renderer(layer, RenderSettings(width=width, method=method, background="black"), gl=gl) as r:
            frame = r.render(aovs=("color",)).color
        e = bench_report.frame_errors(frame, ref["color"], ref["alpha"], ref["stderr"])
        rel = e["rel_rmse"] / e["rmse"] if e["rmse"] > 0 else 0.0          # 1 / RMS of the reference
        e["rel_rmse_debiased"] = e["rmse_debiased"] * rel
        e["rel_ref_noise"] = e["ref_noise"] * rel
        out[method] = e
    return out


# ----------------------------------------------------------------- one stage

def measure(stage: Path, folder: Path, configs, args, gl) -> dict:
    folder.mkdir(parents=True, exist_ok=True)
    log(f"{stage}:")
    refs = {m: reference(stage, folder, m, args) for m in ("diffuse", "full")}
    rows = {}
    for config in configs:
        info = bake(stage, folder, config, args)
        info["errors"] = errors(info["layer"], refs, gl, args.width)
        rows[config] = info
    return {"stage": stage, "rows": rows, "refs": refs}


def _mb(n: int) -> str:
    return f"{n / 1e6:.2f}" if n < 1e8 else f"{n / 1e6:.0f}"


def table(result: dict) -> str:
    rows = result["rows"]
    base = rows.get("fixed-float") or next(iter(rows.values()))
    head = ("| bake | texture MB | × fp32 | bake s | Mrays | " +
            " | ".join(f"{m} rel. RMSE (− ref. noise)" for m in METHODS) + " |")
    lines = [head, "|:---|---:|---:|---:|---:|" + "---:|" * len(METHODS)]
    for config, r in rows.items():
        cells = [f"{r['errors'][m]['rel_rmse']:.4f} ({r['errors'][m]['rel_rmse_debiased']:.4f})" for m in METHODS]
        secs = f"{r['seconds']:.1f}" + (" (same rays)" if r.get("converted") else "")
        lines.append(f"| {config} | {_mb(r['texture_bytes'])} | {r['texture_bytes'] / base['texture_bytes']:.3f} "
                     f"| {secs} | {r['rays'] / 1e6:.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def decisions_table(decisions: dict) -> str:
    lines = ["| prim | mode | resolution | bands | precision | rays/texel (cap) |", "|:---|:---|---:|---:|:---|---:|"]
    for prim, d in sorted(decisions.items()):
        mode = d.get("mode", {}).get("value", "texture")
        res = d.get("resolution", {}).get("value")
        smp = d.get("samples", {})
        lines.append(f"| {prim} | {mode} | {'–' if mode == 'analytic' else f'{res}²'} | "
                     f"{d.get('bands', {}).get('value', '–')} | "
                     f"{'–' if mode == 'analytic' else d.get('precision', {}).get('value', '–')} | "
                     f"{smp.get('value', 0):.1f} ({smp.get('cap', '–')}) |")
    return "\n".join(lines)


def noise_line(result: dict, args) -> str:
    """The reference's spp, noise (relative RMS standard error) and render time."""
    any_row = next(iter(result["rows"].values()))
    parts = [f"{by_name(m).reference_model} {any_row['errors'][m]['rel_ref_noise']:.4f}" for m in METHODS]
    secs = ", ".join(f"{m} {float(result['refs'][m]['seconds']):.0f} s" for m in ("diffuse", "full"))
    return (f"Reference: {args.ref_spp} spp, relative RMS noise {', '.join(parts)} (rendered in {secs}); "
            f"frames {args.width} px wide, the stage's camera, black background.")


# ----------------------------------------------------------------- acceptance

def acceptance_stage(folder: Path) -> Path:
    """The acceptance stage of the module docs (no test or default was tuned on it)."""
    folder.mkdir(parents=True, exist_ok=True)
    b = stagegen.StageBuilder(folder / "acceptance.usda")
    floor_mat = b.material("FloorMat", diffuse_color=(0.8, 0.8, 0.8), roughness=0.5)
    sphere_mat = b.material("SphereMat", diffuse_color=(0.8, 0.8, 0.8), roughness=0.5)
    b.mesh("Floor", meshes.plane(8.0), material=floor_mat)
    b.mesh("Sphere", meshes.uv_sphere(0.5, segments=32, rings=16), material=sphere_mat, translate=(0.0, 1.0, 0.0))
    b.dome(texture=REPO / "stages" / "env" / "sky.exr")
    b.camera(eye=(0.0, 2.2, 4.5), target=(0.0, 0.4, 0.0))
    return b.save()


def acceptance(args, gl) -> tuple[bool, str]:
    folder = Path(args.out) / "acceptance"
    stage = acceptance_stage(folder)
    result = measure(stage, folder, CONFIGS, args, gl)
    d, f = result["rows"]["default"], result["rows"]["fixed-half"]
    bytes_ratio = d["texture_bytes"] / f["texture_bytes"]
    ok = bytes_ratio <= MAX_BYTES_RATIO
    lines = [f"texture bytes: default {d['texture_bytes']:,} / fixed-half {f['texture_bytes']:,} = "
             f"{bytes_ratio:.3f} (≤ {MAX_BYTES_RATIO}: {'yes' if bytes_ratio <= MAX_BYTES_RATIO else 'NO'})"]
    for method in METHODS:
        for key, what in (("rel_rmse", "rel. RMSE"), ("rel_rmse_debiased", "rel. RMSE − ref. noise")):
            a, b = d["errors"][method][key], f["errors"][method][key]
            ratio = a / b if b > 0 else math.inf
            ok &= ratio <= MAX_ERROR_RATIO
            lines.append(f"{method} {what}: default {a:.4f} / fixed-half {b:.4f} = {ratio:.3f} "
                         f"(≤ {MAX_ERROR_RATIO}: {'yes' if ratio <= MAX_ERROR_RATIO else 'NO'})")
    lines.append(f"bake time: default {d['seconds']:.1f} s, fixed {f['seconds']:.1f} s; "
                 f"rays {d['rays'] / 1e6:.0f} M vs {f['rays'] / 1e6:.0f} M")
    lines.append("ACCEPTANCE " + ("PASS" if ok else "FAIL"))
    text = ["\n".join(lines), "", table(result), "", noise_line(result, args), "",
            "Default bake's decisions:", "", decisions_table(d["decisions"])]
    if args.diagnose or (args.diagnose is None and not ok):
        diag = measure(stage, folder, ("default+res1024", "default+bands5", "default+fixed-rays"), args, gl)
        diag["rows"] = {**result["rows"], **diag["rows"]}
        text += ["", "Diagnosis: the default bake with one decision forced back to the fixed bake's:", "",
                 table(diag)]
    return ok, "\n".join(text)


# ----------------------------------------------------------------- the machine and the doc

def machine(gl) -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import subprocess

    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip() or "?"
    return (f"{os.cpu_count()} cores ({cpu}), OpenGL {gl.renderer}, prtusd {prtusd.__version__} "
            f"(commit {head}, code {code_digest()})")


def replace_block(doc: Path, begin: str, end: str, body: str) -> None:
    text = doc.read_text()
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise SystemExit(f"{doc} has no {begin} … {end} markers")
    doc.write_text(pattern.sub(lambda _: f"{begin}\n\n{body}\n\n{end}", text))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", default="stages/demo.usda", help="Comma-separated stages (default the demo).")
    ap.add_argument("--out", default="build/memory", help="Cache folder (default build/memory).")
    ap.add_argument("--width", type=int, default=320, help="Frame width (default 320).")
    ap.add_argument("--ref-spp", type=int, default=4096, help="Reference samples per pixel (default 4096).")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="Threads (default: every core).")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bake-half", action="store_true", help="Bake fixed-half instead of converting fixed-float.")
    ap.add_argument("--acceptance", action="store_true", help="Run the acceptance measurement of the per-prim decisions instead.")
    ap.add_argument("--diagnose", action=argparse.BooleanOptionalAction, default=None,
                    help="Acceptance: also bake the default with one decision forced (default: when it fails).")
    ap.add_argument("--doc", type=Path, default=None, help="Rewrite the tables between this doc's markers.")
    args = ap.parse_args()
    from prtusd.render.context import GLContext

    with GLContext() as gl:
        where = machine(gl)
        log(where)
        if args.acceptance:
            ok, text = acceptance(args, gl)
            log("\n" + text)
            if args.doc:
                replace_block(args.doc, ACC_BEGIN, ACC_END,
                              f"`{command(args)}` on {where}:\n\n```\n{text.split(chr(10) + chr(10))[0]}\n```\n\n"
                              + "\n\n".join(text.split("\n\n")[1:]))
            return 0 if ok else 1
        blocks = [f"`{command(args)}` on {where}."]
        for name in args.stages.split(","):
            stage = (REPO / name).resolve() if not Path(name).is_absolute() else Path(name)
            result = measure(stage, Path(args.out) / stage.stem, CONFIGS, args, gl)
            body = [f"### {stage.relative_to(REPO) if stage.is_relative_to(REPO) else stage}", "",
                    table(result), "", noise_line(result, args), "", "Default bake's decisions:", "",
                    decisions_table(result["rows"]["default"]["decisions"])]
            log("\n" + "\n".join(body) + "\n")
            blocks.append("\n".join(body))
        if args.doc:
            replace_block(args.doc, BEGIN, END, "\n\n".join(blocks))
            log(f"updated {args.doc}")
    return 0


def command(args) -> str:
    parts = [".venv/bin/python benchmarks/memory.py"]
    if args.acceptance:
        parts.append("--acceptance")
    elif args.stages != "stages/demo.usda":
        parts.append(f"--stages {args.stages}")
    if args.ref_spp != 4096:
        parts.append(f"--ref-spp {args.ref_spp}")
    if args.width != 320:
        parts.append(f"--width {args.width}")
    if args.bake_half:
        parts.append("--bake-half")
    if args.doc:
        parts.append(f"--doc {args.doc}")
    return " ".join(parts)


if __name__ == "__main__":
    sys.exit(main())
