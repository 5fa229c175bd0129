r"""``prtusd bench``: the speed–accuracy trade of a bake, measured.

For every bake setting of a sweep (rays per texel, SH bands, texture
resolution, texture precision) this bakes the stage, renders each PRT
method, and compares the frames with one Monte Carlo reference frame of
the same view (:mod:`prtusd.reference`). It writes ``results.csv`` (one row
per setting and method), ``results.md`` (the table and the trends) and
``pareto.png`` (error against bake time and against texture bytes).
:func:`run_bench` runs it; the sweep and the CSV are
:mod:`prtusd.tools.bench_plan`'s, the error figures and the report
:mod:`prtusd.tools.bench_report`'s.

Conventions
-----------
Sweep
    By default one factor at a time around the **centre**
    :data:`prtusd.tools.bench_plan.CENTRE` (samples 64, bands 5, resolution
    256, half): for each factor, every value of its list with the other
    factors at their centre. A factor's centre is ``CENTRE``'s value when its
    list holds it, else the middle entry of its list. ``grid=True`` takes the
    full product (:func:`prtusd.tools.bench_plan.plan`). Settings are named
    by :attr:`prtusd.tools.bench_plan.Setting.key`, e.g. ``s64-b5-r256-half``.
References
    One reference frame per stage, view and material model, rendered with
    ``background="black"`` and cached in ``DIR/reference/`` (reused by any
    later run with the same stage files, camera, size, spp and seed):
    ``--method diffuse`` is compared with ``model="diffuse"``, ``tp`` and
    ``tpfl`` (the GGX lobe) with ``model="full"`` and ``lobe="ggx"`` (the
    shading of docs/conventions.md), so their error holds the lobe's
    approximation too; the ``tpfl-phong`` row (Phong lobe) with
    ``lobe="phong"``, PRT's own error (:func:`prtusd.tools.bench_plan.reference_key`).
Error figures (columns ``rmse`` … ``flip``)
    Over the pixels that geometry covers **fully in both** frames
    (alpha 1): silhouettes measure the rasterizer's MSAA against the
    reference's pixel filter, not PRT. ``rmse`` is over pixels and RGB
    channels of linear radiance; ``rmse_debiased`` is
    :math:`\sqrt{\max(0, \mathrm{MSE} - \overline{s^2})}` with :math:`s`
    the reference's per-pixel standard error, an estimate of PRT's own
    error without the reference's noise (``ref_noise`` is
    :math:`\sqrt{\overline{s^2}}`); ``rel_rmse`` divides by the reference's
    RMS; ``psnr`` uses peak 1 on linear radiance; ``flip`` is the mean of
    HDR-FLIP's map (:func:`prtusd.tools.metrics.flip`) over the same pixels, both
    images made equal outside them.
Sampling error (column ``rmse_converged``)
    RMSE, same pixels, against the same method's frame from a bake with
    ``converged_samples`` rays per texel (default 16 × the largest sample
    count), float precision, same bands and resolution. It is measured for
    every (bands, resolution) pair that the sweep bakes at more than one
    sample count, blank elsewhere: it isolates the transfer's Monte Carlo
    noise from the band limit, the texture resolution and the reference's
    noise.
Costs
    ``bake_s``: wall time of :func:`prtusd.bake.bake_stage` (UVs, G-buffer,
    rays, dilation, EXR writes); ``rays_per_s``: its rays over that time;
    ``texture_bytes``: Σ width·height·channels·bytes of the transfer
    textures as stored (the paper's measure, ``inspect``'s
    ``textureBytes``); ``render_fps``: 1 / the median wall time of
    ``timed_frames`` frames (:meth:`prtusd.render.engine.Renderer.render`, colour
    read back) after one warm-up frame, on whatever OpenGL the machine has.
Resuming
    A row is identified by ``(view, key, method)``; rows already in
    ``results.csv`` are kept and skipped, and the CSV is appended row by row,
    so an interrupted run loses at most the setting in progress. Bakes live
    in ``DIR/bakes/<key>/`` with a ``json`` of their figures and are
    reused while the stage's files are unchanged; frames are kept in
    ``DIR/frames/<view>/`` (EXR).
Contact sheet
    ``--contact-sheet SHEET.png``: per table row its frame, the reference
    and the FLIP map of the ``flip`` column side by side, labelled with the
    row's errors and costs (:func:`bench_sheet_rows`, drawn by
    :func:`prtusd.tools.contact.write_sheet` as ``diff``'s sheet is).
Plot
    ``pareto.png`` needs matplotlib (``pip install 'prtusd[plot]'``);
    without it the plot is skipped with a warning and everything else is
    written.
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdUtils

from prtusd.bake import pipeline
from prtusd.bake.settings import BakeSettings
from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.core.version import __version__
from prtusd.reference.renderer import ReferenceSettings, render
from prtusd.render.context import GLContext
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store import provenance
from prtusd.store.images import read_image, write_image
from prtusd.store.textures import read_texture_header
from prtusd.tools.bench_plan import (
    BenchSettings,
    Setting,
    append_row,
    converged_pairs,
    plan,
    read_rows,
    reference_key,
    split_method,
    unique,
)
from prtusd.tools.bench_report import (
    flip_map,
    frame_errors,
    masked_rmse,
    write_markdown,
    write_plot,
)
from prtusd.tools.contact import SheetRow, display, require_matplotlib, write_sheet
from prtusd.tools.metrics import magma
from prtusd.usd import schema


def stage_digest(stage_path: str | Path) -> str:
    """SHA-256 of the bytes of every file the stage uses (layers and assets)."""
    layers, assets, _ = UsdUtils.ComputeAllDependencies(Sdf.AssetPath(str(Path(stage_path).absolute())))
    files = sorted({lay.realPath for lay in layers if lay.realPath} | {a for a in assets if a})
    return provenance.files_digest(files)


def short_key(*parts) -> str:
    """A 12-hex-digit key of ``parts`` (JSON), naming cached views and references."""
    return provenance.bytes_digest(json.dumps(parts, sort_keys=True, default=str).encode())[:12]


# ----------------------------------------------------------------- the run

@dataclass
class BenchResult:
    """What :func:`run_bench` wrote.

    Attributes
    ----------
    rows : list of dict
        Rows of this stage and view (old and new), in plan order.
    new_rows : int
        Rows measured by this run (the others were in the CSV).
    csv_path, md_path : Path
    plot_path : Path or None
        None when matplotlib is missing.
    sheet_path : Path or None
        The contact sheet, when one was asked for.
    warnings : list of str
    """

    rows: list = field(default_factory=list)
    new_rows: int = 0
    csv_path: Path | None = None
    md_path: Path | None = None
    plot_path: Path | None = None
    sheet_path: Path | None = None
    warnings: list = field(default_factory=list)

    def describe(self) -> str:
        wrote = [str(p) for p in (self.csv_path, self.md_path, self.plot_path, self.sheet_path) if p is not None]
        return f"{len(self.rows)} rows ({self.new_rows} new) -> {', '.join(wrote)}"


class _Scoped(Reporter):
    """Forwards to another reporter with every task name prefixed."""

    def __init__(self, inner: Reporter, prefix: str, warnings: list) -> None:
        self.inner, self.prefix, self.warnings = inner, prefix, warnings
        self.quiet = getattr(inner, "quiet", False)

    def begin(self, task: str, total: int, unit: str = "") -> None:
        self.inner.begin(f"{self.prefix} {task}", total, unit)

    def advance(self, n: int = 1, **figures: float) -> None:
        self.inner.advance(n, **figures)

    def end(self) -> None:
        self.inner.end()

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)
            self.inner.warn(message)


class _Bench:
    """The state of one run: folders, caches, the GL context."""

    def __init__(self, stage_path: str, out_dir: str, settings: BenchSettings, report: Reporter) -> None:
        self.stage = str(Path(stage_path).absolute())
        self.dir = Path(out_dir)
        self.settings = settings
        self.report = report
        self.warnings: list[str] = []
        self.digest = stage_digest(self.stage)
        s = settings
        self.width = s.width if (s.width or s.height) else 320
        self.view = short_key(self.digest, s.camera, self.width, s.height, s.ref_spp, s.seed)
        self.frames_dir = self.dir / "frames" / self.view
        self._refs: dict[str, dict] = {}
        self._converged: dict[tuple, np.ndarray] = {}
        self._gl = None

    # -- helpers
    def scoped(self, prefix: str) -> Reporter:
        return _Scoped(self.report, prefix, self.warnings)

    def warn(self, message: str) -> None:
        self.scoped("").warn(message)

    @property
    def gl(self):
        if self._gl is None:
            self._gl = GLContext()
        return self._gl

    def close(self) -> None:
        if self._gl is not None:
            self._gl.release()
            self._gl = None

    # -- reference frames
    def reference(self, key: str) -> dict:
        """``color, alpha, stderr`` of the cached reference ``key`` (:func:`reference_key`; rendered when missing)."""
        if key in self._refs:
            return self._refs[key]

        s = self.settings
        model, _, lobe = key.partition("-")
        path = self.dir / "reference" / f"{key}-{self.view}.npz"
        if path.is_file():
            with np.load(path) as z:
                ref = {k: z[k] for k in ("color", "alpha", "stderr")}
        else:
            rs = ReferenceSettings(width=self.width, height=s.height, camera=s.camera, spp=s.ref_spp, seed=s.seed,
                                   jobs=s.jobs, background="black", model=model, lobe=lobe or "ggx")
            img = render(self.stage, rs, report=self.scoped(f"[reference {key}]"))
            ref = {"color": img.color, "alpha": img.alpha, "stderr": img.stderr}
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez_compressed(tmp, **ref, seconds=img.seconds, spp=img.spp)
            tmp.replace(path)
        self._refs[key] = ref
        return ref

    # -- bakes
    def bake(self, setting: Setting, label: str) -> tuple[Path, dict]:
        """The baked layer of ``setting`` and its figures (reused when the stage is unchanged)."""
        s = self.settings
        bs = BakeSettings(resolution=setting.resolution, samples=setting.samples, bands=setting.bands,
                               precision=setting.precision, seed=s.seed, jobs=s.jobs, max_bands=setting.bands,
                               tolerance=0.0, analytic=False)    # the sweep measures fixed settings
        folder = self.dir / "bakes" / setting.key
        layer_path = folder / "baked.usda"
        info_path = folder / "json"
        if info_path.is_file() and layer_path.is_file():
            info = json.loads(info_path.read_text())
            if info.get("stage_digest") == self.digest and info.get("settings") == bs.hashed():
                return layer_path, info
        if folder.exists():
            shutil.rmtree(folder)
        result = pipeline.bake_stage(self.stage, str(layer_path), bs, report=self.scoped(label))
        info = {"stage_digest": self.digest, "settings": bs.hashed(), "bake_s": result.seconds, "rays": result.rays,
                "texels": result.texels, "rays_per_s": result.rays / result.seconds if result.seconds else 0.0,
                "texture_bytes": _texture_bytes(layer_path), "version": __version__}
        info_path.write_text(json.dumps(info, indent=2, sort_keys=True))
        return layer_path, info

    # -- frames
    def render(self, layer_path: Path, method: str, timed: bool) -> tuple[np.ndarray, float]:
        """(H, W, 4) colour frame of bench ``method`` and its frames per second (NaN unless ``timed``)."""
        s = self.settings
        shading, lobe = split_method(method)
        rs = RenderSettings(width=self.width, height=s.height, camera=s.camera, method=shading.name, msaa=s.msaa,
                            background="black", lobe=lobe)
        with Renderer(str(layer_path), rs, report=self.scoped(f"[render {method}]"), gl=self.gl) as r:
            frame = r.render(aovs=("color",)).color
            fps = math.nan
            if timed:
                walls = []
                for _ in range(s.timed_frames):
                    t0 = time.perf_counter()
                    r.render(aovs=("color",))
                    walls.append(time.perf_counter() - t0)
                fps = 1.0 / max(statistics.median(walls), 1e-9)
        return frame, fps

    def save_frame(self, name: str, frame: np.ndarray) -> None:
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        write_image(self.frames_dir / f"{name}.exr", frame.astype(np.float32))

    def converged(self, setting: Setting, method: str) -> np.ndarray:
        """The method's frame from the converged bake of ``setting``'s bands and resolution."""
        target = Setting(self.settings.converged(), setting.bands, setting.resolution, "float")
        key = (target.key, method)
        if key in self._converged:
            return self._converged[key]
        path = self.frames_dir / f"{target.key}.{method}.exr"
        if path.is_file():
            frame = read_image(path)
        else:
            layer_path, _ = self.bake(target, f"[converged {target.key}]")
            frame, _ = self.render(layer_path, method, timed=False)
            self.save_frame(f"{target.key}.{method}", frame)
        self._converged[key] = frame
        return frame


def _texture_bytes(layer_path: Path) -> int:
    """Σ width·height·channels·bytes of the transfer (and inter-reflection) textures of a baked layer,
    from the EXR headers (each file's own precision: T1 may be float beside a half T0)."""
    stage = Usd.Stage.Open(str(layer_path))
    total = 0
    for prim in stage.Traverse():
        rec = schema.read_transfer(prim)
        for file in (rec.file, rec.interreflection_file) if rec is not None else ():
            if not file:
                continue
            try:
                header = read_texture_header(file)
            except PrtError as exc:
                raise PrtError(f"cannot read the header of {file}: {exc}") from None
            total += header.texture_bytes
    return total



def sheet_figures(row: dict) -> str:
    """The figures line of a row on the contact sheet: its errors and costs."""
    psnr = "inf" if not math.isfinite(row["psnr"]) else f"{row['psnr']:.2f} dB"
    return (f"relative RMSE {row['rel_rmse']:.3%}   PSNR {psnr}   FLIP {row['flip']:.4f}   bake {row['bake_s']:.2f} s"
            f"   {row['texture_bytes'] / 2 ** 20:.2f} MiB   {row['render_fps']:.1f} FPS")


def bench_sheet_rows(bench: "_Bench", rows: list[dict]) -> list[SheetRow]:
    """Per table row: its frame (``DIR/frames``), the reference it was measured against, the FLIP map of the
    ``flip`` column (the same pixels) and :func:`sheet_figures`."""
    out = []
    for row in rows:
        model = reference_key(row["method"])
        ref = bench.reference(model)
        frame = read_image(bench.frames_dir / f"{row['key']}.{row['method']}.exr")
        out.append(SheetRow([(f"{row['method']} {row['key']}", display(frame)),
                             (f"reference ({model}, {bench.settings.ref_spp} spp)", display(ref["color"])),
                             ("FLIP error", magma(flip_map(frame, ref["color"], ref["alpha"])))],
                            sheet_figures(row)))
    return out


def run_bench(stage_path: str, out_dir: str, settings: BenchSettings, report: Reporter | None = None,
              contact_sheet: str | None = None) -> BenchResult:
    """Run the sweep (module docs) and write ``results.csv``, ``results.md`` and ``pareto.png``.

    ``contact_sheet``: also write a contact sheet there (:mod:`prtusd.tools.contact`), one row per table row:
    the frame, its reference and the FLIP map, labelled with the row's figures (matplotlib, checked first).

    Parameters
    ----------
    stage_path : path
        The stage to bake (never written).
    out_dir : path
        Folder of the results, bakes, frames and cached references.
    settings : BenchSettings
    report : Reporter, optional
        Each phase's task is prefixed with the setting it belongs to.

    Returns
    -------
    BenchResult
    """
    report = ensure(report)
    settings.validate()
    if contact_sheet is not None:
        require_matplotlib()
    if not Path(stage_path).is_file():
        raise PrtError(f"stage {stage_path} does not exist")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise PrtError(f"-o {out_dir} is a file; bench writes a folder")
    out.mkdir(parents=True, exist_ok=True)
    bench = _Bench(stage_path, out_dir, settings, report)
    methods = unique(settings.methods)
    todo = plan(settings)
    pairs = converged_pairs(todo)
    csv_path = out / "results.csv"
    done = {(r["view"], r["key"], r["method"]) for r in read_rows(csv_path)}
    result = BenchResult(csv_path=csv_path, md_path=out / "results.md", warnings=bench.warnings)
    try:
        for index, setting in enumerate(todo, start=1):
            missing = [m for m in methods if (bench.view, setting.key, m) not in done]
            if not missing:
                continue
            label = f"[{index}/{len(todo)} {setting.key}]"
            layer_path, info = bench.bake(setting, label)
            for method in missing:
                ref = bench.reference(reference_key(method))
                frame, fps = bench.render(layer_path, method, timed=True)
                bench.save_frame(f"{setting.key}.{method}", frame)
                errors = frame_errors(frame, ref["color"], ref["alpha"], ref["stderr"])
                conv = math.nan
                if (setting.bands, setting.resolution) in pairs:
                    conv = masked_rmse(frame, bench.converged(setting, method), ref["alpha"])
                row = {"stage": Path(stage_path).name, "view": bench.view, "key": setting.key,
                       "samples": setting.samples, "bands": setting.bands, "resolution": setting.resolution,
                       "precision": setting.precision, "method": method, "bake_s": info["bake_s"],
                       "rays": info["rays"], "rays_per_s": info["rays_per_s"], "texels": info["texels"],
                       "texture_bytes": info["texture_bytes"], "render_fps": fps, **errors,
                       "rmse_converged": conv, "ref_spp": settings.ref_spp, "width": frame.shape[1],
                       "height": frame.shape[0], "converged_samples": settings.converged(),
                       "version": __version__}
                append_row(csv_path, row)
                done.add((bench.view, setting.key, method))
                result.new_rows += 1
    finally:
        bench.close()
        order = {(s.key, m): i for i, (s, m) in enumerate(itertools.product(todo, methods))}
        rows = [r for r in read_rows(csv_path) if r["view"] == bench.view and (r["key"], r["method"]) in order]
        result.rows = sorted(rows, key=lambda r: order[r["key"], r["method"]])
        meta = {"stage": Path(stage_path).name, "view": bench.view, "camera": settings.camera or "primary camera",
                "centre": settings.centre(), "ref_spp": settings.ref_spp, "grid": settings.grid,
                "converged_samples": settings.converged(), "frames_dir": bench.frames_dir}
        write_markdown(result.md_path, result.rows, meta)
        if write_plot(out / "pareto.png", result.rows):
            result.plot_path = out / "pareto.png"
        else:
            bench.warn("matplotlib is not installed: pareto.png skipped (pip install 'prtusd[plot]')")
    if contact_sheet is not None:
        result.sheet_path = Path(write_sheet(contact_sheet, bench_sheet_rows(bench, result.rows)))
    return result
