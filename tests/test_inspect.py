"""``prtusd inspect``: the document on hand-baked stages (fresh, stale, missing, unbaked) and the CLI.

A *hand bake* (:func:`prtusd.testing.bakes.hand_bake`) writes what ``prtusd bake``
writes — an overlay with a faceVarying UV primvar, an SH texture per mesh and
``PrtTransferAPI`` with the input hash computed by the bake's own functions —
without tracing rays, so these tests do not depend on the bake running.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Gf, Sdf, UsdGeom, Vt

from prtusd.cli import main
from prtusd.store import textures
from prtusd.store import textures as textures_m
from prtusd.testing.bakes import (
    BANDS,
    DECISIONS,
    RES,
    UV_PRIMVAR,
    edit_layer,
    hand_bake,
    move_sphere,
)
from prtusd.tools import inspect_table, inspection
from prtusd.usd import schema


@pytest.fixture
def small_scene(sphere_over_plane) -> Path:
    return sphere_over_plane(segments=8, rings=4)


@pytest.fixture
def baked(small_scene, stage_dir):
    out = stage_dir / "out" / "baked.usda"
    files = hand_bake(small_scene, out)
    return small_scene, out, files


def by_path(doc) -> dict[str, dict]:
    return {m["path"]: m for m in doc["meshes"]}


# --------------------------------------------------------------------------
# states


def test_fresh_document(baked):
    _src, out, files = baked
    doc = inspection.inspect_stage(out)
    meshes = by_path(doc)
    assert set(meshes) == {"/World/Floor", "/World/Sphere"}
    assert doc["counts"] == {"fresh": 2, "stale": 0, "missing": 0, "unbaked": 0}
    for path, m in meshes.items():
        assert m["state"] == "fresh" and m["reason"] is None
        t0 = m["prt"]["transfer"]
        assert t0["asset"] == f"./baked.textures/{files[path].name}"   # as authored, relative
        assert t0["file"] == str(files[path]) and t0["exists"]         # resolved, absolute
        assert (t0["width"], t0["height"], t0["channels"]) == (RES, RES, BANDS ** 2)
        assert t0["precision"] == "half" and t0["headerBands"] == BANDS and t0["kind"] == "transfer"
        # half: 2 bytes per channel, the paper's in-memory measure
        assert t0["textureBytes"] == RES * RES * BANDS ** 2 * 2 == m["textureBytes"]
        assert t0["fileBytes"] == os.path.getsize(files[path]) == m["fileBytes"]
        assert m["uv"]["primvar"] == UV_PRIMVAR and m["uv"]["lengthOk"] is True
        assert m["uv"]["count"] == m["corners"] and m["uv"]["interpolation"] == "faceVarying"
        assert m["prt"]["bands"] == BANDS and m["prt"]["samples"] == 8
    assert meshes["/World/Floor"]["triangles"] == 2
    assert meshes["/World/Sphere"]["triangles"] > 2
    assert meshes["/World/Floor"]["materials"][0]["path"] == "/World/Looks/FloorMat"
    assert meshes["/World/Floor"]["materials"][0]["diffuseColor"] == [0.8, 0.8, 0.8]
    assert doc["textureBytes"] == 2 * RES * RES * BANDS ** 2 * 2
    assert doc["fileBytes"] == sum(os.path.getsize(f) for f in files.values())
    assert doc["dome"]["path"] == "/World/DomeLight" and doc["dome"]["default"] is False
    assert [c["path"] for c in doc["cameras"]] == ["/World/Camera"]
    json.dumps(doc)  # JSON-able as it is


def test_float_precision_counts_four_bytes(small_scene, stage_dir):
    out = stage_dir / "f" / "baked.usda"
    hand_bake(small_scene, out, precision="float", bands=3)
    m = by_path(inspection.inspect_stage(out))["/World/Floor"]
    assert m["prt"]["transfer"]["precision"] == "float"
    assert m["textureBytes"] == RES * RES * 9 * 4


def test_stale_after_source_geometry_moves(baked):
    src, out, _files = baked
    move_sphere(src)
    doc = inspection.inspect_stage(out)
    # the sphere moved; the floor's occluder moved: both textures are stale
    assert doc["counts"]["stale"] == 2 and doc["counts"]["fresh"] == 0
    for m in doc["meshes"]:
        assert m["state"] == "stale" and "input hash differs" in m["reason"]


def test_stale_after_uv_edit_only_affects_that_mesh(baked):
    _src, out, _files = baked

    def edit(stage):
        pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/Floor")).GetPrimvar(UV_PRIMVAR)
        uv = np.asarray(pv.Get(), np.float32) * 0.5
        pv.Set(Vt.Vec2fArray.FromNumpy(uv))
    edit_layer(out, edit)
    meshes = by_path(inspection.inspect_stage(out))
    assert meshes["/World/Floor"]["state"] == "stale"
    assert meshes["/World/Sphere"]["state"] == "fresh"


def test_stale_after_settings_edit(baked):
    _src, out, _files = baked

    def edit(stage):
        attr = stage.GetPrimAtPath("/World/Sphere").GetAttribute(schema.BAKE_SETTINGS)
        settings = json.loads(attr.Get())
        settings["samples"] = 16
        attr.Set(schema.settings_json(settings))
    edit_layer(out, edit)
    assert by_path(inspection.inspect_stage(out))["/World/Sphere"]["state"] == "stale"


def test_wrong_length_uv_is_stale_with_reason(baked):
    _src, out, _files = baked

    def edit(stage):
        pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/Sphere")).GetPrimvar(UV_PRIMVAR)
        pv.Set(Vt.Vec2fArray.FromNumpy(np.zeros((5, 2), np.float32)))
    edit_layer(out, edit)
    m = by_path(inspection.inspect_stage(out))["/World/Sphere"]
    assert m["state"] == "stale" and UV_PRIMVAR in m["reason"]
    assert m["uv"]["lengthOk"] is False and m["uv"]["count"] == 5


def test_missing_texture(baked):
    _src, out, files = baked
    files["/World/Floor"].unlink()
    doc = inspection.inspect_stage(out)
    meshes = by_path(doc)
    floor = meshes["/World/Floor"]
    assert floor["state"] == "missing" and "not found" in floor["reason"]
    assert floor["prt"]["transfer"]["exists"] is False
    assert floor["textureBytes"] == 0 and floor["fileBytes"] == 0
    assert meshes["/World/Sphere"]["state"] == "fresh"
    assert doc["counts"] == {"fresh": 1, "stale": 0, "missing": 1, "unbaked": 0}
    assert doc["fileBytes"] == os.path.getsize(files["/World/Sphere"])


def test_unreadable_texture_is_missing(baked):
    _src, out, files = baked
    files["/World/Floor"].write_bytes(b"not an exr")
    floor = by_path(inspection.inspect_stage(out))["/World/Floor"]
    assert floor["state"] == "missing" and "cannot be read" in floor["reason"]


def test_unbaked_mesh(small_scene, stage_dir):
    out = stage_dir / "u" / "baked.usda"
    hand_bake(small_scene, out, only=["/World/Sphere"])
    doc = inspection.inspect_stage(out)
    floor = by_path(doc)["/World/Floor"]
    assert floor["state"] == "unbaked" and floor["prt"] is None
    assert floor["uv"]["primvar"] is None and floor["uv"]["present"] is False
    assert floor["textureBytes"] == 0
    assert doc["counts"] == {"fresh": 1, "stale": 0, "missing": 0, "unbaked": 1}
    # an unbaked source stage: every mesh unbaked, no bytes
    src_doc = inspection.inspect_stage(small_scene)
    assert src_doc["counts"]["unbaked"] == 2 and src_doc["textureBytes"] == 0


def test_interreflection_texture_is_reported_and_counted(baked):
    _src, out, files = baked
    t1 = files["/World/Sphere"].with_name("World_Sphere.interreflection.exr")
    textures.write_sh_texture(t1, np.zeros((RES, RES, BANDS ** 2, 3), np.float32), bands=BANDS,
                              kind="interreflection")

    def edit(stage):
        stage.GetPrimAtPath("/World/Sphere").GetAttribute(schema.INTERREFLECTION_FILE).Set(
            Sdf.AssetPath(f"./baked.textures/{t1.name}"))
    edit_layer(out, edit)
    m = by_path(inspection.inspect_stage(out))["/World/Sphere"]
    ir = m["prt"]["interreflection"]
    assert ir["channels"] == 3 * BANDS ** 2 and ir["kind"] == "interreflection"
    assert ir["state"] == "stale" and "inputHash is empty" in ir["reason"]   # a hand bake writes no T1 hash
    assert m["textureBytes"] == RES * RES * BANDS ** 2 * 2 * (1 + 3)
    assert m["state"] == "fresh"  # T0's state; T1 does not change it


def test_judged_at_the_bake_time_unless_told(small_scene, stage_dir):
    def animate(stage):
        op = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Sphere")).GetOrderedXformOps()[0]
        rest = op.Get()
        op.GetAttr().Clear()
        op.Set(rest, 0.0)
        op.Set(rest + Gf.Vec3d(0.0, 0.5, 0.0), 10.0)
    edit_layer(small_scene, animate)
    out = stage_dir / "t" / "baked.usda"
    hand_bake(small_scene, out, time=10.0)
    assert by_path(inspection.inspect_stage(out))["/World/Sphere"]["prt"]["bakeTime"] == 10.0
    # default: each texture at its own bake time → fresh
    assert inspection.inspect_stage(out)["counts"]["fresh"] == 2
    assert inspection.inspect_stage(out, time=10.0)["counts"]["fresh"] == 2
    # at time 0 the sphere is elsewhere: both stale (the floor's occluder moved)
    doc = inspection.inspect_stage(out, time=0.0)
    assert doc["counts"]["stale"] == 2
    assert "at time 0" in by_path(doc)["/World/Sphere"]["reason"]


def test_texture_header_agrees_with_full_read(baked):
    _src, _out, files = baked
    path = files["/World/Sphere"]
    header = textures_m.read_texture_header(path)
    full = textures.read_sh_texture(path)
    assert (header.width, header.height, header.channels) == (full.width, full.height, full.channels)
    assert header.precision == full.precision and header.bands == full.bands
    assert header.texture_bytes == full.texture_bytes
    assert header.channel_names == tuple(textures.channel_names(BANDS))


def test_human_bytes():
    assert inspect_table.human_bytes(512) == "512 B"
    assert inspect_table.human_bytes(1536) == "1.5 KiB"
    assert inspect_table.human_bytes(3 * 1024 ** 2) == "3.0 MiB"


# --------------------------------------------------------------------------
# modes, bytes and decisions

@pytest.fixture
def analytic_floor(small_scene, stage_dir):
    """The floor analytic (no texture), the sphere textured with every decision recorded."""
    out = stage_dir / "a" / "baked.usda"
    files = hand_bake(small_scene, out, analytic=("/World/Floor",),
                      decisions={"/World/Sphere": DECISIONS,
                                 "/World/Floor": {"mode": {"value": "analytic", "reason": "nothing occludes it"}}})
    return small_scene, out, files


def test_analytic_prim_is_fresh_with_no_texture_and_no_bytes(analytic_floor):
    _src, out, files = analytic_floor
    assert set(files) == {"/World/Sphere"}
    doc = inspection.inspect_stage(out)
    floor, sphere = by_path(doc)["/World/Floor"], by_path(doc)["/World/Sphere"]
    assert floor["state"] == "fresh" and floor["reason"] is None      # not "missing"
    assert floor["prt"]["mode"] == "analytic" and floor["prt"]["transfer"] is None
    assert floor["prt"]["bands"] == BANDS and floor["prt"]["precision"] == "half"
    assert floor["transferBytes"] == floor["interreflectionBytes"] == floor["textureBytes"] == 0
    assert floor["fileBytes"] == 0
    assert sphere["prt"]["mode"] == "texture"
    t0_bytes = textures.texture_bytes(RES, RES, BANDS ** 2, "half")   # w·h·channels·2
    assert sphere["transferBytes"] == sphere["textureBytes"] == t0_bytes and sphere["interreflectionBytes"] == 0
    assert doc["transferBytes"] == doc["textureBytes"] == t0_bytes and doc["interreflectionBytes"] == 0
    assert doc["counts"] == {"fresh": 2, "stale": 0, "missing": 0, "unbaked": 0}
    assert doc["modeCounts"] == {"texture": 1, "analytic": 1}


def test_analytic_prim_goes_stale_when_its_occluders_move(analytic_floor):
    src, out, _files = analytic_floor
    move_sphere(src)
    floor = by_path(inspection.inspect_stage(out))["/World/Floor"]
    assert floor["state"] == "stale" and "input hash differs" in floor["reason"]


def test_t0_and_t1_bytes_are_given_apart(baked):
    _src, out, files = baked
    t1 = files["/World/Sphere"].with_name("World_Sphere.interreflection.exr")
    textures.write_sh_texture(t1, np.zeros((RES, RES, BANDS ** 2, 3), np.float32), bands=BANDS,
                              kind="interreflection", precision="float")
    edit_layer(out, lambda stage: stage.GetPrimAtPath("/World/Sphere").GetAttribute(
        schema.INTERREFLECTION_FILE).Set(Sdf.AssetPath(f"./baked.textures/{t1.name}")))
    doc = inspection.inspect_stage(out)
    m = by_path(doc)["/World/Sphere"]
    t0_bytes = RES * RES * BANDS ** 2 * 2                              # half
    t1_bytes = RES * RES * 3 * BANDS ** 2 * 4                          # RGB, float
    assert (m["transferBytes"], m["interreflectionBytes"], m["textureBytes"]) == (t0_bytes, t1_bytes,
                                                                                 t0_bytes + t1_bytes)
    assert doc["transferBytes"] == 2 * t0_bytes and doc["interreflectionBytes"] == t1_bytes
    assert doc["textureBytes"] == 2 * t0_bytes + t1_bytes


def test_decisions_are_in_the_document_and_one_line_each(analytic_floor):
    _src, out, _files = analytic_floor
    doc = inspection.inspect_stage(out)
    sphere = by_path(doc)["/World/Sphere"]
    assert sphere["prt"]["decisions"] == DECISIONS
    lines = inspect_table.decision_lines(sphere["prt"]["decisions"])
    assert lines == [
        "bands 2 (error 0.61 % ≤ 1 %, max 5): smallest B whose truncation error is under the target",
        f"resolution {RES} (area 100, density 93.1): area times texel density",
        "mode texture: the sphere occludes it",
        "samples 6.5 (mean rays per texel, cap 8, tolerance 0.005, 19 % of the cap saved): standard error met",
        "precision half: every value fits half",
        "interreflection off: changes the result by 0.1 %, under 1 %",
    ]
    table = inspect_table.format_table(doc)
    assert "decisions" in table.splitlines()
    for line in lines:
        assert f"    {line}" in table
    assert "    mode analytic: nothing occludes it" in table


def test_decision_lines_tolerate_missing_keys_and_empty():
    assert inspect_table.decision_lines({}) == [] and inspect_table.decision_lines(None) == []
    assert inspect_table.decision_lines({"bands": {"value": 3}, "extra": {"value": True, "k": 2, "reason": "r"},
                                      "odd": 7}) == ["bands 3", "extra on (k 2): r", "odd 7"]
    assert inspect_table.decision_lines({"bands": {"value": 3, "error": 0.02, "target": 0.01, "reason": "cap"}}) \
        == ["bands 3 (error 2 % > 1 %): cap"]


def test_invalid_decisions_json_is_reported_not_raised(baked):
    _src, out, _files = baked
    edit_layer(out, lambda stage: stage.GetPrimAtPath("/World/Sphere").GetAttribute(
        schema.BAKE_DECISIONS).Set("{not json"))
    doc = inspection.inspect_stage(out)
    prt = by_path(doc)["/World/Sphere"]["prt"]
    assert prt["decisions"] is None and "not a JSON object" in prt["decisionsError"]
    assert by_path(doc)["/World/Floor"]["prt"]["decisions"] == {}     # none recorded
    assert "/World/Sphere: prt:bake:decisions is not a JSON object" in inspect_table.format_table(doc)


def test_layer_from_before_mode_inspects_as_texture(baked):
    _src, out, _files = baked

    def edit(stage):
        for path in ("/World/Floor", "/World/Sphere"):
            prim = stage.GetPrimAtPath(path)
            prim.RemoveProperty(schema.TRANSFER_MODE)
            prim.RemoveProperty(schema.BAKE_DECISIONS)
    edit_layer(out, edit)
    doc = inspection.inspect_stage(out)
    assert {m["prt"]["mode"] for m in doc["meshes"]} == {"texture"}
    assert doc["counts"]["fresh"] == 2 and doc["modeCounts"] == {"texture": 2, "analytic": 0}


def test_cli_table_shows_mode_and_bytes(analytic_floor):
    _src, out, _files = analytic_floor
    result = CliRunner().invoke(main, ["inspect", str(out)])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    def cells(line):  # columns are at least two spaces apart; a cell ("prtUV ok", "0 B") has one
        return re.split(r" {2,}", line.strip())

    header = cells(next(ln for ln in lines if ln.startswith("MESH")))
    assert header[3] == "MODE" and {"T0BYTES", "T1BYTES", "TEXBYTES"} <= set(header)
    floor = dict(zip(header, cells(next(ln for ln in lines if ln.startswith("/World/Floor ")))))
    sphere = dict(zip(header, cells(next(ln for ln in lines if ln.startswith("/World/Sphere ")))))
    assert floor["MODE"] == "analytic" and floor["TEXTURE"] == "-" and floor["BANDS"] == str(BANDS)
    assert floor["T0BYTES"] == floor["T1BYTES"] == floor["TEXBYTES"] == "0 B"
    t0 = RES * RES * BANDS ** 2 * 2
    assert sphere["MODE"] == "texture" and sphere["TEXTURE"] == f"{RES}x{RES}"
    assert sphere["T0BYTES"] == inspect_table.human_bytes(t0) and sphere["T1BYTES"] == "0 B"
    assert f"({t0}: T0 {t0}, T1 0)" in result.stdout and "1 analytic (no texture)" in result.stdout
    doc = json.loads(CliRunner().invoke(main, ["inspect", str(out), "--json"]).stdout)
    assert by_path(doc)["/World/Floor"]["transferBytes"] == 0 and doc["transferBytes"] == t0


# --------------------------------------------------------------------------
# command line


def test_cli_json_matches_library(baked):
    _src, out, _files = baked
    result = CliRunner().invoke(main, ["inspect", str(out), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc == json.loads(json.dumps(inspection.inspect_stage(out)))


def test_cli_table_and_exit_zero_when_stale(baked):
    src, out, _files = baked
    move_sphere(src)
    result = CliRunner().invoke(main, ["inspect", str(out)])
    assert result.exit_code == 0  # inspect reports; check fails
    lines = result.stdout.splitlines()
    header = next(ln for ln in lines if ln.startswith("MESH"))
    assert "TEXBYTES" in header and "STATE" in header
    floor = next(ln for ln in lines if ln.startswith("/World/Floor "))
    assert floor.split()[-1] == "stale" and f"{RES}x{RES}" in floor
    assert any("/World/Floor: stale: input hash differs" in ln for ln in lines)
    assert "0 fresh, 2 stale, 0 missing, 0 unbaked" in result.stdout


def test_cli_missing_stage_exit_2(tmp_path):
    result = CliRunner().invoke(main, ["inspect", str(tmp_path / "nope.usda")])
    assert result.exit_code == 2
    assert result.stderr.strip().count("\n") == 0 and "does not exist" in result.stderr
