"""PointInstancers: read through USD's per-instance matrices, prototypes baked once alone, instances occluding.

The scatter of :mod:`prtusd.testing.scatter`: copies of a rock asset over a
floor, as a PointInstancer and as references to the component asset. The
instances read as the references do (same points); a 1,000-copy scatter bakes
the prototype's two textures once; a 50-copy scatter renders as the same
copies referenced and baked ``--scope asset``; the floor under the instancer
is the floor a stage-scope bake of the flattened copies gives (within the
seed-to-seed noise) and not the bare floor's; above the occlusion cap the
instances occlude nothing, and the bake says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from prtusd.bake import BakeSettings, bake_stage
from prtusd.bake.assetscope import bake_assets
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.sceneindex import SceneIndex
from prtusd.store.provenance import StageInputs
from prtusd.store.textures import read_sh_texture
from prtusd.testing import meshes
from prtusd.testing.scatter import PROTOTYPE, rock_asset, scatter_set
from prtusd.testing.skinned import skinned_bar
from prtusd.testing.stages import StageBuilder
from prtusd.tools.metrics import relative_rmse
from prtusd.usd import instancer, schema
from prtusd.usd.motion import motion_warnings
from prtusd.usd.stage import read_scene

SETTINGS = BakeSettings(resolution=32, samples=16, bands=3)
PARTS = ("Body", "Knob")


def _floor(out: Path) -> np.ndarray:
    stage = Usd.Stage.Open(str(out))
    record = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    return read_sh_texture(record.file).data.astype(np.float64) if record.mode == "texture" else None


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("scatter")
    asset = rock_asset(root / "rock.usda")
    return (root, scatter_set(root / "set.usda", asset=asset, count=50, invisible_ids=[3]),
            scatter_set(root / "refs.usda", asset=asset, count=50, invisible_ids=[3], as_references=True))


@pytest.fixture(scope="module")
def baked(sets):
    root, scatter, refs = sets
    out = {"set": root / "set_baked.usda", "refs": root / "refs_baked.usda", "flat": root / "flat.usda",
           "flat1": root / "flat1.usda"}
    bake_stage(str(scatter), str(out["set"]), SETTINGS)
    bake_assets(str(refs), str(out["refs"]), SETTINGS)
    # the flattened copies as plain prims of the set: their floor alone (the copies occlude it, unbaked)
    bake_stage(str(refs), str(out["flat"]), SETTINGS, prims=["/World/Floor"])
    bake_stage(str(refs), str(out["flat1"]), BakeSettings(resolution=32, samples=16, bands=3, seed=1),
               prims=["/World/Floor"])
    return out


def test_instances_read_as_the_referenced_copies(sets):
    _, scatter, refs = sets
    a, b = read_scene(str(scatter)), read_scene(str(refs))
    inst = [m for m in a.meshes if m.source is not None]
    assert len(inst) == len(b.meshes) - 1 == 2 * 49                       # invisibleIds [3] masked
    assert {m.source for m in inst} == {f"{PROTOTYPE}/Geom/{p}" for p in PARTS}
    assert not any("__prtInstance3/" in m.path for m in inst)
    pa = np.concatenate([m.points for m in a.meshes])
    pb = np.concatenate([m.points for m in b.meshes])
    np.testing.assert_allclose(pa, pb, atol=1e-6)                          # float vs float64 quaternions


def test_mask_and_proto_indices_in_step_and_transforms_counted_once(tmp_path):
    b = StageBuilder(tmp_path / "two.usda")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    UsdGeom.Xformable(inst).AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    box = b.xform("Box", parent="/World/Scatter/Protos", translate=(0, 1, 0))
    b.mesh("M", meshes.box(0.1), parent=box)
    ball = b.xform("Ball", parent="/World/Scatter/Protos")
    b.mesh("M", meshes.uv_sphere(0.1, segments=6, rings=3), parent=ball, translate=(0, 0, 2))
    inst.CreatePrototypesRel().SetTargets([box, ball])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0, 1, 0, 1]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(i, 0, 0) for i in range(4)]))
    inst.CreateInvisibleIdsAttr(Vt.Int64Array([1]))
    inst.DeactivateId(2)
    inst.CreateScalesAttr(Vt.Vec3fArray([Gf.Vec3f(1, 1, 1), Gf.Vec3f(1, 1, 1), Gf.Vec3f(1, 1, 1),
                                         Gf.Vec3f(1, 2, 1)]))      # the Ball instance stretched along y
    sc = read_scene(b.save())
    assert any("/World/Scatter scales instances non-uniformly" in w for w in sc.warnings)
    got = {m.path: m for m in sc.meshes}
    assert sorted(got) == ["/World/Scatter/__prtInstance0/Box/M", "/World/Scatter/__prtInstance3/Ball/M"]
    box_mesh, ball_mesh = got["/World/Scatter/__prtInstance0/Box/M"], got["/World/Scatter/__prtInstance3/Ball/M"]
    assert box_mesh.source == "/World/Scatter/Protos/Box/M" and ball_mesh.source == "/World/Scatter/Protos/Ball/M"
    # instancer (10, 0, 0) · instance (i, 0, 0) · prototype root (0, 1, 0) · mesh within the root: each once
    np.testing.assert_allclose(box_mesh.points, meshes.box(0.1).points + [10, 1, 0], atol=1e-6)
    np.testing.assert_allclose(ball_mesh.points.mean(0), [13, 0, 2], atol=1e-6)
    ball = meshes.uv_sphere(0.1, segments=6, rings=3).points
    np.testing.assert_allclose(np.ptp(ball_mesh.points, axis=0), np.ptp(ball, axis=0) * [1, 2, 1], atol=1e-6)


def test_a_thousand_copies_bake_one_prototype(tmp_path):
    asset = rock_asset(tmp_path / "rock.usda")
    stage = scatter_set(tmp_path / "big.usda", asset=asset, count=1000, spread=4.0)
    out = tmp_path / "big_baked.usda"
    result = bake_stage(str(stage), str(out), SETTINGS)
    assert sorted({e["prim"] for e in result.rebaked}) == ["/Rock/Geom/Body", "/Rock/Geom/Knob", "/World/Floor"]
    assert any("60,000 triangles flattened" in w for w in result.warnings)    # 1,000 × (12 + 48)
    textures = sorted(p.name for p in (tmp_path / "big_baked.textures").rglob("*.exr"))
    assert len(textures) == 3, textures                    # the floor's and the prototype's two, not 2,000
    one = sum(p.stat().st_size for p in (tmp_path / "big_baked.textures" / "rock.default.prt.textures").glob("*.exr"))
    assert one < 40_000
    inputs = StageInputs(Usd.Stage.Open(str(out)))
    for part in PARTS:
        path = f"{PROTOTYPE}/Geom/{part}"
        assert inputs.transfer(path, inputs.record(path)).state == "fresh", path
    assert inputs.transfer("/World/Floor", inputs.record("/World/Floor")).state == "fresh"


def test_scatter_renders_as_the_referenced_asset(baked, gl):
    images = {}
    for name in ("set", "refs"):
        with Renderer(str(baked[name]), RenderSettings(width=160, height=90), None, gl=gl) as r:
            frame = r.render(None)
            assert not frame.stale_prims and not frame.fallback_prims, name
            images[name] = frame.color
    err = relative_rmse(images["set"], images["refs"])
    assert err < 0.02, err
    lit = images["set"][..., :3].mean()
    assert lit > 0.1                                            # a picture, not a blank frame


def test_floor_is_occluded_by_the_instances(baked, sets, tmp_path):
    root, scatter, _ = sets
    floor = _floor(baked["set"])
    flat, flat1 = _floor(baked["flat"]), _floor(baked["flat1"])
    noise = np.linalg.norm(flat1 - flat) / np.linalg.norm(flat)
    assert noise > 0
    assert np.linalg.norm(floor - flat) / np.linalg.norm(flat) <= 1.5 * noise
    bare = root / "bare.usda"
    layer = Usd.Stage.Open(str(scatter))
    layer.GetPrimAtPath("/World/Scatter").SetActive(False)
    layer.GetRootLayer().Export(str(bare))
    bake_stage(str(bare), str(tmp_path / "bare_baked.usda"), SETTINGS)
    assert _floor(tmp_path / "bare_baked.usda") is None        # nothing occludes a bare floor: analytic


def test_above_the_cap_instances_occlude_nothing(sets, tmp_path, monkeypatch):
    _, scatter, _ = sets
    monkeypatch.setattr(instancer, "OCCLUSION_TRIANGLE_CAP", 100)
    result = bake_stage(str(scatter), str(tmp_path / "capped.usda"), SETTINGS)
    assert any("exceed the occlusion cap of 100" in w for w in result.warnings)
    assert _floor(tmp_path / "capped.usda") is None           # analytic: no instance occludes it
    inputs = StageInputs(Usd.Stage.Open(str(tmp_path / "capped.usda")))
    assert inputs.transfer("/World/Floor", inputs.record("/World/Floor")).state == "fresh"


def test_asset_scope_bakes_the_prototype_the_same_way(sets, tmp_path):
    _, scatter, _ = sets
    out = tmp_path / "asset.usda"
    result, groups = bake_assets(str(scatter), str(out), SETTINGS)
    assert [g.prototypes for g in groups] == [[PROTOTYPE]]
    assert (tmp_path / "asset.textures" / "rock.default.prt.usda").is_file()
    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath(PROTOTYPE).GetCustomData().get("prt:scope") == "prototype"
    inputs = StageInputs(stage)
    for path in [f"{PROTOTYPE}/Geom/{p}" for p in PARTS] + ["/World/Floor"]:
        assert inputs.transfer(path, inputs.record(path)).state == "fresh", path


def test_proto_indices_out_of_range_drop_only_those_instances(tmp_path):
    b = StageBuilder(tmp_path / "bad.usda")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    box = b.xform("Box", parent="/World/Scatter/Protos", translate=(0, 1, 0))
    b.mesh("M", meshes.box(0.1), parent=box)
    inst.CreatePrototypesRel().SetTargets([box])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0, 5, 0, -1]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(i, 0, 0) for i in range(4)]))
    sc = read_scene(b.save())
    assert any("/World/Scatter has protoIndices out of range" in w for w in sc.warnings)
    got = {m.path: m for m in sc.meshes if m.source is not None}
    assert sorted(got) == ["/World/Scatter/__prtInstance0/Box/M", "/World/Scatter/__prtInstance2/Box/M"]
    # the prototype root's own (0, 1, 0) still counted once for the instances kept
    np.testing.assert_allclose(got["/World/Scatter/__prtInstance2/Box/M"].points, meshes.box(0.1).points + [2, 1, 0],
                               atol=1e-6)


def test_a_moving_instancer_is_warned_about_and_its_reach_reads_stale(tmp_path):
    asset = rock_asset(tmp_path / "rock.usda")
    path = scatter_set(tmp_path / "moving.usda", asset=asset, count=4, spread=0.5)
    stage = Usd.Stage.Open(str(path))
    positions = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Scatter")).GetPositionsAttr()
    rest = positions.Get()
    positions.Set(rest, 1.0)
    positions.Set(Vt.Vec3fArray([p + Gf.Vec3f(0, 50, 0) for p in rest]), 2.0)      # lifted far off the floor
    stage.Save()
    out = tmp_path / "moving_baked.usda"
    result = bake_stage(str(path), str(out), BakeSettings(resolution=32, samples=8, bands=2, time=1.0))
    assert any("PointInstancer(s) have time-sampled instances" in w and "/World/Scatter" in w
               for w in result.warnings)
    inputs = StageInputs(Usd.Stage.Open(str(out)))
    body = f"{PROTOTYPE}/Geom/Body"
    assert [inputs.transfer("/World/Floor", inputs.record("/World/Floor"), t).state for t in (1.0, 2.0)] == \
        ["fresh", "stale"]
    assert inputs.transfer(body, inputs.record(body), 2.0).state == "fresh"
    static = scatter_set(tmp_path / "static.usda", asset=asset, count=4, spread=0.5)
    assert not any("PointInstancer(s)" in w for w in bake_stage(str(static), str(tmp_path / "s.usda"), BakeSettings(
        resolution=32, samples=8, bands=2)).warnings)


@pytest.mark.parametrize("hide", ["over", "invisible", "class"])
def test_prototypes_hidden_under_an_over_or_an_invisible_scope_are_instanced(tmp_path, hide):
    """The usual ways to keep prototypes from rendering on their own: an ``over`` parent or an invisible
    one (the instancer's imaging reads a prototype's visibility from its root down, as Hydra does); a
    ``class`` parent, which Hydra does not instance either, is said, not dropped in silence."""
    b = StageBuilder(tmp_path / f"{hide}.usda")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    protos = b.stage.DefinePrim("/World/Scatter/Protos", "Scope")
    box = b.xform("Box", parent="/World/Scatter/Protos", translate=(0, 1, 0))
    b.mesh("M", meshes.box(0.1), parent=box)
    if hide == "invisible":
        UsdGeom.Imageable(protos).MakeInvisible()
    else:
        protos.SetSpecifier(Sdf.SpecifierOver if hide == "over" else Sdf.SpecifierClass)
    inst.CreatePrototypesRel().SetTargets([box])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0, 0]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(i, 0, 0) for i in range(2)]))
    b.mesh("Floor", meshes.plane(1.0))
    sc = read_scene(b.save())
    got = sorted(m.path for m in sc.meshes if m.source is not None)
    if hide == "class":
        assert got == [] and any("/World/Scatter/Protos/Box" in w and "class" in w for w in sc.warnings)
    else:
        assert got == [f"/World/Scatter/__prtInstance{i}/Box/M" for i in range(2)]


def test_a_skinned_prototype_mesh_is_said_to_be_read_at_rest(tmp_path):
    stage_path = skinned_bar(tmp_path / "skinned.usda")
    stage = Usd.Stage.Open(str(stage_path))
    inst = UsdGeom.PointInstancer.Define(stage, "/World/Scatter")
    inst.CreatePrototypesRel().SetTargets([Sdf.Path("/World/Char")])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(3, 0, 0)]))
    stage.Save()
    sc = read_scene(str(stage_path), time=1.0)
    assert any(m.source == "/World/Char/Bar" for m in sc.meshes)
    assert any("/World/Char/Bar" in w and "prototype" in w and "rest" in w for w in sc.warnings)


def test_a_prototype_target_that_names_no_prim_is_warned_about(tmp_path):
    b = StageBuilder(tmp_path / "nope.usda")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    box = b.xform("Box", parent="/World/Scatter/Protos")
    b.mesh("M", meshes.box(0.1), parent=box)
    inst.CreatePrototypesRel().SetTargets([box, Sdf.Path("/World/Nope")])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0, 1, 0]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(i, 0, 0) for i in range(3)]))
    sc = read_scene(b.save())
    assert sorted(m.path for m in sc.meshes if m.source) == [f"/World/Scatter/__prtInstance{i}/Box/M" for i in (0, 2)]
    assert any("/World/Nope" in w and "names no prim" in w for w in sc.warnings)


def test_a_sequence_follows_a_prototype_under_an_over_that_deforms(tmp_path):
    b = StageBuilder(tmp_path / "deform.usda")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    box = b.xform("Box", parent="/World/Scatter/Protos")
    mesh = b.mesh("M", meshes.box(0.1), parent=box)
    b.stage.GetPrimAtPath("/World/Scatter/Protos").SetSpecifier(Sdf.SpecifierOver)
    points = UsdGeom.Mesh(b.stage.GetPrimAtPath(mesh)).GetPointsAttr()
    rest = np.asarray(points.Get(), np.float64)
    points.Set(Vt.Vec3fArray.FromNumpy(rest.astype(np.float32)), 1.0)
    points.Set(Vt.Vec3fArray.FromNumpy((2.0 * rest).astype(np.float32)), 2.0)
    inst.CreatePrototypesRel().SetTargets([box])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0)]))
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(intensity=1.0)
    index = SceneIndex(Usd.Stage.Open(str(b.save())))
    got = {}
    for time in (1.0, 2.0):
        scene, _ = index.sync(time)
        got[time] = next(m.mesh.points for m in scene.meshes if m.mesh.source is not None)
    index.close()
    np.testing.assert_allclose(got[2.0], 2.0 * got[1.0], atol=1e-6)
    said = motion_warnings(Usd.Stage.Open(str(tmp_path / "deform.usda")), [], 1.0)
    assert any("prototype mesh(es) have time-sampled points (/World/Scatter/Protos/Box/M)" in w for w in said)


def test_per_instance_primvars_are_said_to_be_unread(tmp_path):
    b = StageBuilder(tmp_path / "colours.usda")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    box = b.xform("Box", parent="/World/Scatter/Protos")
    b.mesh("M", meshes.box(0.1), parent=box)
    inst.CreatePrototypesRel().SetTargets([box])
    inst.CreateProtoIndicesAttr(Vt.IntArray([0, 0]))
    inst.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(i, 0, 0) for i in range(2)]))
    UsdGeom.PrimvarsAPI(inst.GetPrim()).CreatePrimvar(
        "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex).Set([(1, 0, 0), (0, 1, 0)])
    sc = read_scene(b.save())
    assert any("/World/Scatter" in w and "primvars:displayColor" in w and "per instance" in w for w in sc.warnings)
