r"""``prtusd bench``: the speed–accuracy trade of a bake, measured.

For every bake setting of a sweep (rays per texel, SH bands, texture
resolution, texture precision) this bakes the stage, renders each PRT
method, and compares the frames with one Monte Carlo reference frame of
the same view (:mod:`prtusd.reference`). It writes ``results.csv`` (one row
per setting and method), ``results.md`` (the table and the trends) and
``pareto.png`` (error against bake time and against texture bytes).

Conventions
-----------
Sweep
    By default one factor at a time around the **centre** :data:`CENTRE`
    (samples 64, bands 5, resolution 256, half): for each factor, every
    value of its list with the other factors at their centre. A factor's
    centre is :data:`CENTRE`'s value when its list holds it, else the
    middle entry of its list. ``grid=True`` takes the full product.
    Settings are named by :func:`Setting.key`, e.g. ``s64-b5-r256-half``.
References
    One reference frame per stage, view and material model, rendered with
    ``background="black"`` and cached in ``DIR/reference/`` (reused by any
    later run with the same stage files, camera, size, spp and seed):
    ``--method diffuse`` is compared with ``model="diffuse"``, ``tp`` and
    ``tpfl`` with ``model="full"`` (DESIGN.md's shading).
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
    HDR-FLIP's map (:func:`prtusd.metrics.flip`) over the same pixels, both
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
    ``timed_frames`` frames (:meth:`prtusd.render.Renderer.render`, colour
    read back) after one warm-up frame, on whatever OpenGL the machine has.
Resuming
    A row is identified by ``(view, key, method)``; rows already in
    ``results.csv`` are kept and skipped, and the CSV is appended row by row,
    so an interrupted run loses at most the setting in progress. Bakes live
    in ``DIR/bakes/<key>/`` with a ``bake.json`` of their figures and are
    reused while the stage's files are unchanged; frames are kept in
    ``DIR/frames/<view>/`` (EXR).
Plot
    ``pareto.png`` needs matplotlib (``pip install 'prtusd[plot]'``);
    without it the plot is skipped with a warning and everything else is
    written.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import shutil
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .errors import PrtError
from .progress import Reporter, ensure

__all__ = [
    "CENTRE", "COLUMNS", "BenchSettings", "BenchResult", "Setting", "frame_errors", "pareto_front",
    "plan", "read_rows", "run_bench", "stage_digest", "write_markdown", "write_plot",
]

#: The centre of the one-factor-at-a-time sweep.
CENTRE = {"samples": 64, "bands": 5, "resolution": 256, "precision": "half"}
#: Factors in sweep order.
FACTORS = ("samples", "bands", "resolution", "precision")
#: Reference material model of each render method.
REFERENCE_MODEL = {"diffuse": "diffuse", "tp": "full", "tpfl": "full"}
#: results.csv columns, in order.
COLUMNS = ("stage", "view", "key", "samples", "bands", "resolution", "precision", "method", "bake_s", "rays",
           "rays_per_s", "texels", "texture_bytes", "render_fps", "rmse", "rmse_debiased", "rel_rmse", "psnr",
           "flip", "rmse_converged", "ref_noise", "ref_spp", "width", "height", "converged_samples", "version")
_INT = {"samples", "bands", "resolution", "rays", "texels", "texture_bytes", "ref_spp", "width", "height",
        "converged_samples"}
_FLOAT = {"bake_s", "rays_per_s", "render_fps", "rmse", "rmse_debiased", "rel_rmse", "psnr", "flip",
          "rmse_converged", "ref_noise"}


# ----------------------------------------------------------------- the plan

@dataclass(frozen=True)
class Setting:
    """One bake configuration of the sweep."""

    samples: int
    bands: int
    resolution: int
    precision: str

    @property
    def key(self) -> str:
        """Folder and row name, ``s<samples>-b<bands>-r<resolution>-<precision>``."""
        return f"s{self.samples}-b{self.bands}-r{self.resolution}-{self.precision}"


@dataclass
class BenchSettings:
    """What ``prtusd bench`` sweeps and how it measures (defaults are the command's).

    Attributes
    ----------
    samples, bands, resolution : sequence of int
    precision : sequence of {"half", "float"}
    methods : sequence of {"diffuse", "tp", "tpfl"}
        Methods the renderer does not implement are skipped with a warning.
    camera : str or None
        Camera prim path (None: the stage's primary camera, as ``render``).
    width, height : int or None
        Frame size; neither gives width 320 and the camera's aspect.
    ref_spp : int
        Paths per pixel of the reference frames.
    grid : bool
        Full product of the factors instead of one factor at a time.
    jobs : int
        Threads of the bakes and the references (0: every core).
    seed : int
        Seed of the bakes and the references.
    converged_samples : int or None
        Rays per texel of the converged bakes (default 16 × max(samples)).
    timed_frames : int
        Frames timed per method (after one warm-up frame).
    msaa : int
        Samples per pixel of the PRT frames.
    """

    samples: tuple = (16, 64, 256)
    bands: tuple = (2, 3, 5)
    resolution: tuple = (128, 256, 512)
    precision: tuple = ("half", "float")
    methods: tuple = ("diffuse", "tp", "tpfl")
    camera: str | None = None
    width: int | None = None
    height: int | None = None
    ref_spp: int = 256
    grid: bool = False
    jobs: int = 0
    seed: int = 0
    converged_samples: int | None = None
    timed_frames: int = 5
    msaa: int = 4

    def validate(self) -> None:
        """PrtError on a sweep no bench can run."""
        for name in FACTORS + ("methods",):
            if not getattr(self, name):
                raise PrtError(f"--{name} needs at least one value")
        for name in ("samples", "bands", "resolution"):
            if any(int(v) != v or v < 1 for v in getattr(self, name)):
                raise PrtError(f"--{name} takes positive integers, got {list(getattr(self, name))}")
        if max(self.bands) > 8:
            raise PrtError(f"the renderer shades at most 8 bands, got --bands {max(self.bands)}")
        if min(self.resolution) < 16:
            raise PrtError(f"--resolution must be at least 16, got {min(self.resolution)}")
        bad = [p for p in self.precision if p not in ("half", "float")]
        if bad:
            raise PrtError(f"unknown precision {bad[0]!r}; choose half or float")
        bad = [m for m in self.methods if m not in REFERENCE_MODEL]
        if bad:
            raise PrtError(f"unknown method {bad[0]!r}; choose {', '.join(REFERENCE_MODEL)}")
        if self.ref_spp < 1 or self.timed_frames < 1:
            raise PrtError("--ref-spp and the timed frames must be at least 1")

    def centre(self) -> dict:
        """Each factor's centre value (module docs)."""
        out = {}
        for name in FACTORS:
            values = list(getattr(self, name))
            out[name] = CENTRE[name] if CENTRE[name] in values else values[len(values) // 2]
        return out

    def converged(self) -> int:
        return int(self.converged_samples or 16 * max(self.samples))


def _unique(values) -> list:
    return list(dict.fromkeys(values))


def plan(settings: BenchSettings) -> list[Setting]:
    """The settings to bake, in order (module docs: one factor at a time, or the grid)."""
    values = {name: _unique(getattr(settings, name)) for name in FACTORS}
    if settings.grid:
        return [Setting(*combo) for combo in itertools.product(*(values[n] for n in FACTORS))]
    centre = settings.centre()
    out = []
    for name in FACTORS:
        for v in values[name]:
            out.append(Setting(**{**centre, name: v}))
    return _unique(out)


def converged_pairs(settings: list[Setting]) -> set[tuple[int, int]]:
    """(bands, resolution) pairs baked at more than one sample count."""
    counts: dict[tuple[int, int], set[int]] = {}
    for s in settings:
        counts.setdefault((s.bands, s.resolution), set()).add(s.samples)
    return {pair for pair, samples in counts.items() if len(samples) > 1}


# ----------------------------------------------------------------- hashing

def stage_digest(stage_path: str | Path) -> str:
    """SHA-256 of the bytes of every file the stage uses (layers and assets)."""
    from pxr import Sdf, UsdUtils

    layers, assets, _ = UsdUtils.ComputeAllDependencies(Sdf.AssetPath(str(Path(stage_path).absolute())))
    files = sorted({lay.realPath for lay in layers if lay.realPath} | {a for a in assets if a})
    h = hashlib.sha256()
    for f in files:
        p = Path(f)
        h.update(p.name.encode() + b"\0")
        h.update(p.read_bytes() if p.is_file() else b"<missing>")
    return h.hexdigest()


def _short(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:12]


# ----------------------------------------------------------------- error figures

def frame_errors(test: np.ndarray, reference: np.ndarray, alpha_ref: np.ndarray,
                 stderr: np.ndarray | None = None) -> dict:
    """Error figures of a PRT frame against a reference (module docs).

    Parameters
    ----------
    test : (H, W, 4) float
        PRT frame, linear RGB and coverage alpha.
    reference : (H, W, 3) float
        Reference radiance.
    alpha_ref : (H, W) float
        Reference coverage.
    stderr : (H, W, 3) float, optional
        Reference standard error per pixel (0 when omitted).

    Returns
    -------
    dict
        ``rmse, rmse_debiased, rel_rmse, psnr, flip, ref_noise, pixels``.
    """
    from . import metrics

    test = np.asarray(test, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)[..., :3]
    mask = (np.asarray(alpha_ref) == 1.0) & (test[..., 3] == 1.0)
    if not mask.any():
        raise PrtError("no pixel is covered by geometry in both the PRT frame and the reference: "
                       "check --camera")
    d = test[..., :3][mask] - ref[mask]
    mse = float(np.mean(d * d))
    noise2 = float(np.mean(np.asarray(stderr, np.float64)[mask] ** 2)) if stderr is not None else 0.0
    ref_ms = float(np.mean(ref[mask] ** 2))
    inside = np.where(mask[..., None], test[..., :3], ref)
    _, fmap = metrics.flip(inside.astype(np.float32), ref.astype(np.float32), hdr=True)
    return {
        "rmse": math.sqrt(mse),
        "rmse_debiased": math.sqrt(max(mse - noise2, 0.0)),
        "rel_rmse": math.sqrt(mse / ref_ms) if ref_ms > 0 else math.inf,
        "psnr": math.inf if mse == 0 else -10.0 * math.log10(mse),
        "flip": float(np.mean(fmap[mask])),
        "ref_noise": math.sqrt(noise2),
        "pixels": int(mask.sum()),
    }


def masked_rmse(a: np.ndarray, b: np.ndarray, alpha_ref: np.ndarray) -> float:
    """RMSE of two PRT frames over the pixels both cover fully and the reference covers."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    mask = (np.asarray(alpha_ref) == 1.0) & (a[..., 3] == 1.0) & (b[..., 3] == 1.0)
    d = a[..., :3][mask] - b[..., :3][mask]
    return math.sqrt(float(np.mean(d * d))) if d.size else math.nan


def pareto_front(cost, error) -> np.ndarray:
    """Points no other point beats on both axes.

    Parameters
    ----------
    cost, error : (n,) array_like
        Lower is better on both (NaN points are never on the front).

    Returns
    -------
    (n,) bool
        True where no point has ``cost ≤`` and ``error ≤`` with one of them
        strict.
    """
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(len(c), dtype=bool)
    for i in np.flatnonzero(ok):
        others = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not others.any()
    return front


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
    warnings : list of str
    """

    rows: list = field(default_factory=list)
    new_rows: int = 0
    csv_path: Path | None = None
    md_path: Path | None = None
    plot_path: Path | None = None
    warnings: list = field(default_factory=list)

    def describe(self) -> str:
        wrote = [str(p) for p in (self.csv_path, self.md_path, self.plot_path) if p is not None]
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
        self.view = _short(self.digest, s.camera, self.width, s.height, s.ref_spp, s.seed)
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
            from .render.context import GLContext

            self._gl = GLContext()
        return self._gl

    def close(self) -> None:
        if self._gl is not None:
            self._gl.release()
            self._gl = None

    # -- reference frames
    def reference(self, model: str) -> dict:
        """``color, alpha, stderr`` of the cached reference of ``model`` (rendered when missing)."""
        if model in self._refs:
            return self._refs[model]
        from .reference import ReferenceSettings, render

        s = self.settings
        path = self.dir / "reference" / f"{model}-{self.view}.npz"
        if path.is_file():
            with np.load(path) as z:
                ref = {k: z[k] for k in ("color", "alpha", "stderr")}
        else:
            rs = ReferenceSettings(width=self.width, height=s.height, camera=s.camera, spp=s.ref_spp, seed=s.seed,
                                   jobs=s.jobs, background="black", model=model)
            img = render(self.stage, rs, report=self.scoped(f"[reference {model}]"))
            ref = {"color": img.color, "alpha": img.alpha, "stderr": img.stderr}
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez_compressed(tmp, **ref, seconds=img.seconds, spp=img.spp)
            tmp.replace(path)
        self._refs[model] = ref
        return ref

    # -- bakes
    def bake(self, setting: Setting, label: str) -> tuple[Path, dict]:
        """The baked layer of ``setting`` and its figures (reused when the stage is unchanged)."""
        from . import bake

        s = self.settings
        bs = bake.BakeSettings(resolution=setting.resolution, samples=setting.samples, bands=setting.bands,
                               precision=setting.precision, seed=s.seed, jobs=s.jobs, max_bands=setting.bands,
                               tolerance=0.0, analytic=False)    # the sweep measures fixed settings
        folder = self.dir / "bakes" / setting.key
        layer_path = folder / "baked.usda"
        info_path = folder / "bake.json"
        if info_path.is_file() and layer_path.is_file():
            info = json.loads(info_path.read_text())
            if info.get("stage_digest") == self.digest and info.get("settings") == bs.hashed():
                return layer_path, info
        if folder.exists():
            shutil.rmtree(folder)
        result = bake.bake_stage(self.stage, str(layer_path), bs, report=self.scoped(label))
        info = {"stage_digest": self.digest, "settings": bs.hashed(), "bake_s": result.seconds, "rays": result.rays,
                "texels": result.texels, "rays_per_s": result.rays / result.seconds if result.seconds else 0.0,
                "texture_bytes": _texture_bytes(layer_path), "version": __version__}
        info_path.write_text(json.dumps(info, indent=2, sort_keys=True))
        return layer_path, info

    # -- frames
    def render(self, layer_path: Path, method: str, timed: bool) -> tuple[np.ndarray, float]:
        """(H, W, 4) colour frame of ``method`` and its frames per second (NaN unless ``timed``)."""
        from .render import RenderSettings, Renderer

        s = self.settings
        rs = RenderSettings(width=self.width, height=s.height, camera=s.camera, method=method, msaa=s.msaa,
                            background="black")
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
        from .render.images import write_image

        self.frames_dir.mkdir(parents=True, exist_ok=True)
        write_image(self.frames_dir / f"{name}.exr", frame.astype(np.float32))

    def converged(self, setting: Setting, method: str) -> np.ndarray:
        """The method's frame from the converged bake of ``setting``'s bands and resolution."""
        from .render.images import read_image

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
    import OpenImageIO as oiio
    from pxr import Usd

    from . import schema

    stage = Usd.Stage.Open(str(layer_path))
    total = 0
    for prim in stage.Traverse():
        rec = schema.read_transfer(prim)
        for file in (rec.file, rec.interreflection_file) if rec is not None else ():
            if not file:
                continue
            inp = oiio.ImageInput.open(file)
            if inp is None:
                raise PrtError(f"cannot read the header of {file}: {oiio.geterror()}")
            spec = inp.spec()
            inp.close()
            total += spec.width * spec.height * spec.nchannels * (2 if spec.format == oiio.HALF else 4)
    return total


def read_rows(csv_path: str | Path) -> list[dict]:
    """Rows of a results.csv with numbers parsed (blank cells are NaN or None)."""
    path = Path(csv_path)
    if not path.is_file():
        return []
    rows = []
    with path.open(newline="") as f:
        for raw in csv.DictReader(f):
            row = {}
            for k in COLUMNS:
                v = raw.get(k, "")
                if k in _INT:
                    row[k] = int(v) if v not in ("", None) else None
                elif k in _FLOAT:
                    row[k] = float(v) if v not in ("", None) else math.nan
                else:
                    row[k] = v or ""
            rows.append(row)
    return rows


def _format_cell(key: str, value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if not math.isfinite(value):
            return "" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return repr(round(value, 9)) if key in _FLOAT else str(value)
    return str(value)


def _append_row(csv_path: Path, row: dict) -> None:
    new = not csv_path.is_file()
    with csv_path.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(COLUMNS)
        w.writerow([_format_cell(k, row.get(k)) for k in COLUMNS])
        f.flush()


def _available_methods(methods, warn) -> list[str]:
    from .render.delegate import IMPLEMENTED_METHODS

    out = []
    for m in _unique(methods):
        if m in IMPLEMENTED_METHODS:
            out.append(m)
        else:
            warn(f"--method {m} is not implemented by this renderer; skipped")
    return out


def run_bench(stage_path: str, out_dir: str, settings: BenchSettings, report: Reporter | None = None) -> BenchResult:
    """Run the sweep (module docs) and write ``results.csv``, ``results.md`` and ``pareto.png``.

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
    if not Path(stage_path).is_file():
        raise PrtError(f"stage {stage_path} does not exist")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise PrtError(f"-o {out_dir} is a file; bench writes a folder")
    out.mkdir(parents=True, exist_ok=True)
    bench = _Bench(stage_path, out_dir, settings, report)
    methods = _available_methods(settings.methods, bench.warn)
    if not methods:
        raise PrtError("none of the requested methods is implemented by this renderer")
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
                ref = bench.reference(REFERENCE_MODEL[method])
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
                _append_row(csv_path, row)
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
    return result


# ----------------------------------------------------------------- reports

def sample_slopes(rows: list[dict], column: str = "rmse_converged") -> dict:
    """Least-squares slope of log(``column``) against log(samples), per method.

    Only rows of the samples sweep (the most common bands, resolution and
    precision among rows that vary samples) with a finite, positive figure.
    """
    out = {}
    for method in _unique(r["method"] for r in rows):
        groups: dict[tuple, list] = {}
        for r in rows:
            if r["method"] == method and math.isfinite(r[column]) and r[column] > 0:
                groups.setdefault((r["bands"], r["resolution"], r["precision"]), []).append(r)
        groups = {k: v for k, v in groups.items() if len({r["samples"] for r in v}) > 1}
        if not groups:
            continue
        best = max(groups.values(), key=len)
        x = np.log([r["samples"] for r in best])
        y = np.log([r[column] for r in best])
        out[method] = float(np.polyfit(x, y, 1)[0])
    return out


def precision_differences(rows: list[dict], frames_dir: Path | None) -> list[dict]:
    """For each half row with a float twin: RMSE between the two frames and both errors."""
    from .render.images import read_image

    out = []
    by_key = {(r["samples"], r["bands"], r["resolution"], r["precision"], r["method"]): r for r in rows}
    for r in rows:
        if r["precision"] != "half":
            continue
        twin = by_key.get((r["samples"], r["bands"], r["resolution"], "float", r["method"]))
        if twin is None:
            continue
        diff = math.nan
        if frames_dir is not None:
            a, b = (Path(frames_dir) / f"{x['key']}.{x['method']}.exr" for x in (r, twin))
            if a.is_file() and b.is_file():
                fa, fb = read_image(a), read_image(b)
                both = (fa[..., 3] == 1.0) & (fb[..., 3] == 1.0)
                d = fa[..., :3][both].astype(np.float64) - fb[..., :3][both]
                diff = math.sqrt(float(np.mean(d * d))) if d.size else math.nan
        out.append({"half": r, "float": twin, "frame_rmse": diff})
    return out


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        if math.isinf(value):
            return "∞"
        return f"{value:.{digits}g}"
    return str(value)


def markdown_table(rows: list[dict]) -> str:
    """The results as a Markdown table, Pareto fronts (per method) marked."""
    fronts = {}
    for method in _unique(r["method"] for r in rows):
        idx = [i for i, r in enumerate(rows) if r["method"] == method]
        for axis in ("bake_s", "texture_bytes"):
            f = pareto_front([rows[i][axis] for i in idx], [rows[i]["rmse"] for i in idx])
            for i, on in zip(idx, f):
                fronts.setdefault(i, []).append(on)
    head = ("| samples | bands | res | precision | method | bake s | Mrays/s | texture MB | FPS | RMSE | "
            "RMSE − noise | rel. RMSE | PSNR dB | FLIP | RMSE vs converged | Pareto |")
    lines = [head, "|" + "---:|" * 4 + ":---|" + "---:|" * 10 + ":---:|"]
    for i, r in enumerate(rows):
        marks = fronts.get(i, [False, False])
        pareto = " ".join(m for m, on in zip(("t", "b"), marks) if on)
        lines.append("| " + " | ".join([
            str(r["samples"]), str(r["bands"]), str(r["resolution"]), r["precision"], r["method"],
            _fmt(r["bake_s"], 3), _fmt(r["rays_per_s"] / 1e6, 3), _fmt(r["texture_bytes"] / 2 ** 20, 3),
            _fmt(r["render_fps"], 3), _fmt(r["rmse"], 5), _fmt(r["rmse_debiased"]), _fmt(r["rel_rmse"], 3),
            _fmt(r["psnr"], 3), _fmt(r["flip"], 3), _fmt(r["rmse_converged"]), pareto]) + " |")
    return "\n".join(lines)


def markdown_trends(rows: list[dict], frames_dir: Path | None = None) -> str:
    """Sampling slopes, half against float, and the reference noise, as Markdown bullets."""
    lines = []
    noise = {}
    for r in rows:
        noise.setdefault(REFERENCE_MODEL.get(r["method"], r["method"]), r["ref_noise"])
    if noise:
        lines.append("- Reference noise (RMS of the per-pixel standard error): "
                     + ", ".join(f"{m} {_fmt(v, 3)}" for m, v in noise.items()) + ".")
    for column, what in (("rmse_converged", "sampling error (against the converged bake)"),
                         ("rmse_debiased", "error against the reference, noise removed")):
        slopes = sample_slopes(rows, column)
        if slopes:
            lines.append(f"- Slope of log {what} over log samples: "
                         + ", ".join(f"{m} {s:+.2f}" for m, s in slopes.items())
                         + " (−0.5 is 1/√N).")
    for p in precision_differences(rows, frames_dir):
        h, f = p["half"], p["float"]
        lines.append(f"- half vs float at {h['key'].rsplit('-', 1)[0]} {h['method']}: frames differ by RMSE "
                     f"{_fmt(p['frame_rmse'], 3)}; error against the reference {_fmt(h['rmse'])} (half) vs "
                     f"{_fmt(f['rmse'])} (float); texture bytes {h['texture_bytes']} vs {f['texture_bytes']}.")
    return "\n".join(lines)


def write_markdown(path: str | Path, rows: list[dict], meta: dict) -> Path:
    """``results.md``: what was measured, the table, the trends."""
    path = Path(path)
    c = meta.get("centre", {})
    size = f"{rows[0]['width']}×{rows[0]['height']}" if rows else "–"
    text = [f"# prtusd bench: {meta.get('stage', '')}", "",
            f"View `{meta.get('view', '')}`: {meta.get('camera', '')}, {size} px; reference "
            f"{meta.get('ref_spp', '')} spp; "
            + ("full grid" if meta.get("grid") else
               f"one factor at a time around samples {c.get('samples')}, bands {c.get('bands')}, "
               f"resolution {c.get('resolution')}, {c.get('precision')}")
            + f"; converged bakes {meta.get('converged_samples', '')} samples; prtusd {__version__}.", "",
            "Errors over pixels covered fully in both frames, linear radiance. Pareto: on the front of "
            "RMSE against bake time (t) / texture bytes (b), per method.", "",
            markdown_table(rows), "", markdown_trends(rows, meta.get("frames_dir")), ""]
    path.write_text("\n".join(text))
    return path


def _short_labels(rows: list[dict]) -> list[str]:
    """Each row's setting as the factors that differ from the most common value ("centre" if none)."""
    names = {"samples": "s", "bands": "b", "resolution": "r", "precision": ""}
    common = {}
    for f in FACTORS:
        values = [r[f] for r in rows]
        common[f] = max(set(values), key=values.count) if values else None
    out = []
    for r in rows:
        parts = [f"{names[f]}{r[f]}" for f in FACTORS if r[f] != common[f]]
        out.append(" ".join(parts) or "centre")
    return out


def write_plot(path: str | Path, rows: list[dict]) -> bool:
    """``pareto.png``: RMSE against bake time and texture bytes, a curve per method, fronts marked.

    Each method's points are drawn hollow, its Pareto front filled and joined by a step line;
    the front's points are labelled with what differs from the most common setting. Returns
    False (and writes nothing) when matplotlib is not installed.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    noise = [r["ref_noise"] for r in rows if math.isfinite(r["ref_noise"])]
    labels = _short_labels(rows)
    markers = "os^Dv"
    for ax, axis, label in ((axes[0], "bake_s", "bake time (s)"), (axes[1], "texture_bytes", "texture bytes")):
        for n, method in enumerate(_unique(r["method"] for r in rows)):
            idx = [i for i, r in enumerate(rows) if r["method"] == method and math.isfinite(r["rmse"])]
            if not idx:
                continue
            x = np.array([float(rows[i][axis]) for i in idx])
            y = np.array([rows[i]["rmse"] for i in idx])
            colour, marker = f"C{n}", markers[n % len(markers)]
            front = pareto_front(x, y)
            ax.scatter(x[~front], y[~front], marker=marker, facecolors="none", edgecolors=colour, s=30)
            order = np.argsort(x[front])
            ax.step(x[front][order], y[front][order], where="post", color=colour, lw=1.2, marker=marker, ms=6,
                    label=f"{method}: Pareto front (filled)")
            for i, on in zip(idx, front):
                if on:
                    ax.annotate(labels[i], (float(rows[i][axis]), rows[i]["rmse"]), fontsize=7, color=colour,
                                xytext=(4, -10 if n % 2 else 4), textcoords="offset points")
        if noise:
            ax.axhline(max(noise), color="grey", ls="--", lw=0.8, label="reference noise")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("RMSE against the reference")
        ax.grid(True, which="both", alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=8)
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return True
