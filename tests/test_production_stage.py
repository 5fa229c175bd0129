"""The bundled production-shaped set: an asset with a payload and a variant set, referenced five times.

Composes as USD says (payload, variant selections, instances and their
prototypes); a stage-scope bake of it opens the instances and says so in its
warnings, its ``--json`` and ``inspect``; ``check`` passes and every copy renders.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from pxr import Sdf, Usd, UsdShade

from prtusd.testing import stages as stagegen
from prtusd.usd.overlay import OPENED_INSTANCE_REASON, de_instanced
from prtusd.usd.stage import read_scene

REPO = Path(__file__).resolve().parents[1]
SKY = REPO / "stages" / "env" / "sky.exr"
PRTUSD = [sys.executable, "-m", "prtusd"]
INSTANCED = sorted(f"/World/{name}" for name, _, _, inst, _ in stagegen.SET_COPIES if inst)


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


def digests(paths) -> dict[str, str]:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths}


@pytest.fixture(scope="module")
def crate_set(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("production")
    asset = stagegen.crate_asset(root / "assets" / "crate.usda")
    return stagegen.crate_set(root / "set.usda", asset=asset, environment=SKY)


def test_set_composes_payload_variants_and_instances(crate_set):
    stage = Usd.Stage.Open(str(crate_set), Usd.Stage.LoadAll)
    looks = set()
    for name, translate, rotate, instanceable, look in stagegen.SET_COPIES:
        prim = stage.GetPrimAtPath(f"/World/{name}")
        assert prim.IsInstance() == instanceable, name
        assert Usd.ModelAPI(prim).GetKind() == "component" and prim.IsLoaded()
        selected = prim.GetVariantSets().GetVariantSelection("look")
        assert selected == (look or "wood"), name
        body = stage.GetPrimAtPath(f"/World/{name}/Geom/Body")
        assert body and body.IsInstanceProxy() == instanceable
        material = UsdShade.MaterialBindingAPI(body).ComputeBoundMaterial()[0]
        assert material.GetPath().name == selected.capitalize(), name
        if instanceable:
            looks.add(selected)
    # one prototype per distinct composition (here: per look) among the instances
    assert len(stage.GetPrototypes()) == len(looks) == 2
    # the geometry lives in the payload: not loaded, the copies hold only the asset's overs on it
    unloaded = Usd.Stage.Open(str(crate_set), Usd.Stage.LoadNone)
    assert not unloaded.GetPrimAtPath("/World/Crate_4").IsLoaded()
    assert not unloaded.GetPrimAtPath("/World/Crate_4/Geom/Body").IsDefined()
    assert unloaded.GetPrimAtPath("/World/Crate_4/Looks/Wood")
    scene = read_scene(str(crate_set))
    assert len(scene.meshes) == 2 * len(stagegen.SET_COPIES) + 1
    assert sum(m.triangle_count for m in scene.meshes) < 1000
    placements = {tuple(np.round(m.local_to_world[:3, :].ravel(), 6)) for m in scene.meshes
                  if m.path.endswith("/Body")}
    assert len(placements) == len(stagegen.SET_COPIES)
    assert scene.dome.texture_file and Path(scene.dome.texture_file).name == "sky.exr"
    assert scene.primary_camera == "/World/Camera"
    assert de_instanced(stage) == []


def test_stage_bake_reports_opened_instances_and_renders_every_copy(crate_set, tmp_path):
    inputs = sorted(p for p in crate_set.parent.rglob("*.usda")) + [SKY]
    before = digests(inputs)
    out = tmp_path / "set_baked.usda"
    bake = run("bake", crate_set, "-o", out, "--resolution", 32, "--samples", 16, "--json")
    assert bake.returncode == 0, bake.stderr
    assert digests(inputs) == before, "a bake never writes its inputs"
    doc = json.loads(bake.stdout)
    assert doc["openedInstances"] == INSTANCED
    warned = [l for l in bake.stderr.splitlines() if "de-instanced" in l]
    assert len(warned) == len(INSTANCED)
    for prim, line in zip(INSTANCED, warned):
        assert f"de-instanced {prim}: " in line and "stage-scope bake" in line
    reasons = {w.split(": ", 1)[0].removeprefix("de-instanced "): w.split(": ", 1)[1]
               for w in doc["warnings"] if w.startswith("de-instanced ")}
    assert sorted(reasons) == INSTANCED and doc["keptInstances"] == []
    for prim, why in reasons.items():   # each copy is opened for a mesh its rays reach (floor, neighbours)
        assert "is within reach of its rays" in why and why.split(" ", 3)[2].startswith("/World/"), why
    textures = [Path(m["texture"]) for m in doc["meshes"]]
    assert len(textures) == 2 * len(stagegen.SET_COPIES) + 1
    assert len({t.name for t in textures}) == len(textures) and all(t.is_file() for t in textures)

    baked = Usd.Stage.Open(str(out))
    assert not any(baked.GetPrimAtPath(p).IsInstance() for p in INSTANCED)
    assert baked.GetPrototypes() == []
    for item in de_instanced(baked):
        assert item["layer"] == baked.GetRootLayer().identifier
        assert Path(item["instancedIn"]) == crate_set
    inspect = run("inspect", out, "--json")
    assert inspect.returncode == 0, inspect.stderr
    opened = json.loads(inspect.stdout)["openedInstances"]
    assert [o["path"] for o in opened] == INSTANCED
    assert all(o["reason"] == reasons[o["path"]] for o in opened)   # inspect says why, as the bake did
    table = run("inspect", out)
    assert table.returncode == 0 and all(f"  {p}: stage-scope bake" in table.stdout for p in INSTANCED)

    check = run("check", out)
    assert check.returncode == 0, check.stdout + check.stderr
    ids = tmp_path / "ids.exr"
    render = run("render", out, "-o", ids, "--width", 240, "--aov", "primId", "--quiet")
    assert render.returncode == 0, render.stderr
    image = oiio.ImageInput.open(str(ids))
    try:
        prim_ids = image.read_image("float")[..., 0]
    finally:
        image.close()
    seen = set(np.unique(prim_ids[prim_ids >= 0]).astype(int))
    assert seen == set(range(len(textures))), "every mesh of every copy is in the frame"


def test_de_instanced_names_the_layer_of_another_tool(tmp_path):
    """A false over a true in a layer prtusd did not write: the reason names that layer."""
    base = Sdf.Layer.CreateNew(str(tmp_path / "base.usda"))
    proto = Sdf.CreatePrimInLayer(base, "/Proto")
    proto.specifier = Sdf.SpecifierDef
    for name in ("A", "B"):
        spec = Sdf.CreatePrimInLayer(base, f"/{name}")
        spec.specifier = Sdf.SpecifierDef
        spec.referenceList.Prepend(Sdf.Reference("", "/Proto"))
        spec.SetInfo("instanceable", True)
    base.Save()
    top = Sdf.Layer.CreateNew(str(tmp_path / "top.usda"))
    top.subLayerPaths.append("./base.usda")
    Sdf.CreatePrimInLayer(top, "/A").SetInfo("instanceable", False)
    top.Save()
    stage = Usd.Stage.Open(top)
    got = de_instanced(stage)
    assert [g["path"] for g in got] == ["/A"]
    assert got[0]["reason"] == f"instanceable = false authored in {top.identifier}"
    assert got[0]["instancedIn"] == base.identifier
