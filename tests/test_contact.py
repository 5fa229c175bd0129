"""Contact sheets: ``prtusd diff A B --contact-sheet`` and ``prtusd bench --contact-sheet``, the frames and
their error map side by side, labelled with the figures."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from prtusd.core.errors import PrtError
from prtusd.store.images import read_image, write_image
from prtusd.testing import stages as stagegen
from prtusd.tools import bench, bench_report
from prtusd.tools.bench import BenchSettings
from prtusd.tools.contact import display, figures
from prtusd.tools.metrics import compare, magma

PRTUSD = [sys.executable, "-m", "prtusd"]


def test_contact_sheet_shows_both_frames_and_the_error(tmp_path):
    h, w = 40, 64
    a = np.zeros((h, w, 3), np.float32)
    a[:, : w // 2] = 0.5
    b = a.copy()
    b[10:20, 40:50] = 1.0                                          # one bright patch differs
    write_image(tmp_path / "a.exr", a)
    write_image(tmp_path / "b.exr", b)
    got = subprocess.run([*PRTUSD, "diff", tmp_path / "a.exr", tmp_path / "b.exr", "--contact-sheet",
                          tmp_path / "sheet.png", "--json"], capture_output=True, text=True)
    assert got.returncode == 1                                     # the images differ: the comparison fails
    doc = json.loads(got.stdout)
    assert doc["contactSheet"] == str(tmp_path / "sheet.png")
    sheet = read_image(tmp_path / "sheet.png")
    assert sheet.shape[1] > 3 * 320 and sheet.shape[0] > 0.5 * 320 * h / w   # three panels, each >= 320 wide
    text = figures(compare(str(tmp_path / "a.exr"), str(tmp_path / "b.exr")))
    assert "relative RMSE" in text and "FAIL" in text
    assert "PASS" in figures(compare(str(tmp_path / "a.exr"), str(tmp_path / "a.exr")))


def test_bench_contact_sheet_has_a_row_per_table_row(tmp_path):
    """``bench --contact-sheet``: one row per table row; each row is the saved frame, the reference it was
    measured against and the FLIP map whose mean over the covered pixels is the row's ``flip``, labelled
    with its figures."""
    stage = stagegen.sphere_over_plane(tmp_path / "sop.usda", segments=12, rings=6)
    s = BenchSettings(samples=(16, 64), bands=(3,), precision=("half",), methods=("diffuse",), resolution=(32,),
                      width=48, ref_spp=8, jobs=2, converged_samples=128)
    result = bench.run_bench(str(stage), str(tmp_path / "out"), s, contact_sheet=str(tmp_path / "sheet.png"))
    assert result.sheet_path == tmp_path / "sheet.png" and str(result.sheet_path) in result.describe()
    one = read_image(tmp_path / "out" / "frames" / result.rows[0]["view"] / "s16-b3-r32-half.diffuse.exr")
    h, w = one.shape[:2]
    sheet = read_image(result.sheet_path)
    assert sheet.shape[1] > 3 * 320 and sheet.shape[0] > 2 * 320 * h / w      # 3 panels ≥ 320 wide, 2 rows
    rows = bench.bench_sheet_rows(bench._Bench(str(stage), str(tmp_path / "out"), s, None), result.rows)
    assert len(rows) == len(result.rows) == 2
    ref = np.load(next((tmp_path / "out" / "reference").glob("diffuse-*.npz")))
    for row, table in zip(rows, result.rows):
        frame = read_image(tmp_path / "out" / "frames" / table["view"] / f"{table['key']}.diffuse.exr")
        np.testing.assert_allclose(row.panels[0][1], display(frame), atol=1e-6)
        np.testing.assert_allclose(row.panels[1][1], display(ref["color"]), atol=1e-6)
        fmap = bench_report.flip_map(frame, ref["color"], ref["alpha"])
        np.testing.assert_allclose(row.panels[2][1], magma(fmap), atol=1e-6)
        covered = (ref["alpha"] == 1.0) & (frame[..., 3] == 1.0)
        assert float(np.mean(fmap[covered])) == pytest.approx(table["flip"], rel=1e-6)   # the CSV's FLIP
        assert f"{table['rel_rmse']:.3%}" in row.figures and table["key"] in row.panels[0][0]


def test_bench_contact_sheet_without_matplotlib_is_refused_first(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)                    # import fails
    stage = stagegen.sphere_over_plane(tmp_path / "sop.usda", segments=12, rings=6)
    with pytest.raises(PrtError, match="matplotlib"):
        bench.run_bench(str(stage), str(tmp_path / "out"), BenchSettings(), contact_sheet=str(tmp_path / "s.png"))
    assert not (tmp_path / "out").exists()                                  # refused before the sweep
