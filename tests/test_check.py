"""``prtusd check``: every prtusd rule on a clean stage and on the bad stage it exists for.

Each bad stage is a clean hand-baked stage (:func:`prtusd.testing.bakes.hand_bake`) with
one thing broken; the test asserts the finding of the rule named for it, and
that the clean stage has no finding at all (stock validators included).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest
from click.testing import CliRunner
from pxr import Sdf, UsdGeom, Vt

from prtusd.cli import main
from prtusd.store import textures
from prtusd.testing.bakes import (
    BANDS,
    DECISIONS,
    RES,
    UV_PRIMVAR,
    edit_layer,
    hand_bake,
    move_sphere,
)
from prtusd.core.progress import RecordingReporter
from prtusd.tools import check, check_rules
from prtusd.usd import compat, plugin, schema
from prtusd.usd.compat import UsdValidation

SPHERE, FLOOR = "/World/Sphere", "/World/Floor"


@pytest.fixture
def baked(sphere_over_plane, stage_dir):
    src = sphere_over_plane(segments=8, rings=4)
    out = stage_dir / "out" / "baked.usda"
    files = hand_bake(src, out)
    return src, out, files


def run(path):
    return CliRunner().invoke(main, ["check", str(path)])


def found(result: check.CheckResult, validator: str, path: str | None = None, severity: str = check.ERROR):
    return [f for f in result.findings if f.validator == validator and f.severity == severity
            and (path is None or f.path == path)]


def set_attr(out, prim_path, name, value):
    edit_layer(out, lambda stage: stage.GetPrimAtPath(prim_path).GetAttribute(name).Set(value))


# --------------------------------------------------------------------------
# clean


def test_clean_baked_stage_passes(baked):
    _src, out, _files = baked
    result = check.check_stage(out)
    assert result.findings == [] and result.ok and result.exit_code == 0
    assert result.unavailable == []  # every stock validator exists in the pinned usd-core
    assert set(check.STOCK_VALIDATORS) <= set(result.validators)
    assert {r.name for r in check_rules.RULES} <= set(result.validators)
    cli = run(out)
    assert cli.exit_code == 0
    assert cli.stdout.strip().splitlines() == [result.summary()]
    assert "0 errors, 0 warnings" in cli.stdout


def test_rules_are_registered_usd_validators():
    check.register_validators()
    check.register_validators()  # idempotent
    registry = UsdValidation.ValidationRegistry()
    names = {m.name for m in registry.GetValidatorMetadataForKeyword(check_rules.KEYWORD)}
    assert {r.name for r in check_rules.RULES} <= names
    for rule in check_rules.RULES:
        assert rule.name.startswith("prtusd:") and rule.doc.endswith(".")
        meta = registry.GetOrLoadValidatorByName(rule.name).GetMetadata()
        assert meta.doc == rule.doc
        if rule.scope == "prim":
            assert list(meta.GetSchemaTypes()) == [plugin.TYPE_NAME]     # the TfType name, as USD's own


# --------------------------------------------------------------------------
# one bad stage per rule


def test_missing_texture(baked):
    _src, out, files = baked
    files[FLOOR].unlink()
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferTextureResolves", FLOOR)
    assert "not found" in f.message and files[FLOOR].name in f.message
    assert not found(result, "prtusd:TransferTextureResolves", SPHERE)
    cli = run(out)
    assert cli.exit_code == 1
    assert f"ERROR {FLOOR}: " in cli.stdout and "[prtusd:TransferTextureResolves]" in cli.stdout
    assert cli.stdout.strip().splitlines()[-1].startswith("check FAILED")


def test_wrong_channel_count(baked):
    _src, out, files = baked
    # a header that says 2 bands, with the 9 channels of 3 bands
    path = str(files[SPHERE])
    spec = oiio.ImageSpec(RES, RES, 9, "half")
    spec.channelnames = tuple(textures.channel_names(3))
    spec.attribute(textures.ATTR_BANDS, BANDS)
    spec.attribute(textures.ATTR_KIND, "transfer")
    spec.attribute(textures.ATTR_BASIS, textures.BASIS)
    img = oiio.ImageOutput.create(path)
    assert img.open(path, spec) and img.write_image(np.zeros((RES, RES, 9), np.float32))
    img.close()
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferChannelCount", SPHERE)
    assert "9 channels" in f.message and "4" in f.message
    assert {g.validator for g in result.errors} == {"prtusd:TransferChannelCount"}
    assert run(out).exit_code == 1


def test_header_bands_disagree(baked):
    _src, out, files = baked
    textures.write_sh_texture(files[SPHERE], np.zeros((RES, RES, 9), np.float32), bands=3)
    result = check.check_stage(out)
    assert found(result, "prtusd:TransferTextureHeader", SPHERE)
    assert found(result, "prtusd:TransferChannelCount", SPHERE)


def test_uv_primvar_wrong_length(baked):
    _src, out, _files = baked

    def edit(stage):
        pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(SPHERE)).GetPrimvar(UV_PRIMVAR)
        pv.Set(Vt.Vec2fArray.FromNumpy(np.full((5, 2), 0.5, np.float32)))
    edit_layer(out, edit)
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferUvPrimvar", SPHERE)
    assert "has 5 values" in f.message
    assert not found(result, "prtusd:TransferInputHash")  # reported once, by the UV rule
    assert run(out).exit_code == 1


def test_uv_primvar_missing_and_out_of_range(baked):
    _src, out, _files = baked
    set_attr(out, FLOOR, schema.UV_PRIMVAR, "noSuchPrimvar")

    def edit(stage):
        pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(SPHERE)).GetPrimvar(UV_PRIMVAR)
        uv = np.array(pv.Get(), np.float32)
        uv[0] = (1.5, np.nan)
        pv.Set(Vt.Vec2fArray.FromNumpy(uv))
    edit_layer(out, edit)
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferUvPrimvar", FLOOR)
    assert "does not exist" in f.message
    messages = " | ".join(f.message for f in found(result, "prtusd:TransferUvPrimvar", SPHERE))
    assert "NaN" in messages and "leaves [0, 1]" in messages


def test_stale_hash(baked):
    src, out, _files = baked
    move_sphere(src)
    result = check.check_stage(out)
    stale = found(result, "prtusd:TransferInputHash")
    assert {f.path for f in stale} == {FLOOR, SPHERE}
    assert all("stale" in f.message for f in stale)
    cli = run(out)
    assert cli.exit_code == 1 and "[prtusd:TransferInputHash]" in cli.stdout


@pytest.mark.parametrize("bands", [0, 17])
def test_bands_out_of_range(baked, bands):
    _src, out, _files = baked
    set_attr(out, SPHERE, schema.TRANSFER_BANDS, bands)
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferBands", SPHERE)
    assert repr(bands) in f.message and "1..16" in f.message
    # the other rules that need bands stay silent rather than repeat it
    assert {g.validator for g in result.errors} == {"prtusd:TransferBands"}
    assert run(out).exit_code == 1


def test_invalid_precision(baked):
    _src, out, _files = baked
    set_attr(out, SPHERE, schema.TRANSFER_PRECISION, "fp8")
    result = check.check_stage(out)
    assert found(result, "prtusd:TransferPrecision", SPHERE)


def test_incomplete_record(baked):
    _src, out, _files = baked
    edit_layer(out, lambda stage: stage.GetPrimAtPath(SPHERE).RemoveProperty(schema.BAKE_SEED))
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferAttributes", SPHERE)
    assert schema.BAKE_SEED in f.message


def test_kind_mismatch(baked):
    _src, out, files = baked
    textures.write_sh_texture(files[SPHERE], np.zeros((RES, RES, BANDS ** 2, 3), np.float32),
                              bands=BANDS, kind="interreflection")
    result = check.check_stage(out)
    assert any("prt:kind 'interreflection'" in f.message
               for f in found(result, "prtusd:TransferTextureHeader", SPHERE))


def test_warnings_alone_exit_zero(baked):
    _src, out, _files = baked
    # the files are half; claiming float is suspicious but renders
    set_attr(out, SPHERE, schema.TRANSFER_PRECISION, "float")
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferTextureHeader", SPHERE, severity=check.WARNING)
    assert "half" in f.message
    assert result.errors == [] and result.exit_code == 0
    cli = run(out)
    assert cli.exit_code == 0 and cli.stdout.startswith(f"WARNING {SPHERE}: ")


def test_schema_on_a_non_mesh(baked):
    _src, out, _files = baked

    def edit(stage):
        prim = stage.DefinePrim("/World/Looks/Odd", "Scope")
        prim.ApplyAPI(schema.SCHEMA_NAME)
    edit_layer(out, edit)
    assert found(check.check_stage(out), "prtusd:TransferOnMesh", "/World/Looks/Odd")


def test_stock_validators_run(baked):
    _src, out, _files = baked

    def edit(stage):  # a Gprim under a Gprim breaks usdGeom's encapsulation rule
        UsdGeom.Mesh.Define(stage, f"{SPHERE}/Nested")
    edit_layer(out, edit)
    result = check.check_stage(out)
    assert found(result, "usdGeomValidators:EncapsulationChecker", f"{SPHERE}/Nested")
    assert not check.check_stage(out, stock=False).errors


def test_crashing_rule_is_an_error_not_a_pass():
    def boom(_prim):
        raise RuntimeError("kaput")
        yield  # pragma: no cover

    issues = check._guarded(check_rules.Rule("prtusd:Boom", "Crashes.", boom), object())
    assert [i.severity for i in issues] == [check.ERROR]
    assert "internal error in prtusd:Boom" in issues[0].message and "kaput" in issues[0].message


def test_finding_line_format():
    f = check.Finding(path="/World/A", validator="prtusd:X", message="bad thing", severity=check.ERROR)
    assert f.line() == "ERROR /World/A: bad thing [prtusd:X]"


# --------------------------------------------------------------------------
# modes and decisions


@pytest.fixture
def analytic(sphere_over_plane, stage_dir):
    """The floor analytic (no texture), the sphere textured; both with decisions."""
    src = sphere_over_plane(segments=8, rings=4)
    out = stage_dir / "a" / "baked.usda"
    files = hand_bake(src, out, analytic=(FLOOR,),
                      decisions={SPHERE: DECISIONS, FLOOR: {"mode": {"value": "analytic", "reason": "unoccluded"}}})
    return src, out, files


def test_analytic_prim_is_accepted_without_a_texture(analytic):
    _src, out, files = analytic
    assert set(files) == {SPHERE}
    result = check.check_stage(out)
    assert result.findings == [] and result.ok
    assert {"prtusd:TransferMode", "prtusd:BakeDecisions"} <= set(result.validators)


def test_analytic_prim_goes_stale_like_a_texture(analytic):
    src, out, _files = analytic
    move_sphere(src)
    result = check.check_stage(out)
    assert {f.path for f in found(result, "prtusd:TransferInputHash")} == {FLOOR, SPHERE}


def test_analytic_prim_naming_a_texture_or_t1_is_an_error(analytic):
    _src, out, files = analytic
    set_attr(out, FLOOR, schema.TRANSFER_FILE, Sdf.AssetPath(f"./baked.textures/{files[SPHERE].name}"))
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferMode", FLOOR)
    assert "analytic prim has no texture" in f.message and files[SPHERE].name in f.message
    # reported once: the texture rules skip analytic prims
    assert {g.validator for g in result.errors} == {"prtusd:TransferMode"}
    set_attr(out, FLOOR, schema.TRANSFER_FILE, Sdf.AssetPath(""))
    set_attr(out, FLOOR, schema.INTERREFLECTION_FILE, Sdf.AssetPath("./t1.exr"))
    [f] = found(check.check_stage(out), "prtusd:TransferMode", FLOOR)
    assert "no inter-reflection texture" in f.message and "./t1.exr" in f.message


def test_analytic_prim_must_author_its_empty_file(analytic):
    _src, out, _files = analytic
    edit_layer(out, lambda stage: stage.GetPrimAtPath(FLOOR).RemoveProperty(schema.TRANSFER_FILE))
    [f] = found(check.check_stage(out), "prtusd:TransferAttributes", FLOOR)
    assert "prt:transfer:mode = 'analytic'" in f.message and schema.TRANSFER_FILE in f.message


def test_unknown_mode_is_an_error(analytic):
    _src, out, _files = analytic
    set_attr(out, SPHERE, schema.TRANSFER_MODE, "procedural")
    result = check.check_stage(out)
    [f] = found(result, "prtusd:TransferMode", SPHERE)
    assert "'procedural'" in f.message and "texture, analytic" in f.message
    assert run(out).exit_code == 1


def test_texture_mode_without_a_file_is_an_error(analytic):
    _src, out, _files = analytic
    set_attr(out, SPHERE, schema.TRANSFER_FILE, Sdf.AssetPath(""))
    [f] = found(check.check_stage(out), "prtusd:TransferMode", SPHERE)
    assert "names no texture" in f.message


def test_layer_from_before_mode_is_clean(baked):
    """A prim with a file and no mode / decisions attributes (the previous version's layer) is texture mode."""
    _src, out, files = baked

    def edit(stage):
        for path in (FLOOR, SPHERE):
            stage.GetPrimAtPath(path).RemoveProperty(schema.TRANSFER_MODE)
            stage.GetPrimAtPath(path).RemoveProperty(schema.BAKE_DECISIONS)
    edit_layer(out, edit)
    assert check.check_stage(out).findings == []
    files[FLOOR].unlink()  # and it still needs its texture
    assert found(check.check_stage(out), "prtusd:TransferTextureResolves", FLOOR)


@pytest.mark.parametrize("raw, says", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "not a JSON object"),
    ('{"bands":{"value":3},"mode":"texture"}', "bands, mode lack an object"),
])
def test_bad_decisions_are_a_warning(analytic, raw, says):
    _src, out, _files = analytic
    set_attr(out, SPHERE, schema.BAKE_DECISIONS, raw)
    result = check.check_stage(out)
    [f] = found(result, "prtusd:BakeDecisions", SPHERE, severity=check.WARNING)
    assert says in f.message
    assert result.errors == [] and result.exit_code == 0


# --------------------------------------------------------------------------
# command line


def test_cli_json(baked):
    _src, out, files = baked
    files[FLOOR].unlink()
    result = CliRunner().invoke(main, ["check", str(out), "--json"])
    assert result.exit_code == 1
    doc = json.loads(result.stdout)
    assert doc["ok"] is False and doc["errors"] >= 1
    assert {"severity": "ERROR", "path": FLOOR, "validator": "prtusd:TransferTextureResolves"}.items() <= \
        next(f for f in doc["findings"] if f["validator"] == "prtusd:TransferTextureResolves").items()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "prtusd", *args], capture_output=True, text=True, timeout=120)


def test_missing_stage_exit_2_one_line(tmp_path):
    proc = _cli("check", str(tmp_path / "nope.usda"))
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "does not exist" in proc.stderr


def test_unparsable_stage_exit_2(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\ndef Mesh \"A\" {{{ nonsense\n")
    proc = _cli("check", str(bad))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "could not be read" in proc.stderr


def test_bad_stage_exit_1_in_a_subprocess(baked):
    _src, out, _files = baked
    set_attr(out, SPHERE, schema.TRANSFER_BANDS, 17)
    proc = _cli("check", str(out))
    assert proc.returncode == 1
    assert f"ERROR {SPHERE}: {schema.TRANSFER_BANDS} is 17" in proc.stdout


# --------------------------------------------------------------------------
# end to end, once the bake runs


def test_real_bake_is_fresh_and_clean(sphere_over_plane, stage_dir):
    from prtusd.bake import pipeline
    from prtusd.bake import settings as bake
    from prtusd.tools import inspection

    src = sphere_over_plane(segments=8, rings=4)
    out = stage_dir / "real" / "baked.usda"
    pipeline.bake_stage(str(src), str(out), bake.BakeSettings(resolution=32, samples=8, bands=2, jobs=1))
    doc = inspection.inspect_stage(out)
    assert doc["counts"]["fresh"] == len(doc["meshes"]) == 2
    for m in doc["meshes"]:
        assert m["textureBytes"] == 32 * 32 * 4 * 2
    result = check.check_stage(out)
    assert result.errors == [], result.lines()
    move_sphere(src)
    assert check.check_stage(out).exit_code == 1


# --------------------------------------------------------------------------
# a usd-core whose Python has no UsdValidation validators (before 26.5)


def test_without_usd_validators_the_rules_run_alone_with_the_same_findings(baked, monkeypatch):
    src, out, files = baked
    files[FLOOR].unlink()
    move_sphere(src)
    set_attr(out, SPHERE, schema.TRANSFER_PRECISION, "fp8")
    with_usd = check.check_stage(out, stock=False)
    assert with_usd.usd_validators == compat.PYTHON_VALIDATORS
    monkeypatch.setattr(compat, "PYTHON_VALIDATORS", False)
    report = RecordingReporter()
    alone = check.check_stage(out, report=report)
    # the same rule functions on the same prims: the same findings, three rules' worth
    assert alone.findings == with_usd.findings
    assert {f.validator for f in alone.findings} >= {"prtusd:TransferTextureResolves", "prtusd:TransferInputHash",
                                                     "prtusd:TransferPrecision"}
    assert alone.validators == [rule.name for rule in check_rules.RULES]
    assert alone.unavailable == list(check.STOCK_VALIDATORS) and not alone.usd_validators
    assert report.warnings == [check.NO_USD_VALIDATORS]
    assert "USD's validators are not available on this usd-core" in check.NO_USD_VALIDATORS
    assert alone.to_dict()["usdValidators"] is False and alone.exit_code == 1

    cli = CliRunner().invoke(main, ["check", str(out), "--json"])
    doc = json.loads(cli.stdout)
    assert cli.exit_code == 1 and doc["usdValidators"] is False and doc["errors"] == len(alone.errors)
    assert cli.stderr.splitlines() == [f"prtusd: warning: {check.NO_USD_VALIDATORS}"]


def test_without_usd_validators_a_clean_stage_passes_with_the_one_warning(baked, monkeypatch):
    _src, out, _files = baked
    monkeypatch.setattr(compat, "PYTHON_VALIDATORS", False)
    report = RecordingReporter()
    result = check.check_stage(out, report=report)
    assert result.findings == [] and result.ok and report.warnings == [check.NO_USD_VALIDATORS]
    assert check.check_stage(out, stock=False, report=report).ok and len(report.warnings) == 1
