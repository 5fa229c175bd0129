"""The sweep of ``prtusd bench``: its settings, which bakes it runs, and its CSV.

:class:`BenchSettings` is what the command asks for; :func:`plan` turns it
into the list of :class:`Setting` bakes (one factor at a time around
:data:`CENTRE`, or the full grid); :func:`converged_pairs` says which of
them also get a converged bake. ``results.csv`` has the columns of
:data:`COLUMNS`, read back by :func:`read_rows` and appended by
:func:`append_row` (see :mod:`prtusd.tools.bench` for what each column
measures). A row's method is a render method (the GGX lobe for tp/tpfl) or
``<method>-phong`` (:data:`PHONG_SUFFIX`: the same method with the Phong
lobe, against the Phong reference); :func:`split_method` reads it.
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from prtusd.core.errors import PrtError
from prtusd.render.methods import METHOD_NAMES, Method, by_name

#: A bench method name ending in this renders the glossy method with ``lobe="phong"`` (``tpfl-phong``).
PHONG_SUFFIX = "-phong"
#: The default methods: every render method, and TPFL with the Phong lobe for comparison.
BENCH_METHODS = METHOD_NAMES + ("tpfl" + PHONG_SUFFIX,)


def split_method(name: str) -> tuple[Method, str]:
    """The render method and glossy lobe of a bench method name (module docs); PrtError when unknown."""
    phong = name.endswith(PHONG_SUFFIX)
    method = by_name(name[:-len(PHONG_SUFFIX)] if phong else name)
    if phong and not method.glossy:
        raise PrtError(f"{name!r}: only a glossy method has a lobe")
    return method, "phong" if phong else "ggx"


def reference_key(name: str) -> str:
    """The reference frame a bench method is compared with: ``diffuse``, ``full-ggx`` or ``full-phong``."""
    method, lobe = split_method(name)
    return method.reference_model if not method.glossy else f"{method.reference_model}-{lobe}"


#: The centre of the one-factor-at-a-time sweep.
CENTRE = {"samples": 64, "bands": 5, "resolution": 256, "precision": "half"}
#: Factors in sweep order.
FACTORS = ("samples", "bands", "resolution", "precision")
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
    methods: tuple = BENCH_METHODS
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
        for m in self.methods:
            split_method(m)                            # PrtError naming the choices
        if self.ref_spp < 1 or self.timed_frames < 1:
            raise PrtError("--ref-spp and the timed frames must be at least 1")

    def centre(self) -> dict:
        """Each factor's centre value (:mod:`prtusd.tools.bench`, "Sweep")."""
        out = {}
        for name in FACTORS:
            values = list(getattr(self, name))
            out[name] = CENTRE[name] if CENTRE[name] in values else values[len(values) // 2]
        return out

    def converged(self) -> int:
        return int(self.converged_samples or 16 * max(self.samples))


def unique(values) -> list:
    return list(dict.fromkeys(values))


def plan(settings: BenchSettings) -> list[Setting]:
    """The settings to bake, in order (module docs: one factor at a time, or the grid)."""
    values = {name: unique(getattr(settings, name)) for name in FACTORS}
    if settings.grid:
        return [Setting(*combo) for combo in itertools.product(*(values[n] for n in FACTORS))]
    centre = settings.centre()
    out = []
    for name in FACTORS:
        for v in values[name]:
            out.append(Setting(**{**centre, name: v}))
    return unique(out)


def converged_pairs(settings: list[Setting]) -> set[tuple[int, int]]:
    """(bands, resolution) pairs baked at more than one sample count."""
    counts: dict[tuple[int, int], set[int]] = {}
    for s in settings:
        counts.setdefault((s.bands, s.resolution), set()).add(s.samples)
    return {pair for pair, samples in counts.items() if len(samples) > 1}


# ----------------------------------------------------------------- hashing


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


def format_cell(key: str, value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if not math.isfinite(value):
            return "" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return repr(round(value, 9)) if key in _FLOAT else str(value)
    return str(value)


def append_row(csv_path: Path, row: dict) -> None:
    new = not csv_path.is_file()
    with csv_path.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(COLUMNS)
        w.writerow([format_cell(k, row.get(k)) for k in COLUMNS])
        f.flush()
