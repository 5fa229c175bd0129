"""Debug views of the bake (``render --aov ao|bands|stale``): known values.

- ``ao`` is 1 within 2% on an open plane baked with ``--no-analytic`` (the
  plane far below the others sees open sky), and well below 1 in the
  contact shadow under a box standing on the floor.
- ``bands`` is each mesh's recorded band count.
- ``stale`` is 0 fresh after the bake, 1 for a mesh whose reach changed,
  2 for a mesh never baked; the background is −1.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pxr import Sdf

from prtusd.render.debugviews import STATE_CODES
from prtusd.render.engine import Renderer, RenderSettings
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
