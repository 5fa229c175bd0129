"""One baked asset referenced twice: object-space transfer is fresh and renders as a stage-scope bake does.

The groove asset (:mod:`prtusd.testing.shot`) is baked alone (stage scope);
the shot references that bake twice (copy A turned 90° about Y and moved,
copy B moved) under a non-symmetric dome and is never re-baked. ``check``,
``inspect`` and the renderer say both copies are fresh, and each copy
renders as a stage-scope bake of the twin shot (the same set on the unbaked
asset) within 1.5× the seed-to-seed RMSE. The copies stand out of each
other's reach, so the mutual-occlusion residual is exactly zero. A box moved
into copy A's reach makes A alone stale, naming the box, for all three
tools; the box far away changes nothing.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest
from pxr import Usd

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store.framereach import QUANTUM_BITS, prim_points, quantized
from prtusd.testing import shot
from prtusd.testing.meshes import uv_sphere
from prtusd.testing.stages import StageBuilder
from prtusd.usd.stage import read_scene

PRTUSD = [sys.executable, "-m", "prtusd"]
BAKE = ["--resolution", "32", "--samples", "16", "--bands", "3"]
A, B = (shot.copy_paths(name)[1] for name in ("CopyA", "CopyB"))


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    root = tmp_path_factory.mktemp("reftwice")
    inputs = shot.write_inputs(root)
    got = run("bake", inputs["asset"], "-o", root / "asset_baked.usda", *BAKE)
    assert got.returncode == 0, got.stderr
    shot.write_shot(root)
    for out, (stage, extra) in shot.STAGE_BAKES.items():
        got = run("bake", inputs[stage], "-o", root / f"{out}.usda", *BAKE, *extra)
        assert got.returncode == 0, got.stderr
    return root


def _render(gl, stage):
    with Renderer(str(stage), RenderSettings(width=240, height=135, aov="primId"), None, gl=gl) as r:
        frame = r.render(None)
        scene = r.index.current
        ids = {m.path: m.prim_id for m in scene.meshes}
        reasons = {m.path: scene.inputs.transfer(m.path, m.transfer, scene.time).reason
                   for m in scene.meshes if m.transfer is not None}
    return frame, ids, reasons


def _inspect(stage):
    got = run("inspect", stage, "--json")
    assert got.returncode == 0, got.stderr
    return {m["path"]: m["prt"] for m in json.loads(got.stdout)["meshes"]}


def test_the_shot_is_fresh_without_a_rebake(measured, gl):
    stage = measured / "shot.usda"
    assert not (measured / "shot.textures").exists()               # never baked
    check = run("check", stage)
    assert check.returncode == 0, check.stdout + check.stderr
    prt = _inspect(stage)
    assert {p: prt[p]["state"] for p in (A, B)} == {A: "fresh", B: "fresh"}
    assert prt[A]["transfer"]["file"] == prt[B]["transfer"]["file"]  # one texture, both copies
    frame, _, _ = _render(gl, stage)
    assert list(frame.stale_prims) == [] and list(frame.fallback_prims) == []


def test_each_copy_renders_as_a_stage_scope_bake(measured, gl):
    frames, ids = {}, None
    for name in ("shot", *shot.STAGE_BAKES):
        frame, got_ids, _ = _render(gl, measured / f"{name}.usda")
        assert list(frame.stale_prims) == [] and list(frame.fallback_prims) == [], name
        frames[name] = frame
        ids = got_ids if name == "shot" else ids
    for name in ("seed0", "seed1"):
        np.testing.assert_array_equal(frames[name].aovs["primId"], frames["shot"].aovs["primId"])
    # the rotated and the moved copy's stage-scope textures are the asset bake's, byte for byte
    asset = {f.read_bytes() for f in (measured / "asset_baked.textures").glob("*.exr")}
    assert len(asset) == 1
    for name in ("seed0", "solo_CopyA", "solo_CopyB"):
        assert {f.read_bytes() for f in (measured / f"{name}.textures").glob("*.exr")} == asset, name
    assert not {f.read_bytes() for f in (measured / "seed1.textures").glob("*.exr")} & asset
    rows = shot.copy_table(frames, ids)
    for row in rows:
        assert row["pixels"] > 300, row                             # both copies well in the frame
        assert row["seeds"] > 0.005, row                            # the bound means something
        assert row["vs_seed0"] <= 1.5 * row["seeds"], row
        assert row["vs_seed1"] <= 1.5 * row["seeds"], row           # across seeds too
        assert row["residual"] == 0.0, row                          # out of each other's reach
    # the dome is not symmetric under the copies' 90° turn about Y (a quarter of the latlong's columns)
    sky = oiio.ImageBuf(str(measured / "env" / "blob.exr")).get_pixels(oiio.FLOAT)
    turned = np.roll(sky, sky.shape[1] // 4, axis=1)
    assert np.sqrt(np.mean((turned - sky) ** 2)) > 0.5 * np.sqrt(np.mean(sky ** 2))


def test_freshness_agrees_when_a_neighbour_comes_near_and_far(measured, gl):
    stage = measured / "shot.usda"
    edit = measured / "edit.usda"
    for where, stale in ((shot.FAR_AWAY, []), (shot.NEAR_A, [A]), (shot.FAR_AWAY, [])):
        shot.add_box(edit, stage, translate=where)                # the same box, moved
        box = f"{shot.SHOT_ROOT}/Neighbour"
        check = run("check", edit)
        assert check.returncode == (1 if stale else 0), check.stdout + check.stderr
        prt = _inspect(edit)
        assert prt[box] is None                                     # the box itself is unbaked
        assert [p for p in (A, B) if prt[p]["state"] == "stale"] == stale
        assert all(prt[p]["state"] == "fresh" for p in (A, B) if p not in stale)
        frame, _, reasons = _render(gl, edit)
        assert list(frame.stale_prims) == stale and list(frame.fallback_prims) == [box]
        for p in stale:
            said = f"{box} came within reach"
            assert said in prt[p]["reason"] and said in reasons[p], (prt[p]["reason"], reasons[p])
            assert f"stale transfer texture: {box} came within reach" in check.stdout
        assert [p for p in (A, B) if reasons[p] is not None] == stale
    assert Usd.Stage.Open(str(stage)).GetPrimAtPath(box).IsValid() is False   # inputs never written


def test_rotated_float32_points_keep_their_quantized_coordinates(tmp_path):
    """USD's float32 points lie on the dyadic grid; one coordinate in 16 of the top binade is a half-quantum.
    Plain rounding put those on a cell edge and a turn's 1e-16 rounding flipped them (every turned copy of
    this sphere read stale); edges at a third of a quantum keep them."""
    b = StageBuilder(tmp_path / "spheres.usda")
    for i, turn in enumerate((0.0, 17.0, 90.0, 150.0)):
        b.mesh(f"S{i}", uv_sphere(0.7, segments=64, rings=32), translate=(3.0 * i, 0.5, -1.7 * i),
               rotate_xyz=(10.0, turn, 0.0))
    meshes = read_scene(Usd.Stage.Open(str(b.save()))).meshes
    local = [prim_points(m) for m in meshes]
    quantum = 2.0 ** (round(np.log2(np.abs(local[0]).max())) - QUANTUM_BITS)
    assert np.any(np.mod(local[0] / quantum, 1.0) == 0.5)           # the case: half-quanta are there
    assert not np.array_equal(np.rint(local[0] / quantum), np.rint(local[1] / quantum))  # as it was
    for other in local[1:]:
        assert np.array_equal(quantized(other), quantized(local[0]))
