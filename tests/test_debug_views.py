"""Debug views of the bake (``render --aov ao|bands|stale``): known values.

- ``ao`` is 1 within 2% on an open plane baked with ``--no-analytic`` (the
  plane far below the others sees open sky), and well below 1 in the
  contact shadow under a box standing on the floor.
- ``bands`` is each mesh's recorded band count.
- ``stale`` is 0 fresh after the bake, 1 for a mesh whose reach changed,
  2 for a mesh never baked; the background is −1.
- ``charts`` numbers the crate's faces apart; ``density`` on the floor is
  its texture's texels per world unit.
- ``error`` against the same render is 0, against another method not.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from pxr import Sdf, Usd

from prtusd.render.debugviews import STATE_CODES
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store.images import read_image
from prtusd.testing.meshes import box, plane
from prtusd.testing.stages import StageBuilder

PRTUSD = [sys.executable, "-m", "prtusd"]


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("debugviews")
    b = StageBuilder(root / "scene.usda")
    b.mesh("Floor", plane(2.0))
    b.mesh("Crate", box(0.4), translate=(0.0, 0.4, 0.0))
    b.mesh("Open", plane(1.0), translate=(8.0, 0.0, 0.0))          # level with the floor, far from the crate
    b.mesh("Loose", plane(1.0), translate=(-8.0, 0.0, 0.0))        # never baked
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 10.0, 16.0), target=(0.0, 0.0, 0.0))
    b.save()
    got = subprocess.run([*PRTUSD, "bake", root / "scene.usda", "-o", root / "baked.usda", "--resolution", "64",
                          "--samples", "256", "--bands", "3", "--no-analytic", "--prim", "/World/Floor",
                          "--prim", "/World/Crate", "--prim", "/World/Open"], capture_output=True, text=True)
    assert got.returncode == 0, got.stderr
    return root


def _view(path, gl, aov):
    with Renderer(str(path), RenderSettings(width=240, height=135, aov=aov), None, gl=gl) as r:
        frame = r.render(None)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
    return frame.aovs[aov][..., 0], frame.aovs["primId"][..., 0], ids


def test_ao_is_one_in_the_open_and_below_in_contact(baked, gl):
    ao, prim, ids = _view(baked / "baked.usda", gl, "ao")
    open_sky = ao[prim == ids["/World/Open"]]
    assert open_sky.size > 50
    np.testing.assert_allclose(open_sky, 1.0, atol=0.02)
    floor = ao[prim == ids["/World/Floor"]]
    assert floor.min() < 0.6 and np.median(floor) > 0.8             # the crate's contact shadow, open elsewhere
    np.testing.assert_allclose(ao[prim == ids["/World/Loose"]], 1.0, atol=1e-6)   # no texture: unshadowed
    assert (ao[prim < 0] == -1.0).all()


def test_bands_and_states(baked, gl):
    bands, prim, ids = _view(baked / "baked.usda", gl, "bands")
    assert set(np.unique(bands[prim == ids["/World/Floor"]])) == {3.0}
    assert set(np.unique(bands[prim == ids["/World/Loose"]])) == {0.0}
    stale, prim, ids = _view(baked / "baked.usda", gl, "stale")
    codes = {p: set(np.unique(stale[prim == i]).tolist()) for p, i in ids.items()}
    assert codes["/World/Floor"] == codes["/World/Crate"] == codes["/World/Open"] == {STATE_CODES["fresh"]}
    assert codes["/World/Loose"] == {STATE_CODES["unbaked"]}
    moved = Sdf.Layer.CreateNew(str(baked / "moved.usda"))          # the crate lifted: the floor sees it change
    moved.subLayerPaths.append("./baked.usda")
    spec = Sdf.CreatePrimInLayer(moved, "/World/Crate")
    Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = (0.0, 0.9, 0.0)
    moved.Save()
    stale, prim, ids = _view(baked / "moved.usda", gl, "stale")
    codes = {p: set(np.unique(stale[prim == i]).tolist()) for p, i in ids.items()}
    assert codes["/World/Floor"] == {STATE_CODES["stale"]} and codes["/World/Loose"] == {STATE_CODES["unbaked"]}


def test_charts_and_density(baked, gl):
    """Chart numbers: the crate's two visible faces are distinct charts; density: what the bake's resolution
    decision records for the floor, within 5%."""
    charts, prim, ids = _view(baked / "baked.usda", gl, "charts")
    crate = charts[prim == ids["/World/Crate"]]
    assert (crate >= 1).all() and len(np.unique(crate)) >= 2             # its top and front faces
    assert (charts[prim == ids["/World/Loose"]] == 0).all()         # no texture: no chart
    density, prim, ids = _view(baked / "baked.usda", gl, "density")
    stage = Usd.Stage.Open(str(baked / "baked.usda"))
    decided = json.loads(stage.GetPrimAtPath("/World/Floor").GetAttribute("prt:bake:decisions").Get())
    res = decided["resolution"]["value"]
    expected = res / 4.0                                           # a 4 × 4 floor at res × res texels
    floor = density[prim == ids["/World/Floor"]]
    assert abs(np.median(floor) / expected - 1.0) < 0.05, (np.median(floor), expected)


def test_error_against_a_reference_frame(baked, tmp_path):
    """The same render as reference: 0 everywhere; another method: a difference; mismatches refused."""
    stage = baked / "baked.usda"

    def run(*a):
        return subprocess.run([*PRTUSD, "render", stage, *map(str, a)], capture_output=True, text=True)
    assert run("-o", tmp_path / "ref.exr", "--width", 96).returncode == 0
    same = run("-o", tmp_path / "same.exr", "--width", 96, "--aov", "error", "--reference", tmp_path / "ref.exr")
    assert same.returncode == 0, same.stderr
    other = run("-o", tmp_path / "tp.exr", "--width", 96, "--method", "tp", "--aov", "error",
                "--reference", tmp_path / "ref.exr")
    assert other.returncode == 0, other.stderr
    assert read_image(tmp_path / "same.exr").max() == 0.0
    assert read_image(tmp_path / "tp.exr").max() > 0.01
    assert run("-o", tmp_path / "x.exr", "--width", 64, "--aov", "error", "--reference",
               tmp_path / "ref.exr").returncode == 2                          # another size
    assert run("-o", tmp_path / "x.exr", "--width", 96, "--aov", "error").returncode == 2   # no reference
