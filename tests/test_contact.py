"""``prtusd diff A B --contact-sheet SHEET.png``: the frames and their error map side by side, labelled."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from prtusd.store.images import read_image, write_image
from prtusd.tools.contact import figures
from prtusd.tools.metrics import compare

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
