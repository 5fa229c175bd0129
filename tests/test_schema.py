"""PrtTransferAPI: generated files, registry definitions, authoring and reading.

The generated files are compared with what the running usd-core's
``usdGenSchema`` writes by content (every property's type, variability,
tokens, fallback and documentation), on any usd-core that can generate them
(:data:`GENERATES_FROM`; an older one must say that ``usdGenSchema``
failed); byte for byte only on :data:`GENERATED_WITH`, the usd-core that
wrote them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from pxr import Plug, Sdf, Tf, Usd, UsdGeom

import prtusd
from prtusd.core.errors import PrtError
from prtusd.usd import plugin, schema

# The schema table of docs/conventions.md: the contract the schema must keep.
DESIGN_ATTRIBUTES = {
    "prt:transfer:file": ("asset", Sdf.VariabilityVarying),
    "prt:transfer:bands": ("int", Sdf.VariabilityUniform),
    "prt:uvPrimvar": ("token", Sdf.VariabilityUniform),
    "prt:bake:samples": ("int", Sdf.VariabilityUniform),
    "prt:bake:seed": ("int", Sdf.VariabilityUniform),
    "prt:bake:inputHash": ("string", Sdf.VariabilityUniform),
    "prt:interreflection:file": ("asset", Sdf.VariabilityVarying),
    "prt:interreflection:inputHash": ("string", Sdf.VariabilityUniform),
    "prt:uv:resolution": ("int", Sdf.VariabilityUniform),
    "prt:uv:padding": ("int", Sdf.VariabilityUniform),
    "prt:bake:version": ("string", Sdf.VariabilityUniform),
    "prt:bake:settings": ("string", Sdf.VariabilityUniform),
    "prt:transfer:precision": ("string", Sdf.VariabilityUniform),
    "prt:transfer:mode": ("token", Sdf.VariabilityUniform),
    "prt:transfer:frame": ("token", Sdf.VariabilityUniform),
    "prt:bake:decisions": ("string", Sdf.VariabilityUniform),
    "prt:transfer:backFile": ("asset", Sdf.VariabilityVarying),
    "prt:interreflection:emissionFile": ("asset", Sdf.VariabilityVarying),
}

DECISIONS = {
    "bands": {"value": 4, "max": 5, "error": 0.0061, "target": 0.01,
              "light": {"path": "/World/DomeLight"}, "reason": "smallest B under the target"},
    "mode": {"value": "texture", "reason": "the sphere occludes it"},
    "interreflection": {"value": False, "reason": "changes the result by under the tolerance"},
}

ANALYTIC = {**dict(file="", bands=3, uv_primvar="prtUV", samples=64, seed=7, input_hash="sha256:feed",
                   precision="half", settings={"bands": 3}),
            "mode": "analytic", "decisions": {"mode": {"value": "analytic", "reason": "nothing occludes it"}}}

TRANSFER = dict(
    file="./mesh.exr",
    bands=5,
    uv_primvar="prtUV",
    samples=256,
    seed=7,
    input_hash="sha256:0123abcd",
    precision="half",
    settings={"samples": 256, "bands": 5, "resolution": 1024},
)


def _mesh_stage(path=None):
    stage = Usd.Stage.CreateNew(str(path)) if path else Usd.Stage.CreateInMemory()
    UsdGeom.Xform.Define(stage, "/World")
    mesh = UsdGeom.Mesh.Define(stage, "/World/Mesh")
    return stage, mesh.GetPrim()


# -- generated files -----------------------------------------------------------

GENERATED_WITH = (0, 26, 11)
"""``Usd.GetVersion()`` of the usd-core that wrote the committed generatedSchema.usda and plugInfo.json."""

GENERATES_FROM = (0, 26, 8)
"""The oldest usd-core whose wheel runs usdGenSchema on schema.usda (24.x has none, 25.x-26.5 no usd/schema.usda)."""


def _brief(spec) -> str:
    """The documentation usdGenSchema carried over: ``userDocBrief`` (usd-core 26) or ``doc``."""
    return " ".join((spec.customData.get("userDocBrief") or spec.documentation or "").split())


def _generated_content(path) -> dict:
    """What a generatedSchema.usda says about PrtTransferAPI, without its formatting."""
    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    cls = layer.GetPrimAtPath("/PrtTransferAPI")
    assert cls is not None, f"{path} has no /PrtTransferAPI"
    return {"brief": _brief(cls), "properties": {
        p.name: (str(p.typeName), p.variability, p.HasDefaultValue(), list(p.allowedTokens), _brief(p))
        for p in cls.properties}}


def _plug_info(path) -> dict:
    text = path.read_text()
    assert "@PLUG_INFO" not in text
    return json.loads("\n".join(l for l in text.splitlines() if not l.lstrip().startswith("#")))


def test_committed_generated_files_match_regeneration(tmp_path):
    if Usd.GetVersion() < GENERATES_FROM:            # a developer tool: it fails, and says so
        with pytest.raises(RuntimeError, match="usdGenSchema failed"):
            plugin.generate(tmp_path)
        return
    written = plugin.generate(tmp_path)
    assert [p.name for p in written] == ["generatedSchema.usda", "plugInfo.json"]
    hint = (f"run `.venv/bin/python schemas/generate.py` (running usd-core {Usd.GetVersion()}, "
            f"the committed files come from {GENERATED_WITH})")
    committed, regenerated = plugin.plugin_dir() / "generatedSchema.usda", tmp_path / "generatedSchema.usda"
    assert _generated_content(committed) == _generated_content(regenerated), f"{committed} is stale: {hint}"
    assert _plug_info(plugin.plugin_dir() / "plugInfo.json") == _plug_info(tmp_path / "plugInfo.json"), hint
    if Usd.GetVersion() == GENERATED_WITH:       # the same generator: the same bytes
        for path in written:
            assert (plugin.plugin_dir() / path.name).read_bytes() == path.read_bytes(), f"{path.name}: {hint}"


def test_generated_schema_carries_schema_usda():
    """The committed generatedSchema.usda says what schema.usda says (on any usd-core)."""
    source_layer = Sdf.Layer.OpenAsAnonymous(str(plugin.plugin_dir() / "schema.usda"))
    source = source_layer.GetPrimAtPath("/PrtTransferAPI")
    generated = _generated_content(plugin.plugin_dir() / "generatedSchema.usda")
    assert generated["brief"] and " ".join(source.documentation.split()).startswith(generated["brief"])
    assert set(generated["properties"]) == set(source.properties.keys()) == set(DESIGN_ATTRIBUTES)
    for name, (type_name, variability, has_default, tokens, brief) in generated["properties"].items():
        spec = source.properties[name]
        assert (type_name, variability, tokens) == (str(spec.typeName), spec.variability,
                                                    list(spec.allowedTokens)), name
        assert (type_name, variability) == DESIGN_ATTRIBUTES[name], name
        assert not has_default, f"{name} declares a fallback"
        assert brief and " ".join(spec.documentation.split()).startswith(brief), name


def test_plug_info_has_no_placeholders_and_names_the_plugin():
    (entry,) = _plug_info(plugin.plugin_dir() / "plugInfo.json")["Plugins"]
    assert entry["Name"] == schema.PLUGIN_NAME and entry["Type"] == "resource"
    (declared,) = entry["Info"]["Types"].values()
    assert entry["Info"]["Types"] == {plugin.TYPE_NAME: declared} and plugin.TYPE_NAME != "PrtTransferAPI"
    assert declared["schemaKind"] == "singleApplyAPI" and declared["schemaIdentifier"] == "PrtTransferAPI"
    # USD before 25.x finds the identifier only through this alias (an alias may not repeat the type's name)
    assert declared["alias"] == {"UsdSchemaBase": "PrtTransferAPI"}
    declared_type = Tf.Type.FindByName(plugin.TYPE_NAME)
    assert Tf.Type.FindByName("UsdSchemaBase").GetAliases(declared_type) == ("PrtTransferAPI",)
    assert Usd.SchemaRegistry.GetSchemaTypeName(declared_type) == "PrtTransferAPI"


def test_schema_usda_documents_every_attribute_without_fallbacks():
    layer = Sdf.Layer.FindOrOpen(str(plugin.plugin_dir() / "schema.usda"))
    cls = layer.GetPrimAtPath("/PrtTransferAPI")
    assert cls.documentation.strip()
    props = {p.name: p for p in cls.properties}
    assert set(props) == set(DESIGN_ATTRIBUTES)
    for name, spec in props.items():
        assert spec.documentation.strip(), f"{name} has no doc string"
        assert not spec.HasDefaultValue(), f"{name} declares a fallback"


# -- registry ------------------------------------------------------------------


def test_registry_knows_every_attribute_with_its_type_and_variability():
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(schema.SCHEMA_NAME)
    assert definition is not None
    assert set(definition.GetPropertyNames()) == set(DESIGN_ATTRIBUTES) == set(schema.ATTRIBUTES)
    for name, (type_name, variability) in DESIGN_ATTRIBUTES.items():
        attr = definition.GetAttributeDefinition(name)
        assert str(attr.GetTypeName()) == type_name, name
        assert attr.GetVariability() == variability, name
        assert attr.GetFallbackValue() is None, name
        assert definition.GetPropertyDocumentation(name), name
        # schema.ATTRIBUTES is what apply_transfer authors: same types.
        assert schema.ATTRIBUTES[name] == (attr.GetTypeName(), variability)
    assert Usd.SchemaRegistry().IsAppliedAPISchema(schema.SCHEMA_NAME)
    assert not Usd.SchemaRegistry().IsMultipleApplyAPISchema(schema.SCHEMA_NAME)


def test_register_is_idempotent():
    plugin.register()
    plugin.register()
    plugins = [p for p in Plug.Registry().GetAllPlugins() if p.name == schema.PLUGIN_NAME]
    assert plugin.registration_error() is None
    assert len(plugins) == 1


# -- authoring and reading -----------------------------------------------------


def test_round_trip_authors_every_attribute():
    stage, prim = _mesh_stage()
    schema.apply_transfer(prim, **TRANSFER, uv_resolution=1024, uv_padding=4)
    assert prim.HasAPI(schema.SCHEMA_NAME)
    spec = stage.GetRootLayer().GetPrimAtPath("/World/Mesh")
    assert set(spec.attributes.keys()) == set(DESIGN_ATTRIBUTES)
    for attr in spec.attributes:
        assert attr.HasDefaultValue(), attr.name

    rec = schema.read_transfer(prim)
    assert rec is not None
    assert (rec.bands, rec.uv_primvar, rec.samples, rec.seed) == (5, "prtUV", 256, 7)
    assert rec.input_hash == "sha256:0123abcd" and rec.precision == "half"
    assert rec.settings_dict == TRANSFER["settings"]
    assert rec.settings == '{"bands":5,"resolution":1024,"samples":256}'
    assert rec.version == prtusd.__version__
    assert (rec.uv_resolution, rec.uv_padding) == (1024, 4)
    assert rec.file_asset == "./mesh.exr"
    assert rec.interreflection_file == "" and rec.interreflection_input_hash == ""
    assert rec.coefficients == 25
    # defaults: texture mode, nothing decided (authored, not left out)
    assert rec.mode == "texture" and not rec.analytic
    assert rec.decisions == "" and rec.decisions_dict == {}
    assert prim.GetAttribute(schema.TRANSFER_MODE).Get() == "texture"
    assert prim.GetAttribute(schema.BAKE_DECISIONS).Get() == ""


def test_mode_declares_its_allowed_tokens():
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(schema.SCHEMA_NAME)
    tokens = definition.GetAttributeDefinition(schema.TRANSFER_MODE).GetMetadata("allowedTokens")
    assert list(tokens) == list(schema.MODES) == ["texture", "analytic"]


def test_decisions_round_trip_as_canonical_json():
    _, prim = _mesh_stage()
    schema.apply_transfer(prim, **TRANSFER, decisions=DECISIONS)
    rec = schema.read_transfer(prim)
    assert rec.decisions_dict == DECISIONS
    assert rec.decisions == json.dumps(DECISIONS, sort_keys=True, separators=(",", ":"))
    assert rec.decisions.startswith('{"bands":{"error":0.0061,"light":')  # sorted keys, no whitespace
    # the same decisions handed over as a JSON string with whitespace give the same bytes
    schema.apply_transfer(prim, **TRANSFER, decisions=json.dumps(DECISIONS, indent=2))
    assert schema.read_transfer(prim).decisions == rec.decisions
    assert schema.decisions_json({}) == schema.decisions_json(None) == schema.decisions_json("") == ""


def test_analytic_prim_authors_empty_assets_and_reads_back():
    stage, prim = _mesh_stage()
    schema.apply_transfer(prim, **ANALYTIC)
    spec = stage.GetRootLayer().GetPrimAtPath("/World/Mesh")
    assert set(spec.attributes.keys()) == set(DESIGN_ATTRIBUTES)       # every attribute authored
    for name in (schema.TRANSFER_FILE, schema.INTERREFLECTION_FILE):
        attr = prim.GetAttribute(name)
        assert attr.HasAuthoredValue() and attr.Get().path == "", name  # the empty asset @@
    assert schema.has_transfer(prim)
    rec = schema.read_transfer(prim)
    assert rec.mode == "analytic" and rec.analytic
    assert rec.file == rec.file_asset == rec.interreflection_file == ""
    assert rec.bands == 3 and rec.input_hash == "sha256:feed"
    assert rec.decisions_dict == {"mode": {"value": "analytic", "reason": "nothing occludes it"}}


@pytest.mark.parametrize("change", [
    dict(mode="baked"),                                   # unknown token
    dict(mode="analytic", file="./t.exr"),                # analytic names no texture
    dict(mode="analytic", file="", interreflection_file="./t1.exr"),
    dict(mode="analytic", file="", interreflection_input_hash="h"),
    dict(mode="texture", file=""),                        # texture mode needs one
    dict(decisions="{not json"),
    dict(decisions="[1, 2]"),                             # JSON, but not an object
])
def test_apply_transfer_rejects_mode_and_decisions_that_disagree(change):
    _, prim = _mesh_stage()
    with pytest.raises(ValueError):
        schema.apply_transfer(prim, **{**TRANSFER, **change})
    assert not prim.HasAPI(schema.SCHEMA_NAME), "nothing is authored on a refused call"


def test_layer_from_before_mode_reads_as_texture():
    """A prim authored by the previous version: a file, no mode, no decisions attribute."""
    _, prim = _mesh_stage()
    schema.apply_transfer(prim, **TRANSFER)
    prim.RemoveProperty(schema.TRANSFER_MODE)
    prim.RemoveProperty(schema.BAKE_DECISIONS)
    assert schema.has_transfer(prim) and schema.read_mode(prim) == "texture"
    rec = schema.read_transfer(prim)
    assert rec.mode == "texture" and rec.decisions == "" and rec.decisions_dict == {}


def test_unknown_mode_or_texture_mode_without_file_is_a_prt_error():
    _, prim = _mesh_stage()
    schema.apply_transfer(prim, **TRANSFER)
    prim.GetAttribute(schema.TRANSFER_MODE).Set("procedural")
    with pytest.raises(PrtError, match="procedural"):
        schema.read_transfer(prim)
    prim.GetAttribute(schema.TRANSFER_MODE).Set("texture")
    prim.GetAttribute(schema.TRANSFER_FILE).Set(Sdf.AssetPath(""))
    assert schema.has_transfer(prim)  # the mode says a bake wrote a record
    with pytest.raises(PrtError, match="names no prt:transfer:file"):
        schema.read_transfer(prim)


def test_invalid_decisions_json_raises_only_when_parsed():
    _, prim = _mesh_stage()
    schema.apply_transfer(prim, **TRANSFER)
    prim.GetAttribute(schema.BAKE_DECISIONS).Set("{oops")
    rec = schema.read_transfer(prim)           # reading the record tolerates it
    assert rec.decisions == "{oops"
    with pytest.raises(ValueError):
        rec.decisions_dict


def test_uv_only_prim_has_uv_record_but_no_transfer():
    _, prim = _mesh_stage()
    schema.apply_uv(prim, uv_primvar="prtUV", resolution=512, padding=2)
    assert prim.HasAPI(schema.SCHEMA_NAME)
    assert not schema.has_transfer(prim)
    assert schema.read_transfer(prim) is None
    assert schema.read_uv(prim) == schema.UvRecord(primvar="prtUV", resolution=512, padding=2)
    # A later bake without UV arguments keeps what the UV step recorded.
    schema.apply_transfer(prim, **TRANSFER)
    rec = schema.read_transfer(prim)
    assert (rec.uv_resolution, rec.uv_padding) == (512, 2)


def test_prim_without_api_reads_none():
    _, prim = _mesh_stage()
    assert not schema.has_transfer(prim)
    assert schema.read_transfer(prim) is None and schema.read_uv(prim) is None


@pytest.mark.parametrize(
    "change",
    [dict(precision="double"), dict(bands=0), dict(uv_primvar="primvars:st"), dict(samples=0), dict(file="")],
)
def test_apply_transfer_rejects_bad_arguments(change):
    _, prim = _mesh_stage()
    with pytest.raises(ValueError):
        schema.apply_transfer(prim, **{**TRANSFER, **change})
    assert not prim.HasAPI(schema.SCHEMA_NAME), "nothing is authored on a refused call"


def test_incomplete_record_is_a_prt_error():
    _, prim = _mesh_stage()
    prim.ApplyAPI(schema.SCHEMA_NAME)
    prim.GetAttribute(schema.TRANSFER_FILE).Set(Sdf.AssetPath("./t.exr"))
    with pytest.raises(PrtError, match="prt:transfer:bands"):
        schema.read_transfer(prim)


def test_asset_paths_resolve_against_the_authoring_layer(tmp_path):
    layer_dir = tmp_path / "scene"
    layer_dir.mkdir()
    stage, prim = _mesh_stage(layer_dir / "s.usda")
    schema.apply_transfer(prim, **{**TRANSFER, "interreflection_file": "./t1.exr"})
    stage.Save()
    (layer_dir / "mesh.exr").write_bytes(b"x")  # exists: resolved by the resolver
    # t1.exr does not exist: anchored to the layer's folder anyway.
    reopened = Usd.Stage.Open(str(layer_dir / "s.usda"))
    rec = schema.read_transfer(reopened.GetPrimAtPath("/World/Mesh"))
    assert rec.file == str(layer_dir / "mesh.exr")
    assert rec.interreflection_file == str(layer_dir / "t1.exr")


def test_apply_inside_instance_proxy_is_refused():
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.Mesh.Define(stage, "/Proto/Mesh")
    inst = stage.DefinePrim("/Inst")
    inst.GetReferences().AddInternalReference("/Proto")
    inst.SetInstanceable(True)
    proxy = stage.GetPrimAtPath("/Inst/Mesh")
    assert proxy.IsInstanceProxy()
    with pytest.raises(ValueError, match="instance"):
        schema.apply_transfer(proxy, **TRANSFER)


# -- fresh processes -----------------------------------------------------------


def _run(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_fresh_process_sees_api_after_import_alone_and_plain_usd_sees_values(tmp_path):
    path = tmp_path / "baked.usda"
    stage, prim = _mesh_stage(path)
    schema.apply_transfer(prim, **TRANSFER)
    stage.Save()

    # `import prtusd` alone registers the schema (no environment variables).
    out = _run(f"""
        import prtusd
        from pxr import Usd
        stage = Usd.Stage.Open({str(path)!r})
        prim = stage.GetPrimAtPath("/World/Mesh")
        from prtusd.usd import schema
        print(prim.HasAPI("PrtTransferAPI"), schema.read_transfer(prim).bands)
    """)
    assert out.split() == ["True", "5"]

    # A reader without the plugin sees every value: nothing relies on fallbacks.
    out = _run(f"""
        import json
        from pxr import Usd
        stage = Usd.Stage.Open({str(path)!r})
        prim = stage.GetPrimAtPath("/World/Mesh")
        names = {sorted(DESIGN_ATTRIBUTES)!r}
        print(json.dumps([prim.GetAttribute(n).HasAuthoredValue() for n in names]))
        print(prim.GetAttribute("prt:transfer:bands").Get())
    """)
    lines = out.splitlines()
    assert json.loads(lines[0]) == [True] * len(DESIGN_ATTRIBUTES)
    assert lines[1] == "5"
