"""The overlay layer: composition, overs only, relative paths, metadata, instances, atomicity."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom

from prtusd.core.errors import PrtError
from prtusd.usd import overlay as L
from prtusd.usd import schema

QUAD_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)

AUTHORED_METADATA = """
    defaultPrim = "World"
    upAxis = "Z"
    metersPerUnit = 1
    timeCodesPerSecond = 48
    framesPerSecond = 24
    startTimeCode = 0
    endTimeCode = 10
"""

SCENE = """#usda 1.0
(
{metadata}
)

def Xform "World"
{{
    double3 xformOp:translate.timeSamples = {{ 0: (0, 0, 0), 10: (10, 0, 0) }}
    uniform token[] xformOpOrder = ["xformOp:translate"]

    def Mesh "Floor"
    {{
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 1, 2, 3]
        point3f[] points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
        texCoord2f[] primvars:st = [(0, 0), (1, 1)] (interpolation = "faceVarying")
        int[] primvars:st:indices = [0, 1, 1, 0]
    }}

    def Xform "Inst1" (
        instanceable = true
        prepend references = </Proto>
    )
    {{
    }}

    def Xform "Inst2" (
        instanceable = true
        prepend references = </Proto>
    )
    {{
    }}
}}

class Xform "Proto"
{{
    def Mesh "Box"
    {{
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 1, 2, 3]
        point3f[] points = [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    }}
}}
"""


def _write_scene(folder, authored=True, name="scene.usda"):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(SCENE.format(metadata=AUTHORED_METADATA if authored else ""))
    return path


def _record(out_dir, name="Floor"):
    return schema.TransferRecord(
        file=str(out_dir / f"{name}.exr"), bands=5, uv_primvar="prtUV", samples=64, seed=3,
        input_hash="h1", precision="half", settings={"samples": 64},
    )


def _bake_like(src, out):
    """What `prtusd bake` does to a layer: UVs, transfer, an opened instance."""
    ov = L.create_overlay(src, out)
    L.author_uv_primvar(ov, "/World/Floor", "prtUV", QUAD_UV, resolution=256, padding=3)
    L.author_transfer(ov, "/World/Floor", _record(out.parent))
    assert L.make_editable(ov, "/World/Inst1/Box") == ["/World/Inst1"]
    L.author_uv_primvar(ov, "/World/Inst1/Box", "prtUV", QUAD_UV, resolution=256, padding=3)
    L.author_transfer(ov, "/World/Inst1/Box", _record(out.parent, "Inst1_Box"))
    ov.save()
    return ov


# -- composition ---------------------------------------------------------------


def test_baked_overlay_composes(tmp_path):
    src = _write_scene(tmp_path / "in")
    out = tmp_path / "out" / "baked.usda"
    _bake_like(src, out)
    stage = Usd.Stage.Open(str(out))
    floor = stage.GetPrimAtPath("/World/Floor")
    pv = UsdGeom.PrimvarsAPI(floor).GetPrimvar("prtUV")
    assert pv.GetInterpolation() == UsdGeom.Tokens.faceVarying
    assert str(pv.GetTypeName()) == "texCoord2f[]"
    np.testing.assert_array_equal(np.array(pv.ComputeFlattened()), QUAD_UV)
    rec = schema.read_transfer(floor)
    assert (rec.bands, rec.uv_primvar, rec.uv_resolution, rec.uv_padding) == (5, "prtUV", 256, 3)
    assert rec.file_asset == "./Floor.exr" and rec.file == str(out.parent / "Floor.exr")
    # The source's own st is untouched.
    st = UsdGeom.PrimvarsAPI(floor).GetPrimvar("st")
    assert st.IsIndexed() and len(st.Get()) == 2


def test_overlay_holds_only_overs_and_a_relative_sublayer(tmp_path):
    src = _write_scene(tmp_path / "scenes" / "in")
    out = tmp_path / "renders" / "out" / "baked.usda"
    _bake_like(src, out)
    layer = Sdf.Layer.OpenAsAnonymous(str(out))
    assert list(layer.subLayerPaths) == ["../../scenes/in/scene.usda"]
    specs = []
    layer.Traverse(Sdf.Path.absoluteRootPath, lambda p: specs.append(p) if p.IsPrimPath() else None)
    assert specs, "the overlay has prim specs"
    for path in specs:
        spec = layer.GetPrimAtPath(path)
        assert spec.specifier == Sdf.SpecifierOver, path
        assert not spec.typeName, path
    assert out.read_text().startswith("#usda 1.0")
    # Relative paths: the whole tree moves and still composes, textures included.
    moved = tmp_path / "moved"
    shutil.copytree(tmp_path / "scenes", moved / "scenes")
    shutil.copytree(tmp_path / "renders", moved / "renders")
    stage = Usd.Stage.Open(str(moved / "renders" / "out" / "baked.usda"))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    assert rec.file == str(moved / "renders" / "out" / "Floor.exr")


def test_analytic_record_authors_the_empty_asset_and_its_decisions(tmp_path):
    """An analytic prim's "" file is authored as @@ (not anchored to ``./.``), in the saved text too."""
    import dataclasses
    import json

    src = _write_scene(tmp_path / "in")
    out = tmp_path / "out" / "baked.usda"
    ov = L.create_overlay(src, out)
    L.author_uv_primvar(ov, "/World/Floor", "prtUV", QUAD_UV, resolution=256, padding=3)
    decisions = {"mode": {"value": "analytic", "reason": "nothing occludes it"}, "bands": {"value": 3, "reason": "r"}}
    L.author_transfer(ov, "/World/Floor", dataclasses.replace(_record(out.parent), file="", mode="analytic",
                                                              decisions=json.dumps(decisions, indent=1)))
    ov.save()
    text = out.read_text()
    assert "asset prt:transfer:file = @@" in text and "asset prt:interreflection:file = @@" in text
    assert 'uniform token prt:transfer:mode = "analytic"' in text
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    assert rec.analytic and rec.file == "" and rec.file_asset == ""
    assert rec.decisions == schema.decisions_json(decisions) and rec.decisions_dict == decisions
    assert (rec.uv_resolution, rec.uv_padding) == (256, 3)
    # a texture-mode record must name its texture
    with pytest.raises(ValueError, match="file must name"):
        L.author_transfer(ov, "/World/Floor", dataclasses.replace(_record(out.parent), file=""))


def test_same_folder_paths_are_dot_relative(tmp_path, monkeypatch):
    src = _write_scene(tmp_path)
    ov = L.create_overlay(src, tmp_path / "out" / "baked.usda")
    assert list(ov.layer.subLayerPaths) == ["../scene.usda"]
    assert ov.asset_path(tmp_path / "out" / "a.exr") == "./a.exr"
    # Relative texture paths are relative to OUT's folder, whatever the cwd.
    monkeypatch.chdir(tmp_path)
    assert ov.asset_path("./baked.textures/a.exr") == "./baked.textures/a.exr"
    assert ov.asset_path("b.exr") == "./b.exr"
    assert ov.asset_path(tmp_path / "c.exr") == "../c.exr"


@pytest.mark.parametrize("authored", [True, False], ids=["authored", "fallback"])
def test_composed_metadata_matches_the_source(tmp_path, authored):
    src = _write_scene(tmp_path / "in", authored=authored)
    out = tmp_path / "out" / "baked.usda"
    L.create_overlay(src, out).save()
    a, b = Usd.Stage.Open(str(src)), Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(b) == UsdGeom.GetStageUpAxis(a)
    assert UsdGeom.GetStageMetersPerUnit(b) == UsdGeom.GetStageMetersPerUnit(a)
    assert b.GetDefaultPrim().GetPath() == a.GetDefaultPrim().GetPath() if authored else not b.HasDefaultPrim()
    for getter in ("GetTimeCodesPerSecond", "GetFramesPerSecond", "GetStartTimeCode", "GetEndTimeCode"):
        assert getattr(b, getter)() == getattr(a, getter)(), getter
    # Without the copied time-code rate USD would rescale IN's samples (48 → 24 per second).
    op = "xformOp:translate"
    for t in (0.0, 2.5, 10.0):
        va = a.GetPrimAtPath("/World").GetAttribute(op).Get(t)
        vb = b.GetPrimAtPath("/World").GetAttribute(op).Get(t)
        assert va == vb, t
    saved = Sdf.Layer.OpenAsAnonymous(str(out))
    source = Sdf.Layer.OpenAsAnonymous(str(src))
    for key in L.COPIED_METADATA:   # every key, tests/test_stage_metadata.py
        assert saved.pseudoRoot.HasInfo(key) == source.pseudoRoot.HasInfo(key), key
    assert all(saved.pseudoRoot.HasInfo(key) == authored for key in ("upAxis", "metersPerUnit", "startTimeCode"))
    if authored:
        assert UsdGeom.GetStageUpAxis(b) == "Z" and UsdGeom.GetStageMetersPerUnit(b) == 1.0


# -- the source is never written -----------------------------------------------


def test_source_bytes_and_mtime_unchanged(tmp_path):
    src = _write_scene(tmp_path / "in")
    past = 1_000_000_000
    os.utime(src, (past, past))
    before = src.read_bytes()
    _bake_like(src, tmp_path / "out" / "baked.usda")
    assert src.read_bytes() == before and src.stat().st_mtime == past
    assert sorted(os.listdir(tmp_path / "in")) == ["scene.usda"]


def test_output_that_is_an_input_layer_is_refused(tmp_path):
    src = _write_scene(tmp_path)
    top = tmp_path / "top.usda"
    top.write_text('#usda 1.0\n(\n    subLayers = [@./scene.usda@]\n)\n')
    ref = tmp_path / "ref.usda"
    ref.write_text('#usda 1.0\ndef "A" (\n    prepend payload = @./scene.usda@</World>\n)\n{\n}\n')
    for check in (L.create_overlay, L.check_output_path):
        with pytest.raises(PrtError, match="input"):
            check(src, src)
        with pytest.raises(PrtError, match="input"):
            check(top, tmp_path / "scene.usda")
        with pytest.raises(PrtError, match="input"):
            check(ref, tmp_path / "scene.usda")
    L.check_output_path(top, tmp_path / "baked.usda")  # a fresh name passes


@pytest.mark.parametrize("case", ["missing", "unparsable", "suffix", "folder"])
def test_bad_paths_are_prt_errors(tmp_path, case):
    src = _write_scene(tmp_path)
    out = tmp_path / "out.usda"
    if case == "missing":
        src = tmp_path / "nope.usda"
    elif case == "unparsable":
        src.write_text("#usda 1.0\ndef Mesh {{{ broken")
    elif case == "suffix":
        out = tmp_path / "out.usdz"             # .usda/.usd/.usdc only: a package is `prtusd package`'s
    else:
        (tmp_path / "blocker").write_text("a file")
        out = tmp_path / "blocker" / "out.usda"
    with pytest.raises(PrtError) as info:
        L.create_overlay(src, out)
    assert "\n" not in str(info.value)
    with pytest.raises(PrtError):
        L.check_output_path(src, out)
    if case == "unparsable":
        assert "scene.usda:2" in str(info.value) and "Error in" not in str(info.value)


def test_missing_output_folder_is_created_only_by_save(tmp_path):
    out = tmp_path / "new" / "deeper" / "o.usda"
    ov = L.create_overlay(_write_scene(tmp_path), out)
    assert not (tmp_path / "new").exists()
    ov.save()
    assert out.is_file()


# -- authoring helpers ---------------------------------------------------------


def test_instanceable_override_gives_one_instance_its_own_primvar(tmp_path):
    src = _write_scene(tmp_path / "in")
    out = tmp_path / "out" / "baked.usda"
    ov = L.create_overlay(src, out)
    assert ov.prim("/World/Inst1/Box").IsInstanceProxy()
    assert L.set_instanceable_off(ov, "/World/Inst1") == ["/World/Inst1"]
    assert L.set_instanceable_off(ov, "/World/Inst1") == [], "idempotent"
    assert ov.opened_instances == ["/World/Inst1"]
    L.author_uv_primvar(ov, "/World/Inst1/Box", "prtUV", QUAD_UV, resolution=64, padding=2)
    ov.save()
    saved = Sdf.Layer.OpenAsAnonymous(str(out))
    spec = saved.GetPrimAtPath("/World/Inst1")
    assert spec.HasInfo("instanceable") and spec.GetInfo("instanceable") is False
    stage = Usd.Stage.Open(str(out))
    box1, box2 = stage.GetPrimAtPath("/World/Inst1/Box"), stage.GetPrimAtPath("/World/Inst2/Box")
    assert not box1.IsInstanceProxy() and box2.IsInstanceProxy()
    assert UsdGeom.PrimvarsAPI(box1).HasPrimvar("prtUV")
    assert not UsdGeom.PrimvarsAPI(box2).HasPrimvar("prtUV")
    assert stage.GetPrimAtPath("/World/Inst2").IsInstance()


def test_make_editable_is_a_no_op_outside_instances(tmp_path):
    ov = L.create_overlay(_write_scene(tmp_path), tmp_path / "o.usda")
    assert L.make_editable(ov, "/World/Floor") == []
    assert ov.opened_instances == []


def test_uv_primvar_overrides_an_indexed_source_primvar(tmp_path):
    ov = L.create_overlay(_write_scene(tmp_path), tmp_path / "o.usda")
    uv = QUAD_UV[::-1].copy()
    L.author_uv_primvar(ov, "/World/Floor", "st", uv, resolution=64, padding=2)
    pv = UsdGeom.PrimvarsAPI(ov.prim("/World/Floor")).GetPrimvar("st")
    assert not pv.IsIndexed()  # IN's indices would re-index our corners
    np.testing.assert_array_equal(np.array(pv.ComputeFlattened()), uv)


def test_uv_of_wrong_length_is_refused(tmp_path):
    ov = L.create_overlay(_write_scene(tmp_path), tmp_path / "o.usda")
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        L.author_uv_primvar(ov, "/World/Floor", "prtUV", QUAD_UV[:3], resolution=64, padding=2)
    with pytest.raises(ValueError, match="no prim"):
        L.author_transfer(ov, "/World/Nope", _record(tmp_path))


def test_save_to_writes_a_caller_temporary_and_only_in_outs_folder(tmp_path):
    from prtusd.core.output import OutputSet

    out = tmp_path / "o.usda"
    ov = L.create_overlay(_write_scene(tmp_path / "in"), out)
    with pytest.raises(ValueError, match="OUT's folder"):
        ov.save_to(tmp_path / "elsewhere" / "o.usda")
    with OutputSet() as outputs:
        tmp = outputs.temp(out)
        ov.save_to(tmp)
        assert tmp.is_file() and not out.exists()
        outputs.commit()
    saved = Sdf.Layer.OpenAsAnonymous(str(out))
    assert list(saved.subLayerPaths) == ["./in/scene.usda"]


# -- atomic saves --------------------------------------------------------------


def test_output_appears_only_at_rename(tmp_path, monkeypatch):
    src = _write_scene(tmp_path / "in")
    out = tmp_path / "out" / "baked.usda"
    ov = L.create_overlay(src, out)
    seen = []
    real_replace = os.replace

    def replace(a, b):
        seen.append((os.path.exists(a), os.path.exists(b)))
        real_replace(a, b)

    monkeypatch.setattr(os, "replace", replace)
    ov.save()
    assert seen == [(True, False)]  # temp written, OUT absent until the rename
    assert sorted(os.listdir(out.parent)) == ["baked.usda"]


def test_failure_mid_save_leaves_no_file_and_no_temp(tmp_path, monkeypatch):
    src = _write_scene(tmp_path / "in")
    out = tmp_path / "out" / "baked.usda"
    ov = L.create_overlay(src, out)
    L.author_uv_primvar(ov, "/World/Floor", "prtUV", QUAD_UV, resolution=64, padding=2)

    def partial(layer, path):
        path.write_text("#usda 1.0\nover")  # half a layer, then the disk fills
        raise PrtError(f"cannot write layer {path}")

    monkeypatch.setattr(L, "_export_layer", partial)
    with pytest.raises(PrtError):
        ov.save()
    assert os.listdir(out.parent) == []


def test_make_editable_opens_nested_instances_outermost_first(tmp_path):
    src = tmp_path / "nested.usda"
    src.write_text("""#usda 1.0
def Xform "World"
{
    def Xform "A" (
        instanceable = true
        prepend references = </ProtoA>
    )
    {
    }
}

class Xform "ProtoA"
{
    def Xform "B" (
        instanceable = true
        prepend references = </ProtoB>
    )
    {
    }
}

class Xform "ProtoB"
{
    def Mesh "Mesh"
    {
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 1, 2, 3]
        point3f[] points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    }
}
""")
    ov = L.create_overlay(src, tmp_path / "o.usda")
    assert ov.prim("/World/A/B/Mesh").IsInstanceProxy()
    assert L.make_editable(ov, "/World/A/B/Mesh") == ["/World/A", "/World/A/B"]
    L.author_uv_primvar(ov, "/World/A/B/Mesh", "prtUV", QUAD_UV, resolution=64, padding=2)
    assert UsdGeom.PrimvarsAPI(ov.prim("/World/A/B/Mesh")).HasPrimvar("prtUV")
    # The inner instance given directly (scene.py's nearest instance root)
    # opens the outer one first; the authoring helpers open on their own.
    for call in (lambda o: L.set_instanceable_off(o, "/World/A/B"),
                 lambda o: L.author_transfer(o, "/World/A/B/Mesh", _record(tmp_path))):
        ov = L.create_overlay(src, tmp_path / "o.usda")
        call(ov)
        assert ov.opened_instances == ["/World/A", "/World/A/B"]
        assert not ov.prim("/World/A/B/Mesh").IsInstanceProxy()
