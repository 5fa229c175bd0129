"""``prtusd bake --scope asset`` on the bundled set: one bake per (asset, variant), instancing kept.

The five crates reference one asset (two looks); three are instanceable.
An asset-scope bake writes exactly one prt layer per look, prepends it on
every crate, opens no instance, keeps the prototype count, passes ``check``,
is fresh for ``inspect`` and the renderer, and renders every crate as a
stage-scope bake of the same set does up to the set's occlusion, which asset
scope leaves out (the neighbouring crates, and the floor under them).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.usd.overlay import de_instanced

REPO = Path(__file__).resolve().parents[1]
PRTUSD = [sys.executable, "-m", "prtusd"]
BAKE = ["--resolution", "32", "--samples", "16", "--bands", "3"]
CRATES = [f"/World/Crate_{i}" for i in range(1, 6)]


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("assetscope")
    for name in ("set.usda", "assets", "env"):
        src = REPO / "stages" / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, root / name)
    inputs = sorted(p for p in root.rglob("*") if p.is_file())
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs}
    asset = run("bake", root / "set.usda", "-o", root / "asset.usda", *BAKE, "--scope", "asset", "--json")
    assert asset.returncode == 0, asset.stderr
    nofloor = Sdf.Layer.CreateNew(str(root / "nofloor.usda"))      # the set without its floor
    nofloor.subLayerPaths.append("./set.usda")
    nofloor.defaultPrim = "World"
    nofloor.customLayerData = dict(Sdf.Layer.FindOrOpen(str(root / "set.usda")).customLayerData)
    Sdf.CreatePrimInLayer(nofloor, "/World/Floor").active = False
    nofloor.Save()
    for stage, out, extra in [("set", "stage", []), ("nofloor", "nf_asset", ["--scope", "asset"]),
                              ("nofloor", "nf_stage", []), ("nofloor", "nf_seed1", ["--seed", "1"])]:
        got = run("bake", root / f"{stage}.usda", "-o", root / f"{out}.usda", *BAKE, *extra)
        assert got.returncode == 0, got.stderr
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs} == before, "inputs never written"
    return root, json.loads(asset.stdout)


def test_instancing_kept_and_one_layer_per_asset_bake(baked):
    root, doc = baked
    source = Usd.Stage.Open(str(root / "set.usda"))
    out = Usd.Stage.Open(str(root / "asset.usda"))
    instances = [p for p in CRATES if source.GetPrimAtPath(p).IsInstance()]
    assert len(instances) == 3
    assert all(out.GetPrimAtPath(p).IsInstance() for p in instances)
    assert len(out.GetPrototypes()) == len(source.GetPrototypes()) == 2
    assert doc["openedInstances"] == [] and de_instanced(out) == []
    assert not any("prtusd-asset-" in w or "DomeLight" in w for w in doc["warnings"]), doc["warnings"]
    folder = root / "asset.textures"
    layers = sorted(p.name for p in folder.glob("*.prt.usda"))
    assert layers == ["crate.painted.prt.usda", "crate.wood.prt.usda"]
    for name in layers:                              # only overs, no sublayer, at the asset's own paths
        layer = Sdf.Layer.FindOrOpen(str(folder / name))
        assert list(layer.subLayerPaths) == []
        specs = []
        layer.Traverse("/", lambda p: specs.append(layer.GetObjectAtPath(p)))
        prims = [s for s in specs if isinstance(s, Sdf.PrimSpec)]
        assert prims and all(s.specifier == Sdf.SpecifierOver for s in prims)
        assert {str(s.path) for s in prims} >= {"/Crate", "/Crate/Geom/Body", "/Crate/Geom/Knob"}
    overlay = Sdf.Layer.FindOrOpen(str(root / "asset.usda"))
    for path in CRATES:
        spec = overlay.GetPrimAtPath(path)
        assert not spec.HasInfo("instanceable")
        refs = list(spec.referenceList.prependedItems)
        assert len(refs) == 1 and refs[0].primPath == Sdf.Path("/Crate")
        assert refs[0].assetPath.startswith("./asset.textures/crate.") and refs[0].assetPath.endswith(".prt.usda")
    # the floor (outside every asset) is baked in OUT itself, stage scope; the crates' records say asset
    floor = out.GetPrimAtPath("/World/Floor")
    assert floor.GetAttribute("prt:transfer:file").Get()
    assert "scope" not in json.loads(floor.GetAttribute("prt:bake:settings").Get())
    for path in CRATES:
        body = out.GetPrimAtPath(f"{path}/Geom/Body")
        assert json.loads(body.GetAttribute("prt:bake:settings").Get())["scope"] == "asset"
    # instances of one prototype share its textures
    files = {p: out.GetPrimAtPath(f"{p}/Geom/Body").GetAttribute("prt:transfer:file").Get().resolvedPath
             for p in CRATES}
    assert files["/World/Crate_1"] == files["/World/Crate_2"] == files["/World/Crate_4"]
    assert len({Path(f).parent for f in files.values()}) == 2


def test_check_and_inspect_say_fresh(baked):
    root, _ = baked
    check = run("check", root / "asset.usda")
    assert check.returncode == 0, check.stdout + check.stderr
    inspect = run("inspect", root / "asset.usda", "--json")
    assert inspect.returncode == 0, inspect.stderr
    doc = json.loads(inspect.stdout)
    assert doc["counts"] == {"fresh": 11, "missing": 0, "stale": 0, "unbaked": 0}
    assert all(m["prt"]["state"] == "fresh" for m in doc["meshes"])


def test_asset_record_judged_in_the_asset_alone(baked, tmp_path):
    """Moving a crate in the set keeps it fresh (its reach set is itself); editing the asset's
    geometry makes every copy of it stale."""
    root, _ = baked
    moved = Sdf.Layer.CreateNew(str(root / "moved.usda"))
    moved.subLayerPaths.append("./asset.usda")
    spec = Sdf.CreatePrimInLayer(moved, "/World/Crate_2")
    attr = Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3)
    attr.default = (-1.2, 0.0, -0.5)                            # next to Crate_1
    moved.Save()
    doc = json.loads(run("inspect", root / "moved.usda", "--json").stdout)
    states = {m["path"]: m["prt"]["state"] for m in doc["meshes"]}
    assert states["/World/Crate_2/Geom/Body"] == "fresh"
    payload = root / "assets" / "crate_payload.usda"
    text = payload.read_text()
    try:
        layer = Sdf.Layer.FindOrOpen(str(payload))
        body = layer.GetAttributeAtPath("/Crate/Geom/Body.points")
        body.default = [(x * 1.25, y, z) for x, y, z in body.default]
        layer.Save()
        doc = json.loads(run("inspect", root / "asset.usda", "--json").stdout)
        states = {m["path"]: m["prt"]["state"] for m in doc["meshes"]}
        assert {p: states[f"{p}/Geom/Body"] for p in CRATES} == dict.fromkeys(CRATES, "stale")
        assert states["/World/Floor"] == "stale"                 # the floor saw the crates
    finally:
        payload.write_text(text)
        Sdf.Layer.FindOrOpen(str(payload)).Reload(force=True)
    assert run("check", root / "asset.usda").returncode == 0


def test_asset_scope_refuses_bounces(baked):
    root, _ = baked
    got = run("bake", root / "set.usda", "-o", root / "x.usda", *BAKE, "--scope", "asset", "--bounces", "1")
    assert got.returncode == 2 and "--scope asset bakes T0 only" in got.stderr
    assert not (root / "x.usda").exists()


def _render(gl, stage):
    with Renderer(str(stage), RenderSettings(width=240, height=135, aov="primId"), None, gl=gl) as r:
        frame = r.render(None)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
        stale = list(frame.stale_prims) + list(frame.fallback_prims)
    return frame, ids, stale


def _relative_rmse(a, b, ids, crate) -> float:
    prim = a.aovs["primId"][..., 0]
    mask = np.isin(prim, [ids[f"{crate}/Geom/Body"], ids[f"{crate}/Geom/Knob"]]) & (a.color[..., 3] == 1)
    assert mask.sum() > 50, crate                                       # every crate is in the frame
    ca, cb = a.color[mask][:, :3], b.color[mask][:, :3]
    return float(np.sqrt(np.mean((ca - cb) ** 2)) / np.sqrt(np.mean(cb ** 2)))


def test_renders_every_crate_as_a_stage_scope_bake_does(baked, gl):
    """Asset scope leaves the set's occlusion out; the residual against stage scope is that occlusion.
    Without the floor the crates, 1.4 apart, still shade each other's sides (measured relative RMSE
    0.002-0.13, seed-to-seed 0.02-0.06): Crate_4, whose visible faces face away from every other crate,
    is within 1.5x the seed-to-seed RMSE, the rest within 0.2. With the floor, stage scope also shades
    the crates' lower hemisphere: a larger residual on every crate (measured 0.20-0.36)."""
    root, _ = baked
    nofloor = Usd.Stage.Open(str(root / "nf_asset.usda"))    # no mesh outside the assets: OUT bakes none
    assert de_instanced(nofloor) == [] and all(nofloor.GetPrimAtPath(c).IsInstance() for c in CRATES[:3])
    assert not any(nofloor.GetRootLayer().GetPrimAtPath(f"{c}/Geom/Body") for c in CRATES)
    frames = {}
    for name in ("asset", "stage", "nf_asset", "nf_stage", "nf_seed1"):
        frames[name] = _render(gl, root / f"{name}.usda")
        assert frames[name][2] == [], name                             # nothing stale or fallback
    for a, b in (("asset", "stage"), ("nf_asset", "nf_stage"), ("nf_seed1", "nf_stage")):
        assert frames[a][1] == frames[b][1]
        np.testing.assert_array_equal(frames[a][0].aovs["primId"], frames[b][0].aovs["primId"])
    for crate in CRATES:
        ids = frames["nf_asset"][1]
        residual = _relative_rmse(frames["nf_asset"][0], frames["nf_stage"][0], ids, crate)
        seeds = _relative_rmse(frames["nf_seed1"][0], frames["nf_stage"][0], ids, crate)
        assert seeds > 0.005, crate                                     # the bound means something
        assert residual <= (1.5 * seeds if crate == "/World/Crate_4" else 0.2), (crate, residual, seeds)
        floor = _relative_rmse(frames["asset"][0], frames["stage"][0], frames["asset"][1], crate)
        assert max(seeds, residual) < floor < 0.5, (crate, floor, residual)
