"""Animation stated honestly: a 24-frame sequence of a stage with one moving prim is stale where it applies.

The ball of :mod:`prtusd.testing.moving` slides every frame, under the floor
(out of its reach) except on frames 9–16. Baked at frame 1 with ``--scope
asset`` the ball's T0 (its own frame, judged in its asset) stays fresh on
every frame and the floor is stale on exactly frames 9–16; baked in stage
scope the ball is stale on every frame it has moved relative to the floor
(which is always in its reach) and the floor again on 9–16 alone. The
bake says that its meshes move; ``render --frames``' JSON lists each
frame's stale meshes. A concave prim turning alone keeps its T0 (it turns
with its reach set) and its T1 is stale exactly on the frames where its
orientation to the light is not the bake's.
"""

from __future__ import annotations

from pxr import Usd

from prtusd.bake import BakeSettings, bake_stage
from prtusd.bake.assetscope import bake_assets
from prtusd.render.engine import Renderer, RenderSettings, render_to_files
from prtusd.store.provenance import StageInputs
from prtusd.testing.moving import ABOVE, BALL, FRAMES, TROUGH_FRAMES, moving_stage, turning_trough
from prtusd.tools.summaries import render_summary

SETTINGS = BakeSettings(resolution=32, samples=16, bands=3, time=1.0)
FLOOR, BALL_MESH, PROP = "/World/Floor", f"{BALL}/Geom", "/World/Prop_0"


def _stale_per_frame(out, tmp_path, gl, name):
    settings = RenderSettings(width=32, height=18, frames=(FRAMES[0], FRAMES[-1], 1), msaa=1)
    written = render_to_files(str(out), tmp_path / f"{name}_####.png", settings, gl=gl)
    doc = render_summary(out, settings, written, 1.0, [])
    assert [image["time"] for image in doc["images"]] == [float(f) for f in FRAMES]
    return {int(image["time"]): set(image["stale"]) for image in doc["images"]}


def test_one_moving_prim_is_stale_only_where_it_applies(tmp_path, gl):
    stage = moving_stage(tmp_path / "moving.usda", component=True, props=1, segments=8)
    asset_out, stage_out = tmp_path / "asset.usda", tmp_path / "stage.usda"
    result, _ = bake_assets(str(stage), str(asset_out), SETTINGS)
    assert any("have time-sampled transforms" in w and "read stale" in w for w in result.warnings)
    stage_result = bake_stage(str(stage), str(stage_out), SETTINGS)
    assert any(f"({BALL_MESH})" in w and "time-sampled transforms" in w for w in stage_result.warnings)

    asset_scope = _stale_per_frame(asset_out, tmp_path, gl, "asset")
    assert {f for f, stale in asset_scope.items() if FLOOR in stale} == set(ABOVE)
    # the prop, a closed sphere, reaches the ball wherever it is: stale on every frame the ball has moved
    assert {f for f, stale in asset_scope.items() if PROP in stale} == set(FRAMES[1:])
    assert all(not (stale - {FLOOR, PROP}) for stale in asset_scope.values())     # the ball itself: fresh

    stage_scope = _stale_per_frame(stage_out, tmp_path, gl, "stage")
    assert {f for f, stale in stage_scope.items() if FLOOR in stale} == set(ABOVE)
    assert {f for f, stale in stage_scope.items() if BALL_MESH in stale} == set(FRAMES[1:])
    # the frames carried judgements over (prtusd.store.sequence); the rule judged afresh agrees
    baked = Usd.Stage.Open(str(stage_out))
    for frame in (1, 5, 9, 12, 17, 20):
        inputs = StageInputs(baked)
        for path in (FLOOR, BALL_MESH, PROP):
            state = inputs.transfer(path, inputs.record(path), float(frame)).state
            assert (state == "stale") == (path in stage_scope[frame]), (frame, path, state)


def test_a_turning_prim_keeps_t0_and_its_t1_goes_stale_where_it_faces_the_light_otherwise(tmp_path, gl):
    stage = turning_trough(tmp_path / "trough.usda")
    out = tmp_path / "trough_baked.usda"
    bake_stage(str(stage), str(out), BakeSettings(resolution=16, samples=16, bands=3, time=1.0, bounces=1))
    sides = {"/World/Trough/Left", "/World/Trough/Right"}
    with Renderer(str(out), RenderSettings(width=32, height=18, bounces=1, msaa=1), None, gl=gl) as r:
        for frame in TROUGH_FRAMES:
            scene = r.sync(float(frame))
            assert not scene.stale_prims, (frame, scene.stale_prims)              # T0: turned with its reach
            stale_t1 = set(scene.stale_interreflection_prims())
            assert stale_t1 == (sides if frame >= 3 else set()), (frame, stale_t1)
