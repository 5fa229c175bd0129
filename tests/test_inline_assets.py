"""``--scope asset`` on an inline component (kind ``component``, no asset file): baked alone, like a file asset.

The component's meshes are baked on a stage that is the component alone (the
set's root layer referenced at its path), into a prt layer that OUT prepends
on it; the texels are the very bytes a stage-scope bake of the component
alone (placed as in the set) gives, moving it in the set keeps it fresh, editing its points makes it
stale.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pxr import Kind, Sdf, Usd, UsdGeom

from prtusd.testing.meshes import box, plane, uv_sphere
from prtusd.testing.stages import StageBuilder

PRTUSD = [sys.executable, "-m", "prtusd"]
BAKE = ["--resolution", "32", "--samples", "16", "--bands", "3"]
PARTS = ("Body", "Knob")


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


def _prop_set(path, *, floor: bool, translate=(0.5, 0.0, 0.0), rotate=(0.0, 30.0, 0.0)):
    b = StageBuilder(path, kind="assembly")
    if floor:
        b.mesh("Floor", plane(3.0))
    prop = b.xform("Prop", translate=translate, rotate_xyz=rotate)
    b.mesh("Body", box((0.35, 0.3, 0.35)), parent=prop, translate=(0.0, 0.3, 0.0))
    b.mesh("Knob", uv_sphere(0.12, segments=10, rings=5), parent=prop, translate=(0.17, 0.64, 0.12))
    Usd.ModelAPI(b.stage.GetPrimAtPath(prop)).SetKind(Kind.Tokens.component)
    b.camera(eye=(0.0, 2.6, 5.0), target=(0.0, 0.35, 0.0))
    return b.save()


@pytest.fixture(scope="module")
def inline(tmp_path_factory):
    root = tmp_path_factory.mktemp("inline")
    _prop_set(root / "set.usda", floor=True)
    bake = run("bake", root / "set.usda", "-o", root / "baked.usda", *BAKE, "--scope", "asset", "--json")
    assert bake.returncode == 0, bake.stderr
    return root, json.loads(bake.stdout)


def test_inline_component_is_baked_alone_and_prepended(inline):
    root, _ = inline
    layer = root / "baked.textures" / "set-_world-_prop.default.prt.usda"
    assert layer.is_file()
    out = Sdf.Layer.FindOrOpen(str(root / "baked.usda"))
    refs = out.GetPrimAtPath("/World/Prop").referenceList.prependedItems
    assert [(r.assetPath, str(r.primPath)) for r in refs] == [(f"./baked.textures/{layer.name}", "/Prop")]
    assert not any(out.GetPrimAtPath(f"/World/Prop/{p}") for p in PARTS)   # no prt data in OUT itself
    stage = Usd.Stage.Open(str(root / "baked.usda"))
    for p in PARTS:
        settings = json.loads(stage.GetPrimAtPath(f"/World/Prop/{p}").GetAttribute("prt:bake:settings").Get())
        assert settings["scope"] == "asset"
    assert run("check", root / "baked.usda").returncode == 0


def test_its_texels_are_those_of_the_component_alone(inline, tmp_path):
    root, _ = inline
    _prop_set(tmp_path / "alone.usda", floor=False)     # (placed as in the set: Embree traces in float32
    # world coordinates, so elsewhere a grazing ray may flip and a texel move by π/N·y)
    bake = run("bake", tmp_path / "alone.usda", "-o", tmp_path / "alone_baked.usda", *BAKE)
    assert bake.returncode == 0, bake.stderr
    set_stage = Usd.Stage.Open(str(root / "baked.usda"))
    alone = Usd.Stage.Open(str(tmp_path / "alone_baked.usda"))
    for p in PARTS:
        a = set_stage.GetPrimAtPath(f"/World/Prop/{p}").GetAttribute("prt:transfer:file").Get().resolvedPath
        b = alone.GetPrimAtPath(f"/World/Prop/{p}").GetAttribute("prt:transfer:file").Get().resolvedPath
        assert open(a, "rb").read() == open(b, "rb").read(), p


def test_judged_alone_moved_fresh_edited_stale(inline):
    root, _ = inline
    moved = Sdf.Layer.CreateNew(str(root / "moved.usda"))
    moved.subLayerPaths.append("./baked.usda")
    stage = Usd.Stage.Open(moved)
    UsdGeom.Xformable(stage.GetPrimAtPath("/World/Prop")).GetOrderedXformOps()[0].Set((2.0, 0.0, -1.0))
    moved.Save()
    doc = json.loads(run("inspect", root / "moved.usda", "--json").stdout)
    states = {m["path"]: m["prt"]["state"] for m in doc["meshes"] if m["prt"]}
    assert all(states[f"/World/Prop/{p}"] == "fresh" for p in PARTS)
    assert states["/World/Floor"] == "stale"                      # the floor sees the prop elsewhere
    body = stage.GetPrimAtPath("/World/Prop/Body").GetAttribute("points")
    body.Set([(x * 1.2, y, z) for x, y, z in body.Get()])
    moved.Save()
    doc = json.loads(run("inspect", root / "moved.usda", "--json").stdout)
    states = {m["path"]: m["prt"]["state"] for m in doc["meshes"] if m["prt"]}
    assert states["/World/Prop/Body"] == "stale"
    assert run("check", root / "moved.usda").returncode == 1


def test_asset_scope_on_a_local_cluster_gives_the_same_bytes(inline, tmp_path):
    root, _ = inline
    bake = run("bake", root / "set.usda", "-o", tmp_path / "cluster.usda", *BAKE, "--scope", "asset",
               "--scheduler", "local", "--jobs", "1")
    assert bake.returncode == 0, bake.stderr
    name = "set-_world-_prop.default.prt.textures"
    here = sorted(p.name for p in (root / "baked.textures" / name).glob("*.exr"))
    there = sorted(p.name for p in (tmp_path / "cluster.textures" / name).glob("*.exr"))
    assert here == there and len(here) == len(PARTS)          # content names: the same bytes
    assert run("bake", root / "set.usda", "-o", tmp_path / "x.usda", "--scope", "asset", "--prim",
               "/World/Floor").returncode == 2
