"""``prtusd bench`` and what its numbers must show, on tiny configurations.

The sweeps run the real pipeline — bake (resolution 32), render (≤ 96 px),
reference (64 spp) — on generated sphere-over-floor stages under a
**constant** dome: its SH is exact in one coefficient, so the diffuse
image has no band-limit error and what falls with samples is the
transfer's Monte Carlo error alone; and the glossy image's band-limit
error is the lobe's alone (Σ C L T ρ = L₀/√(4π) Σ T_j ρ_j). Everything is
seeded, so every figure below is deterministic; the margins quoted are the
measured ones.

Tolerances
----------
- HALF_ULP = 2⁻¹¹: the unit roundoff of IEEE half. Storing T in half moves
  each coefficient by at most that relative amount; under a constant dome
  the diffuse frame is albedo/π·L₀·T₀ (bilinear, a convex combination), so
  the half frame is within HALF_ULP of the float frame, relatively, pixel by
  pixel.
- Sampling slope: the transfer's Monte Carlo error falls between N^−1/2
  (independent rays) and N^−3/4 (a stratified 2-D pattern over an integrand
  with edges, the shadow's silhouette); the converged target (16 × 256
  rays) adds (1/16)^0.75 ≈ 12 % of the 256-sample error in quadrature
  (< 1 % of it). Measured −0.77; asserted within [−1.0, −0.4].
"""

from __future__ import annotations

import csv
import math
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.core.progress import RecordingReporter
from prtusd.render.methods import GLOSSY_METHODS
from prtusd.testing import stages as stagegen
from prtusd.tools import bench, bench_report
from prtusd.tools.bench import BenchSettings, Setting
from prtusd.tools.bench_plan import reference_key

HALF_ULP = 2.0 ** -11
TINY = dict(resolution=(32,), width=96, ref_spp=64, jobs=2)
GLOSSY = GLOSSY_METHODS[-1]                     # tpfl: the faster glossy method


def by(rows, **match):
    return [r for r in rows if all(r[k] == v for k, v in match.items())]


# ------------------------------------------------------------------ the plan, the front, the figures

def test_one_factor_at_a_time_around_the_centre():
    s = BenchSettings()
    keys = [p.key for p in bench.plan(s)]
    assert keys == ["s16-b5-r256-half", "s64-b5-r256-half", "s256-b5-r256-half", "s64-b2-r256-half",
                    "s64-b3-r256-half", "s64-b5-r128-half", "s64-b5-r512-half", "s64-b5-r256-float"]
    # A list without the default centre: its middle entry is the centre.
    s = BenchSettings(samples=(8, 32), bands=(3,), resolution=(64, 96, 128), precision=("float",))
    assert s.centre() == {"samples": 32, "bands": 3, "resolution": 96, "precision": "float"}
    assert [p.key for p in bench.plan(s)] == ["s8-b3-r96-float", "s32-b3-r96-float", "s32-b3-r64-float",
                                              "s32-b3-r128-float"]
    grid = bench.plan(BenchSettings(grid=True))
    assert len(grid) == 3 * 3 * 3 * 2 == len(set(grid))
    # The sampling error is measured where samples vary: the centre's pair only, every pair in the grid.
    assert bench.converged_pairs(bench.plan(BenchSettings())) == {(5, 256)}
    assert len(bench.converged_pairs(grid)) == 9
    assert BenchSettings().converged() == 16 * 256


@pytest.mark.parametrize("bad", [dict(samples=()), dict(bands=(9,)), dict(precision=("double",)),
                                 dict(methods=("raytrace",)), dict(resolution=(8,))])
def test_bad_sweeps_are_prt_errors(bad):
    with pytest.raises(PrtError):
        BenchSettings(**bad).validate()


def test_pareto_front():
    cost = [1, 2, 3, 4, 2, np.nan]
    err = [5, 3, 3, 1, 4, 0]
    # (3, 3) is beaten by (2, 3); (2, 4) by (2, 3); NaN is never on the front.
    assert bench_report.pareto_front(cost, err).tolist() == [True, True, False, True, False, False]
    assert bench_report.pareto_front([1, 1], [2, 2]).tolist() == [True, True]       # ties: neither beats the other


def test_frame_errors_use_fully_covered_pixels_and_remove_the_reference_noise():
    rng = np.random.default_rng(1)
    ref = rng.uniform(0.2, 1.0, (8, 10, 3))
    alpha = np.ones((8, 10))
    alpha[0] = 0.5                                   # a silhouette row: left out
    test = np.concatenate([ref + 0.01, np.ones((8, 10, 1))], axis=2)
    test[0, :, :3] += 100.0                          # huge error where the reference is not fully covered
    test[1, 0, 3] = 0.75                             # and where the PRT frame is not
    test[1, 0, :3] += 100.0
    stderr = np.full((8, 10, 3), 0.006)
    e = bench_report.frame_errors(test, ref, alpha, stderr)
    assert e["pixels"] == 8 * 10 - 10 - 1
    assert e["rmse"] == pytest.approx(0.01, rel=1e-9)
    assert e["rmse_debiased"] == pytest.approx(math.sqrt(0.01 ** 2 - 0.006 ** 2), rel=1e-9)
    assert e["ref_noise"] == pytest.approx(0.006)
    assert e["psnr"] == pytest.approx(40.0, rel=1e-9)
    assert 0 < e["flip"] < 0.1
    same = bench_report.frame_errors(np.concatenate([ref, np.ones((8, 10, 1))], 2), ref, alpha)
    assert same["rmse"] == 0 and same["psnr"] == math.inf and same["flip"] == 0
    with pytest.raises(PrtError):
        bench_report.frame_errors(test, ref, np.zeros((8, 10)))


# ------------------------------------------------------------------ the sampling sweep

@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """16/64/256 samples (half) and 64 float around bands 5, resolution 32."""
    folder = tmp_path_factory.mktemp("bench")
    stage = stagegen.sphere_over_plane(folder / "sop.usda", segments=24, rings=12)
    methods = ("diffuse", GLOSSY)
    s = BenchSettings(samples=(16, 64, 256), bands=(5,), precision=("half", "float"), methods=methods, **TINY)
    result = bench.run_bench(str(stage), str(folder / "out"), s)
    return folder / "out", result


def test_bench_writes_the_csv_the_table_and_the_plot(sweep):
    out, result = sweep
    keys = ["s16-b5-r32-half", "s64-b5-r32-half", "s256-b5-r32-half", "s64-b5-r32-float"]
    methods = ["diffuse", GLOSSY]
    assert [(r["key"], r["method"]) for r in result.rows] == [(k, m) for k in keys for m in methods]
    with (out / "results.csv").open(newline="") as f:
        header = next(csv.reader(f))
    required = ("samples, bands, resolution, precision, method, bake_s, rays_per_s, texture_bytes, render_fps, "
                "rmse, psnr, flip").split(", ")
    assert set(required) <= set(header)
    for r in result.rows:
        for col in ("bake_s", "rays_per_s", "render_fps", "rmse", "psnr", "flip", "ref_noise"):
            assert math.isfinite(r[col]) and r[col] > 0, (r["key"], col)
        # Two meshes of 32² texels and 25 channels, 2 or 4 bytes each.
        assert r["texture_bytes"] == 2 * 32 * 32 * 25 * (2 if r["precision"] == "half" else 4)
        assert r["rays"] == r["texels"] * r["samples"]
    md = (out / "results.md").read_text()
    assert md.count("\n| ") == 1 + len(result.rows) and "half vs float" in md
    if result.plot_path is not None:
        assert result.plot_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (out / "reference").iterdir()) == sorted(
        f"{m}-{result.rows[0]['view']}.npz" for m in {reference_key(x) for x in methods})


@pytest.mark.parametrize("method", ["diffuse", GLOSSY])
def test_error_falls_strictly_with_samples(sweep, method):
    """16 → 64 → 256 samples: the sampling error (against a 4096-sample bake) falls about as N^−0.77;
    the error against the reference falls too, strictly, toward the floor the reference's own noise sets.

    Measured (diffuse): against the converged bake 0.0193, 0.0062, 0.0023; against the reference 0.0374,
    0.0335, 0.0327 with the reference's noise 0.032 (so 0.0198, 0.0109, 0.0083 with it removed).
    """
    _, result = sweep
    rows = sorted(by(result.rows, method=method, precision="half"), key=lambda r: r["samples"])
    assert [r["samples"] for r in rows] == [16, 64, 256]
    conv = [r["rmse_converged"] for r in rows]
    ref = [r["rmse"] for r in rows]
    assert conv[0] > conv[1] > conv[2] > 0
    assert ref[0] > ref[1] > ref[2]
    assert rows[0]["rmse_debiased"] > rows[1]["rmse_debiased"] > rows[2]["rmse_debiased"]
    slope = bench_report.sample_slopes(result.rows)[method]
    assert -1.0 <= slope <= -0.4, slope
    # The sampling error is what the reference sees fall (both errors share the rest).
    assert ref[0] ** 2 - ref[2] ** 2 == pytest.approx(conv[0] ** 2 - conv[2] ** 2, rel=0.25)


def test_half_precision_costs_no_visible_error(sweep):
    """Half storage at the centre: the frames are within HALF_ULP relative (module docs), the error
    against the reference moves by under 0.1 % of itself (measured: frames differ by RMSE 9e-5 on a mean
    of 0.75, i.e. 1.2e-4 relative; errors 0.03347 and 0.03346)."""
    out, result = sweep
    from prtusd.store.images import read_image

    frames = out / "frames" / result.rows[0]["view"]
    half, full = (read_image(frames / f"s64-b5-r32-{p}.diffuse.exr") for p in ("half", "float"))
    both = (half[..., 3] == 1) & (full[..., 3] == 1)
    rel = np.abs(half[..., :3][both] - full[..., :3][both]) / np.abs(full[..., :3][both])
    assert rel.max() <= HALF_ULP * (1 + 1e-3)
    diffs = bench_report.precision_differences(result.rows, frames)
    assert diffs
    for d in diffs:
        assert 0 < d["frame_rmse"] < 0.01 * d["float"]["rmse"]
        assert abs(d["half"]["rmse"] - d["float"]["rmse"]) < 1e-3 * d["float"]["rmse"]
        assert d["half"]["texture_bytes"] * 2 == d["float"]["texture_bytes"]


# ------------------------------------------------------------------ the band sweep

def test_error_falls_with_bands_for_glossy_and_flattens_for_rough(tmp_path):
    """Metallic sphere and floor under a constant dome, bands 2/3/5, 256 samples.

    The band-limit error is the lobe's: a sharp lobe (roughness 0.25, cos^510) keeps losing energy
    to the truncation, a rough one (0.8, cos^2.9) is captured by 3 bands. Measured (noise removed):
    glossy 0.048, 0.025, 0.016 (−36 % from 3 to 5 bands); rough 0.026, 0.0098, 0.0093 (−5 %).
    """
    errors = {}
    for name, roughness in (("glossy", 0.25), ("rough", 0.8)):
        stage = stagegen.sphere_over_plane(tmp_path / f"{name}.usda", segments=24, rings=12,
                                           roughness=roughness, metallic=1.0)
        s = BenchSettings(samples=(256,), bands=(2, 3, 5), precision=("float",), methods=(GLOSSY + "-phong",),
                          **TINY)
        rows = bench.run_bench(str(stage), str(tmp_path / name), s).rows
        errors[name] = [by(rows, bands=b)[0]["rmse_debiased"] for b in (2, 3, 5)]
    g, r = errors["glossy"], errors["rough"]
    assert g[0] > g[1] > g[2]
    assert g[2] < 0.75 * g[1]                        # still falling at 5 bands
    assert r[1] < 0.5 * r[0]                         # rough: captured by 3 bands ...
    assert abs(r[2] - r[1]) < 0.1 * r[1]             # ... and flat after
    assert r[2] < g[2]


# ------------------------------------------------------------------ resuming, the command

class InterruptAt(RecordingReporter):
    """Raises KeyboardInterrupt when a task whose name contains ``marker`` begins."""

    def __init__(self, marker: str) -> None:
        super().__init__()
        self.marker = marker

    def begin(self, task, total, unit=""):
        super().begin(task, total, unit)
        if self.marker in task:
            raise KeyboardInterrupt


def test_interrupted_bench_keeps_finished_rows_and_resumes(tmp_path):
    stage = stagegen.sphere_over_plane(tmp_path / "sop.usda", segments=12, rings=6)
    s = BenchSettings(samples=(16, 64), bands=(3,), precision=("half",), methods=("diffuse",),
                      resolution=(32,), width=48, ref_spp=8, jobs=2, converged_samples=128)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        bench.run_bench(str(stage), str(out), s, report=InterruptAt("[2/2"))
    first = bench.read_rows(out / "results.csv")
    assert [r["key"] for r in first] == ["s16-b3-r32-half"]
    assert "| 16 | 3 | 32 | half | diffuse |" in (out / "results.md").read_text()   # written on the way out
    again = RecordingReporter()
    result = bench.run_bench(str(stage), str(out), s, report=again)
    assert result.new_rows == 1 and [r["key"] for r in result.rows] == ["s16-b3-r32-half", "s64-b3-r32-half"]
    started = [t for t, _ in again.tasks]
    assert not any("reference" in t for t in started)                     # the cached reference is reused
    assert not any(t.startswith("[1/2") or "converged" in t for t in started)
    assert result.rows[0] == first[0]                                      # the kept row is untouched
    assert bench.run_bench(str(stage), str(out), s).new_rows == 0


def test_cli_bench_without_matplotlib(tmp_path, monkeypatch):
    """CSV and table are written without matplotlib (a warning says the plot is skipped); bad lists,
    unknown methods among them, are usage errors."""
    stage = stagegen.sphere_over_plane(tmp_path / "sop.usda", segments=12, rings=6)
    monkeypatch.setitem(sys.modules, "matplotlib", None)                    # import fails
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["bench", str(stage), "-o", str(out), "--samples", "16", "--bands", "2",
                                    "--resolution", "32", "--precision", "half", "--methods", "diffuse",
                                    "--width", "48", "--ref-spp", "4", "--jobs", "2"])
    assert res.exit_code == 0, res.output
    assert "pareto.png skipped" in res.output
    assert (out / "results.csv").is_file() and (out / "results.md").is_file()
    assert not (out / "pareto.png").exists()
    assert [r["method"] for r in bench.read_rows(out / "results.csv")] == ["diffuse"]
    for flag, value in (("--samples", "16,x"), ("--methods", "raytrace"), ("--bands", "")):
        res = CliRunner().invoke(main, ["bench", str(stage), "-o", str(out), flag, value])
        assert res.exit_code == 2, (flag, res.output)


def test_settings_key():
    assert Setting(64, 5, 256, "half").key == "s64-b5-r256-half"
