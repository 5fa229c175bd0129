"""prtusd.tools.metrics and ``prtusd diff``: figures against closed forms, the gate, the diff image."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.store.images import read_image, write_image
from prtusd.tools import metrics


def _pair():
    rng = np.random.default_rng(3)
    ref = rng.uniform(0.1, 0.9, size=(24, 32, 3))
    return ref + 0.01, ref


def test_rmse_psnr_relative_rmse_closed_forms():
    test, ref = _pair()
    assert metrics.rmse(test, ref) == pytest.approx(0.01, rel=1e-9)
    assert metrics.psnr(test, ref) == pytest.approx(40.0, rel=1e-9)          # 10·log10(1 / 1e-4)
    want = 0.01 / math.sqrt(np.mean(ref ** 2))
    assert metrics.relative_rmse(test, ref) == pytest.approx(want, rel=1e-9)
    assert metrics.psnr(ref, ref) == math.inf and metrics.rmse(ref, ref) == 0.0
    assert metrics.relative_rmse(np.zeros((2, 2, 3)), np.zeros((2, 2, 3))) == 0.0


def test_alpha_is_ignored_and_sizes_must_match():
    test, ref = _pair()
    a = np.concatenate([test, np.zeros((24, 32, 1))], axis=-1)
    assert metrics.rmse(a, ref) == pytest.approx(0.01, rel=1e-9)
    with pytest.raises(PrtError, match="differ in size"):
        metrics.rmse(ref, ref[:10])


def test_flip_is_zero_for_identical_images_and_grows_with_error():
    _, ref = _pair()
    zero, err_map = metrics.flip(ref, ref)
    assert zero == 0.0 and err_map.shape == ref.shape[:2]
    small, _ = metrics.flip(ref + 0.02, ref)
    large, _ = metrics.flip(ref + 0.2, ref)
    assert 0.0 < small < large <= 1.0


def test_compare_counts_failing_pixels_and_gates_by_percent():
    _, ref = _pair()
    test = ref.copy()
    test[:2] += 0.1                              # 2 of 24 rows: 8.33 % of the pixels
    c = metrics.compare(test, ref, fail=0.05, fail_percent=0.0, warn=0.01)
    assert c.n_fail == 2 * 32 and c.n_warn == 2 * 32
    assert c.max_error == pytest.approx(0.1, rel=1e-6)
    assert not c.passed()
    assert metrics.compare(test, ref, fail=0.05, fail_percent=10.0).passed()
    assert not metrics.compare(test, ref, fail=0.05, fail_percent=8.0).passed()
    assert metrics.compare(test, ref, fail=0.2).passed()


def test_diff_command_exit_codes_and_diff_image(tmp_path):
    test, ref = _pair()
    a, b, d = tmp_path / "a.exr", tmp_path / "b.exr", tmp_path / "diff.png"
    write_image(a, test.astype(np.float32), "color")
    write_image(b, ref.astype(np.float32), "color")
    runner = CliRunner()
    same = runner.invoke(main, ["diff", str(b), str(b)])
    assert same.exit_code == 0 and "PASS" in same.output
    worse = runner.invoke(main, ["diff", str(a), str(b), "--fail", "0.005", "-o", str(d)])
    assert worse.exit_code == 1 and "FAILURE" in worse.output
    assert read_image(d).shape == (24, 32, 3)
    loose = runner.invoke(main, ["diff", str(a), str(b), "--fail", "0.02", "--json"])
    assert loose.exit_code == 0
    import json

    doc = json.loads(loose.stdout)
    assert doc["rmsError"] == pytest.approx(0.01, rel=1e-4) and doc["passed"]
    missing = runner.invoke(main, ["diff", str(tmp_path / "nope.exr"), str(b)])
    assert missing.exit_code == 2 and "does not exist" in missing.output
