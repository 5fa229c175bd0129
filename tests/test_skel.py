"""UsdSkel: a skinned mesh is posed at the time code (skeleton space, the Skeleton's transform), or refused.

The bar of :mod:`prtusd.testing.skinned` bends its top 60° at time 1: read
there its points are the closed-form pose (its own xformOp ignored), a bake
at time 1 renders like a plain mesh authored at those points (within the
seed-to-seed noise), the renderer calls it stale at the rest frame, and a
skinned mesh outside any SkelRoot is refused in one line.
"""

from __future__ import annotations

import numpy as np
import pytest

from prtusd.bake import BakeSettings, bake_stage
from prtusd.core.errors import PrtError
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing.skinned import SKEL_OFFSET, plain_bar, posed_points, skinned_bar
from prtusd.tools.metrics import relative_rmse
from prtusd.usd.stage import read_scene

BAR = "/World/Char/Bar"


def _bar(stage, time):
    scene = read_scene(str(stage), time=time)
    return next(m for m in scene.meshes if m.path == BAR), scene


def test_skinned_mesh_is_posed_in_skeleton_space(tmp_path):
    stage = skinned_bar(tmp_path / "skin.usda")
    for time in (0.0, 1.0):
        bar, scene = _bar(stage, time)
        np.testing.assert_allclose(bar.points, posed_points(time), atol=1e-6)
        np.testing.assert_allclose(bar.local_to_world[:3, 3], SKEL_OFFSET)     # not the mesh's translate 5
        assert any("deforms over time" in w and "other frames read stale" in w for w in scene.warnings)
    bent, _ = _bar(stage, 1.0)
    rest, _ = _bar(stage, 0.0)
    assert np.abs(bent.points - rest.points).max() > 0.3                          # really posed, not at rest


def test_skinned_mesh_outside_a_skel_root_is_refused(tmp_path):
    with pytest.raises(PrtError, match="under no SkelRoot") as exc:
        read_scene(str(skinned_bar(tmp_path / "loose.usda", skel_root=False)))
    assert "\n" not in str(exc.value) and BAR in str(exc.value)


def test_skinned_mesh_renders_like_the_plain_posed_mesh(tmp_path, gl):
    skin, plain = skinned_bar(tmp_path / "skin.usda"), plain_bar(tmp_path / "plain.usda", 1.0)
    outs = {}
    for name, stage, seed in (("skin", skin, 0), ("plain", plain, 0), ("plain1", plain, 1)):
        outs[name] = tmp_path / f"{name}_baked.usda"
        bake_stage(str(stage), str(outs[name]), BakeSettings(resolution=32, samples=16, bands=3, seed=seed, time=1.0))
    images = {}
    for name, out in outs.items():
        with Renderer(str(out), RenderSettings(width=96, height=72), None, gl=gl) as r:
            frame = r.render(1.0)
            assert not frame.stale_prims, (name, frame.stale_prims)
            images[name] = frame.color
            if name == "skin":
                assert BAR in r.render(0.0).stale_prims          # deformed points: stale off the baked frame
                assert not r.render(1.0).stale_prims
    noise = relative_rmse(images["plain1"], images["plain"])
    assert noise > 0
    assert relative_rmse(images["skin"], images["plain"]) <= 1.5 * noise
