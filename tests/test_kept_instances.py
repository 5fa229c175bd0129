"""A stage-scope bake keeps an instance instanced exactly where nothing else is within reach of its rays.

The trough set (:mod:`prtusd.testing.troughs`): ``Trough_1`` (top) reaches no
other mesh, ``Trough_2`` under it reaches ``Trough_1`` and the floor. A
stage-scope bake keeps ``Trough_1`` instanced (its asset baked once into a prt
layer, prepended) with the input hash and, to float32 ray jitter, the texels a
bake of the opened copy gives, opens
``Trough_2`` naming what its rays reach, and ``check``, ``inspect`` and the
renderer watch the kept instance's reach: a mesh moved over it makes it
stale, and the next bake opens it and removes the unused prt layer.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from prtusd.bake.assetscope import AssetGroup, name_layers
from prtusd.core.progress import RecordingReporter
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing.stages import StageBuilder
from prtusd.testing.troughs import trough_asset, trough_set
from prtusd.usd.assetref import AssetKey

PRTUSD = [sys.executable, "-m", "prtusd"]
BAKE = ["--resolution", "32", "--samples", "16", "--bands", "3"]
KEPT, OPENED = "/World/Trough_1", "/World/Trough_2"
SIDES = [f"{KEPT}/Geom/Left", f"{KEPT}/Geom/Right"]


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


def over(root: Path, name: str, base: str, edit) -> Path:
    """A layer ``name`` sublayering ``base`` (the set's metadata copied), edited on a stage by ``edit``."""
    layer = Sdf.Layer.CreateNew(str(root / name))
    layer.subLayerPaths.append(f"./{base}")
    source = Sdf.Layer.FindOrOpen(str(root / base))
    for key in ("upAxis", "metersPerUnit", "defaultPrim"):
        if source.pseudoRoot.HasInfo(key):
            layer.pseudoRoot.SetInfo(key, source.pseudoRoot.GetInfo(key))
    stage = Usd.Stage.Open(layer)
    edit(stage)
    layer.Save()
    return root / name


def add_lid(stage: Usd.Stage) -> None:
    """A plane facing the trough from above: within reach of Trough_1's rays."""
    lid = UsdGeom.Mesh.Define(stage, "/World/Lid")
    lid.CreatePointsAttr([(-1, 2, 1), (1, 2, 1), (1, 2, -1), (-1, 2, -1)])
    lid.CreateFaceVertexCountsAttr([4])
    lid.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    lid.CreateSubdivisionSchemeAttr("none")


@pytest.fixture(scope="module")
def troughs(tmp_path_factory):
    root = tmp_path_factory.mktemp("troughs")
    trough_set(root / "set.usda", asset=trough_asset(root / "assets" / "trough.usda"))
    bake = run("bake", root / "set.usda", "-o", root / "baked.usda", *BAKE, "--json")
    assert bake.returncode == 0, bake.stderr
    return root, json.loads(bake.stdout)


def test_keeps_the_instance_nothing_reaches_and_opens_the_other(troughs):
    root, doc = troughs
    assert doc["keptInstances"] == [KEPT] and doc["openedInstances"] == [OPENED]
    opened = [w for w in doc["warnings"] if w.startswith(f"de-instanced {OPENED}: ")]
    assert len(opened) == 1 and "is within reach of its rays" in opened[0]
    stage = Usd.Stage.Open(str(root / "baked.usda"))
    assert stage.GetPrimAtPath(KEPT).IsInstance() and not stage.GetPrimAtPath(OPENED).IsInstance()
    assert len(stage.GetPrototypes()) == 1
    layer = root / "baked.textures" / "trough.default.prt.usda"
    assert layer.is_file()
    refs = stage.GetRootLayer().GetPrimAtPath(KEPT).referenceList.prependedItems
    assert [r.assetPath for r in refs] == ["./baked.textures/trough.default.prt.usda"]
    inspect = json.loads(run("inspect", root / "baked.usda", "--json").stdout)
    assert [k["path"] for k in inspect["keptInstances"]] == [KEPT]
    assert [o["path"] for o in inspect["openedInstances"]] == [OPENED]
    assert inspect["openedInstances"][0]["reason"] == opened[0].split(": ", 1)[1]
    assert inspect["counts"] == {"fresh": 5, "missing": 0, "stale": 0, "unbaked": 0}
    check = run("check", root / "baked.usda")
    assert check.returncode == 0, check.stdout + check.stderr


def test_kept_instance_renders_as_its_opened_copy(troughs, gl):
    """Its relative reach is its prototype's, so the asset's own bake is its stage-scope bake up to float32
    ray jitter (the kept copy is turned 30° and moved off the asset's own frame; Embree traces in world
    coordinates): over its pixels, the kept copy is within 1.5x the seed-to-seed relative RMSE of a
    stage-scope bake of the opened copy."""
    root, _ = troughs
    opened = over(root, "opened.usda", "set.usda", lambda s: s.GetPrimAtPath(KEPT).SetInstanceable(False))
    for name, seed in (("opened_baked", 0), ("opened_seed1", 1)):
        bake = run("bake", opened, "-o", root / f"{name}.usda", *BAKE, "--seed", seed, "--json")
        assert bake.returncode == 0, bake.stderr
        assert json.loads(bake.stdout)["keptInstances"] == []
    frames = {}
    for name in ("baked", "opened_baked", "opened_seed1"):
        with Renderer(str(root / f"{name}.usda"), RenderSettings(width=240, height=135, aov="primId"), None,
                      gl=gl) as r:
            frame = r.render(None)
            assert not frame.stale_prims and not frame.fallback_prims, name
            ids = [m.prim_id for m in r.index.current.meshes if m.path in SIDES]
            frames[name] = (frame.color[..., :3], np.isin(frame.aovs["primId"][..., 0], ids))
    mask = frames["baked"][1]
    assert mask.sum() > 200 and np.array_equal(mask, frames["opened_baked"][1])

    def rmse(a, b):
        x, y = frames[a][0][mask], frames[b][0][mask]
        return float(np.sqrt(np.mean((x - y) ** 2)) / np.sqrt(np.mean(y ** 2)))
    seeds = rmse("opened_seed1", "opened_baked")
    assert seeds > 0.005
    residual = rmse("baked", "opened_baked")
    assert residual <= 1.5 * seeds, (residual, seeds)


def test_a_mesh_moved_over_the_kept_instance_makes_it_stale_everywhere(troughs, gl):
    root, _ = troughs
    lidded = over(root, "lidded.usda", "baked.usda", add_lid)
    check = run("check", lidded)
    assert check.returncode == 1
    for side in SIDES:
        line = next(l for l in check.stdout.splitlines() if f" {side}: " in l)
        assert f"/World/Lid came within reach of instance {KEPT}" in line, line
    states = {m["path"]: m["prt"]["state"] for m in json.loads(run("inspect", lidded, "--json").stdout)["meshes"]
              if m["prt"]}
    assert all(states[s] == "stale" for s in SIDES)
    with Renderer(str(lidded), RenderSettings(width=64, height=36), None, gl=gl) as r:
        stale = set(r.render(None).stale_prims)
    assert set(SIDES) <= stale
    far = over(root, "far.usda", "baked.usda", lambda s: UsdGeom.Cube.Define(s, "/World/Far").AddTranslateOp()
               .Set((0.0, -40.0, 0.0)))
    assert run("check", far).returncode == 0, "a prim below every trough plane reaches nothing"

    src = over(root, "lidded_src.usda", "set.usda", add_lid)
    rebake = run("bake", src, "-o", root / "baked.usda", *BAKE, "--json")
    assert rebake.returncode == 0, rebake.stderr
    doc = json.loads(rebake.stdout)
    assert doc["keptInstances"] == [] and sorted(doc["openedInstances"]) == [KEPT, OPENED]
    assert any(w.startswith(f"de-instanced {KEPT}: stage-scope bake: /World/Lid") for w in doc["warnings"])
    assert "./baked.textures/trough.default.prt.usda" in doc["removed"]
    assert not (root / "baked.textures" / "trough.default.prt.usda").exists()
    assert run("check", root / "baked.usda").returncode == 0


def test_bounces_open_every_instance(troughs):
    root, _ = troughs
    bake = run("bake", root / "set.usda", "-o", root / "bounced.usda", *BAKE, "--bounces", "1", "--json")
    assert bake.returncode == 0, bake.stderr
    doc = json.loads(bake.stdout)
    assert doc["keptInstances"] == [] and sorted(doc["openedInstances"]) == [KEPT, OPENED]
    assert any(w.startswith(f"de-instanced {KEPT}: stage-scope bake with --bounces") for w in doc["warnings"])


def test_a_prim_rebake_bakes_the_instance_it_opens(troughs, tmp_path):
    """``--prim /World/Floor`` after a lid came over the kept instance: the bake opens it and, as OUT holds
    nothing for its meshes (they were its asset's), bakes them too; nothing is left unbaked."""
    root, _ = troughs
    out = tmp_path / "baked.usda"
    assert run("bake", root / "set.usda", "-o", out, *BAKE).returncode == 0
    src = root / "lidded_src.usda"
    if not src.exists():
        over(root, "lidded_src.usda", "set.usda", add_lid)
    got = run("bake", src, "-o", out, *BAKE, "--prim", "/World/Floor", "--json")
    assert got.returncode == 0, got.stderr
    doc = json.loads(got.stdout)
    assert KEPT in doc["openedInstances"] and doc["keptInstances"] == []
    assert set(SIDES) <= {r["prim"] for r in doc["rebaked"]}
    states = {m["path"]: m["state"] for m in json.loads(run("inspect", out, "--json").stdout)["meshes"]}
    assert all(states[s] == "fresh" for s in SIDES) and "unbaked" not in {states[p] for p in states
                                                                          if p.startswith("/World/Trough")}
    assert run("bake", src, "-o", out, *BAKE, "--prim", "/World/Nothing").returncode == 2


def test_an_instance_whose_composition_adds_a_mesh_is_opened(troughs, tmp_path):
    """An inherit adds a mesh to one instance: its asset's own bake is not its bake, so it is opened."""
    root, _ = troughs

    def add_class(stage):
        cls = stage.CreateClassPrim("/_Extra")
        UsdGeom.Xform.Define(stage, "/_Extra/Geom")
        add_lid_at(stage, "/_Extra/Geom/Lid", -40.0)
        stage.GetPrimAtPath(KEPT).GetInherits().AddInherit(cls.GetPath())
    src = over(root, "extra.usda", "set.usda", add_class)
    got = run("bake", src, "-o", tmp_path / "x.usda", *BAKE, "--json")
    assert got.returncode == 0, got.stderr
    doc = json.loads(got.stdout)
    assert KEPT in doc["openedInstances"]
    assert any(w.startswith(f"de-instanced {KEPT}: stage-scope bake: its composition adds a mesh") for w in
               doc["warnings"])


def add_lid_at(stage, path, height):
    lid = UsdGeom.Mesh.Define(stage, path)
    lid.CreatePointsAttr([(-1, height, 1), (1, height, 1), (1, height, -1), (-1, height, -1)])
    lid.CreateFaceVertexCountsAttr([4])
    lid.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    lid.CreateSubdivisionSchemeAttr("none")


def test_prt_layer_names_never_collide(tmp_path):
    """Two assets named model.usda in two folders: two prt layers, named from relative paths (stable when
    the project moves)."""
    for folder in ("chair", "table", "elsewhere/chair", "elsewhere/table"):
        trough_asset(tmp_path / folder / "model.usda")
    groups = [AssetGroup(AssetKey(str(tmp_path / f / "model.usda"), "/Trough", ())) for f in ("chair", "table")]
    names = [g.name for g in name_layers(groups, str(tmp_path))]
    assert len(set(names)) == 2 and all(n.startswith("model.default-") for n in names)
    moved = [AssetGroup(AssetKey(str(tmp_path / "elsewhere" / f / "model.usda"), "/Trough", ()))
             for f in ("chair", "table")]
    assert [g.name for g in name_layers(moved, str(tmp_path / "elsewhere"))] == names
    alone = name_layers([groups[0]], str(tmp_path))
    assert alone[0].name == "model.default.prt.usda"


def test_a_nested_asset_is_judged_where_it_was_baked(tmp_path):
    """An instanced shelf (a lid over a referenced trough component): baked as the shelf, in either scope,
    and judged in the shelf, not in the trough alone (whose lid-free bake it is not)."""
    trough = trough_asset(tmp_path / "assets" / "trough.usda")
    shelf = StageBuilder(tmp_path / "assets" / "shelf.usda", root="/Shelf", kind="assembly")
    shelf.xform("Trough", references=[(trough, None)])
    shelf.save()
    stage = Usd.Stage.Open(str(tmp_path / "assets" / "shelf.usda"))
    add_lid_at(stage, "/Shelf/Lid", 1.5)
    stage.GetRootLayer().Save()
    b = StageBuilder(tmp_path / "set.usda", kind="assembly")
    b.xform("Shelf_1", instanceable=True, references=[(tmp_path / "assets" / "shelf.usda", None)])
    b.dome(intensity=1.0)
    b.save()
    for scope in ("stage", "asset"):
        out = tmp_path / f"{scope}.usda"
        bake = run("bake", tmp_path / "set.usda", "-o", out, *BAKE, "--scope", scope, "--json")
        assert bake.returncode == 0, bake.stderr
        if scope == "stage":
            assert json.loads(bake.stdout)["keptInstances"] == ["/World/Shelf_1"]
        check = run("check", out)
        assert check.returncode == 0, (scope, check.stdout)


def test_texture_space_tpfl_of_the_kept_instance_is_per_fragment_tpfl(troughs, gl):
    """The kept copy (turned 30°, its asset's texture in the asset's frame) reads a u made in its frame."""
    root, _ = troughs
    frames = {}
    for method in ("tpfl", "tpfl-texture"):
        with Renderer(str(root / "baked.usda"), RenderSettings(width=96, height=54, method=method), None, gl=gl) as r:
            frames[method] = r.render(None).color[..., :3].astype(np.float64)
            if method == "tpfl-texture":
                space = r.delegate.texture_space
                baked = [i for i, m in enumerate(r.delegate.meshes) if m.transfer is not None]
                assert baked and all(space.ready(i) is not None for i in baked)
                assert not [p for p, why in space.per_fragment if "rotations" in why]
    a, b = frames["tpfl"], frames["tpfl-texture"]
    assert a.max() > 0.05
    assert 10 * np.log10(a.max() ** 2 / max(np.mean((a - b) ** 2), 1e-30)) >= 60.0


def test_texture_space_tpfl_keeps_per_fragment_tpfl_for_a_texture_under_two_rotations(troughs, gl, tmp_path):
    """A second kept copy (upside down far below, turned 75°) shares the asset's texture: one u cannot serve
    both rotations, so both copies are per-fragment TPFL (and the render says so); the frame is
    per-fragment TPFL's."""
    root, _ = troughs

    def add_copy(stage):
        copy = UsdGeom.Xform.Define(stage, "/World/Trough_3")
        copy.AddTranslateOp().Set(Gf.Vec3d(0.0, -50.0, 0.0))          # below everything, opening downward
        copy.AddRotateXYZOp().Set(Gf.Vec3f(180.0, 75.0, 0.0))
        copy.GetPrim().GetReferences().AddReference(str(root / "assets" / "trough.usda"))
        copy.GetPrim().SetInstanceable(True)
    three = over(root, "three.usda", "set.usda", add_copy)
    bake = run("bake", three, "-o", tmp_path / "three_baked.usda", *BAKE, "--json")
    assert bake.returncode == 0, bake.stderr
    doc = json.loads(bake.stdout)
    assert sorted(doc["keptInstances"]) == [KEPT, "/World/Trough_3"], "\n".join(doc["warnings"])
    frames = {}
    report = RecordingReporter()
    for method in ("tpfl", "tpfl-texture"):
        with Renderer(str(tmp_path / "three_baked.usda"), RenderSettings(width=96, height=54, method=method),
                      report, gl=gl) as r:
            frames[method] = r.render(None).color[..., :3].astype(np.float64)
            if method == "tpfl-texture":
                shared = {p for p, why in r.delegate.texture_space.per_fragment if "2 rotations" in why}
    assert shared == {f"{c}/Geom/{s}" for c in (KEPT, "/World/Trough_3") for s in ("Left", "Right")}
    assert any("several rotations" in w for w in report.warnings)
    a, b = frames["tpfl"], frames["tpfl-texture"]
    assert 10 * np.log10(a.max() ** 2 / max(np.mean((a - b) ** 2), 1e-30)) >= 60.0
