"""``prtusd uv``: lightmap UVs alone in an overlay, reused by a later bake."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner
from pxr import Sdf, Usd, UsdGeom

from prtusd.bake import pipeline
from prtusd.bake.plan import build_plan
from prtusd.bake.settings import UV_PRIMVAR, BakeSettings
from prtusd.cli import main
from prtusd.store.record import read_record
from prtusd.testing import meshes
from prtusd.testing.stages import StageBuilder
from prtusd.usd import schema

MESHES = ("/World/Floor", "/World/Box")
SMALL = dict(resolution=64, samples=4, bands=2)


def _stage(path):
    """A floor and a box on it, neither with UVs."""
    b = StageBuilder(path)
    b.mesh("Floor", meshes.plane(1.0))
    b.mesh("Box", meshes.box(0.25), translate=[0.0, 0.25, 0.0])
    b.dome()
    return b.save()


def _uv(src, out, *extra):
    res = CliRunner().invoke(main, ["uv", str(src), "-o", str(out), *extra])
    return res


def test_uv_writes_an_overlay_of_lightmap_uvs_that_a_bake_reuses(tmp_path):
    src = _stage(tmp_path / "in" / "scene.usda")
    before = src.read_bytes()
    out = tmp_path / "uv" / "scene_uv.usda"
    res = _uv(src, out, "--resolution", "64", "--json", "--quiet")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["format"] == "prtusd.uv/1" and doc["resolution"] == 64
    assert sorted(doc["generated"]) == sorted(MESHES) and doc["kept"] == []
    assert src.read_bytes() == before                                    # the input is never written

    layer = Sdf.Layer.FindOrOpen(str(out))
    assert list(layer.subLayerPaths) == ["../in/scene.usda"]
    assert all(spec.specifier == Sdf.SpecifierOver for spec in layer.rootPrims)
    stage = Usd.Stage.Open(str(out))
    for path in MESHES:
        prim = stage.GetPrimAtPath(path)
        pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(UV_PRIMVAR)
        corners = len(UsdGeom.Mesh(prim).GetFaceVertexIndicesAttr().Get())
        uv = np.asarray(pv.Get())
        assert pv.GetInterpolation() == UsdGeom.Tokens.faceVarying and uv.shape == (corners, 2)
        assert uv.min() >= 0.0 and uv.max() <= 1.0 and np.ptp(uv, axis=0).min() > 0.1
        info = schema.read_uv(prim)
        assert (info.primvar, info.resolution) == (UV_PRIMVAR, 64) and info.padding > 0

    # A bake of OUT at the size they were packed for takes them as they are.
    baked = tmp_path / "uv" / "baked.usda"
    result = pipeline.bake_stage(str(out), str(baked), BakeSettings.fixed(**SMALL))
    assert sorted(m.path for m in result.meshes) == sorted(MESHES)
    assert not any(m.uv_generated for m in result.meshes)
    record = read_record(baked)
    assert not any(record.prims[p].uv_generated for p in MESHES)
    baked_stage = Usd.Stage.Open(str(baked))
    for path in MESHES:
        name = schema.read_transfer(baked_stage.GetPrimAtPath(path)).uv_primvar
        got = UsdGeom.PrimvarsAPI(baked_stage.GetPrimAtPath(path)).GetPrimvar(name).Get()
        want = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(path)).GetPrimvar(UV_PRIMVAR).Get()
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    # The same bake of the stage without them generates its own.
    direct = pipeline.bake_stage(str(src), str(tmp_path / "direct" / "baked.usda"), BakeSettings.fixed(**SMALL))
    assert all(m.uv_generated for m in direct.meshes)

    # `prtusd uv` of OUT keeps what it has.
    again = _uv(out, tmp_path / "uv" / "again.usda", "--resolution", "64", "--json")
    assert again.exit_code == 0, again.output
    doc = json.loads(again.stdout)
    assert doc["generated"] == [] and sorted(doc["kept"]) == sorted(MESHES)


def test_default_sizes_are_the_bakes_so_a_default_bake_reuses_them(tmp_path):
    """Without --resolution each mesh is packed for the size a default bake gives it; the plan of a
    default bake of OUT (what `prtusd bake OUT` runs before tracing) generates no UVs."""
    src = _stage(tmp_path / "scene.usda")
    out = tmp_path / "uv" / "uv.usda"
    res = _uv(src, out, "--json", "--quiet")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["resolution"] is None and sorted(doc["generated"]) == sorted(MESHES)
    direct = build_plan(str(src), str(tmp_path / "d" / "baked.usda"), BakeSettings())
    assert doc["resolutions"] == {w.path: w.resolution for w in direct.work}
    assert len(set(doc["resolutions"].values())) == 2                    # floor and box get their own sizes
    plan = build_plan(str(out), str(tmp_path / "uv" / "baked.usda"), BakeSettings())
    assert all(not w.uv.generated for w in plan.work)
    assert {w.path: w.resolution for w in plan.work} == doc["resolutions"]
    # forced at a size the packing's padding is too thin for: the bake packs again
    small = build_plan(str(out), str(tmp_path / "uv" / "small.usda"), BakeSettings(resolution=48))
    assert all(w.uv.generated for w in small.work)


def test_uv_reports_refuses_bad_output_and_stays_quiet(tmp_path):
    src = _stage(tmp_path / "scene.usda")
    before = src.read_bytes()
    res = _uv(src, src)
    assert res.exit_code == 2 and "input" in res.output and src.read_bytes() == before
    res = _uv(src, tmp_path / "out.txt")
    assert res.exit_code == 2
    res = _uv(src, tmp_path / "o" / "uv.usda", "--resolution", "32")
    assert res.exit_code == 0, res.output
    assert "lightmap UVs for 2 mesh(es) at 32x32" in res.stderr
    res = _uv(src, tmp_path / "o" / "quiet.usda", "--resolution", "32", "--quiet")
    assert res.exit_code == 0 and res.output == ""
    assert not list((tmp_path / "o").glob(".*"))                         # no temporary left behind
