"""Golden images: regression frames of bundled and synthetic stages against tests/golden/.

Each case renders a small frame (160 px wide, 4x MSAA, linear EXR) and
compares it with its baseline through :func:`prtusd.tools.metrics.compare`.

Thresholds (usdrecord's test style): a pixel *fails* when a channel differs
by more than ``FAIL`` = 0.02 in linear radiance (2 % of the white dome's
radiance 1; a real shading change — a moved shadow, a wrong band — moves
whole regions by more), and the frame fails when more than ``FAIL_PERCENT``
= 0.5 % of its pixels fail (silhouette pixels may flip between GL drivers'
rasterization rules) or its relative RMSE exceeds ``MAX_RELATIVE_RMSE`` = 1 %.
On one machine frames are bit-identical (the renderer is deterministic).

On failure the actual, expected and FLIP diff images are left under
``tests/output/`` (``<case>.actual.exr``, ``<case>.expected.exr``,
``<case>.diff.png``). Regenerate the baselines with ``make baselines``:

    PRTUSD_UPDATE_BASELINES=1 .venv/bin/python -m pytest -q tests/test_render_golden.py
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.render.engine import RenderSettings, render_frames
from prtusd.store.images import read_image, write_image
from prtusd.testing import stages as stagegen
from prtusd.testing import synthetic
from prtusd.tools import metrics

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "golden"
OUTPUT = REPO / "tests" / "output"
UPDATE = os.environ.get("PRTUSD_UPDATE_BASELINES") == "1"

FAIL = 0.02
FAIL_PERCENT = 0.5
MAX_RELATIVE_RMSE = 0.01
WIDTH = 160


def _demo(tmp_path: Path) -> Path:
    return REPO / "stages" / "demo.usda"


def _sphere_shadow(tmp_path: Path) -> Path:
    stage = stagegen.sphere_over_plane(tmp_path / "sop.usda", radiance=1.0, environment=REPO / "stages" / "env" / "sky.exr")
    transfer = synthetic.sphere_occluded([0.0, 1.0, 0.0], 0.5, bands=5, order=60)
    return synthetic.write_overlay(stage, tmp_path / "sop_baked.usda", {"/World/Floor": transfer}, bands=5,
                                   resolution=32)


def _demo_baked(tmp_path: Path) -> Path:
    """stages/demo.usda baked small (32² texels, 16 rays): the bake is deterministic, so is the frame."""
    settings = bake.BakeSettings.fixed(resolution=32, samples=16, bands=5, precision="half", seed=0, jobs=0,
                                       time=None)
    pipeline.bake_stage(str(REPO / "stages" / "demo.usda"), str(tmp_path / "demo_baked.usda"), settings)
    return tmp_path / "demo_baked.usda"


CASES = {
    # The bundled stage unbaked: every mesh on the unshadowed fallback.
    "demo_fallback": (_demo, {}),
    # The bundled stage as `make demo` bakes it (smaller).
    "demo_baked": (_demo_baked, {}),
    # A synthetic shadow on the 2-triangle floor, per fragment and per vertex.
    "sphere_shadow_fragment": (_sphere_shadow, {"shading": "fragment"}),
    "sphere_shadow_vertex": (_sphere_shadow, {"shading": "vertex"}),
    # The baked stage through TPFL: the Phong lobe (its baseline is the frame from before the GGX lobe
    # existed, unchanged) and the default GGX lobe.
    "demo_baked_tpfl_phong": (_demo_baked, {"method": "tpfl", "lobe": "phong"}),
    "demo_baked_tpfl_ggx": (_demo_baked, {"method": "tpfl"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_golden(gl, tmp_path, case):
    make_stage, settings = CASES[case]
    frame = render_frames(make_stage(tmp_path), RenderSettings(width=WIDTH, **settings), gl=gl)[0]
    expected = GOLDEN / f"{case}.exr"
    if UPDATE:
        GOLDEN.mkdir(exist_ok=True)
        write_image(expected, frame)
        pytest.skip(f"baseline {expected.name} written")
    assert expected.exists(), f"no baseline {expected}: run make baselines"
    result = metrics.compare(frame, read_image(expected), fail=FAIL, fail_percent=FAIL_PERCENT, warn=FAIL / 2)
    ok = result.passed() and result.relative_rmse <= MAX_RELATIVE_RMSE
    if not ok:
        OUTPUT.mkdir(exist_ok=True)
        write_image(OUTPUT / f"{case}.actual.exr", frame)
        shutil.copyfile(expected, OUTPUT / f"{case}.expected.exr")
        metrics.write_diff_image(OUTPUT / f"{case}.diff.png", result)
    assert ok, f"{case} differs from its baseline (images in {OUTPUT}):\n{result.describe()}"
