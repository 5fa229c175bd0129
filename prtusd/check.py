"""Validation of a stage (``prtusd check``): USD's own validators plus prtusd's.

:func:`check_stage` opens a stage and runs one ``UsdValidation``
``ValidationContext`` holding the stock validators of
:data:`STOCK_VALIDATORS` (those this USD build has) and prtusd's rules
(:data:`RULES`). It returns a :class:`CheckResult` whose findings print as
one line each::

    ERROR /World/Sphere: texture ./out.textures/World_Sphere.transfer.exr not found [prtusd:TransferTextureResolves]

Conventions
-----------
- **prtusd's rules are real UsdValidation validators.** usd-core 26.11 lets
  Python register validators with explicit metadata
  (``ValidationRegistry().RegisterPrimValidator(metadata, fn)`` and
  ``RegisterStageValidator``); :func:`register_validators` registers every
  :class:`Rule` of :data:`RULES` under its ``prtusd:`` name, keyword
  ``prtusd``, with the ``prtUsd`` plugin as owner. Prim rules declare the
  schema type ``PrtTransferAPI``, so UsdValidation calls them only on prims
  that apply it. (Plugin-declared registration,
  ``RegisterPluginPrimValidator``, would need the validators listed in
  ``schemas/plugInfo.json``; explicit registration needs nothing there.)
- **A rule** is a name, a one-sentence doc and a function prim → findings
  (stage → findings for :attr:`Rule.scope` ``"stage"``). A rule that cannot
  run because another rule's precondition fails (no texture, bad bands)
  stays silent: each problem is reported once, by the rule named for it.
  An exception inside a rule becomes an ERROR finding naming the rule, never
  a silent pass.
- **Stock validators** (:data:`STOCK_VALIDATORS`): the core
  (``usdValidation:*``), geometry (``usdGeomValidators:*``), shading
  (``usdShadeValidators:*``), light (``usdLuxValidators:*``) families and
  ``usdUtilsValidators:MissingReferenceValidator`` (unresolvable assets:
  sublayers, references, dome and material textures). Left out: the usdz
  package rules (``FileExtensionValidator``, ``RootPackageValidator``,
  ``UsdzPackageValidator``, ``PackageEncapsulationValidator``: prtusd writes
  loose layers and EXRs), and the physics, skeleton and media families
  (schemas prtusd never reads). A name this build lacks is skipped and
  listed in :attr:`CheckResult.unavailable`. USD's own diagnostic warnings
  emitted while validating (they repeat the findings) are trapped.
- **Severity**: ``ERROR`` (exit 1) and ``WARNING`` (reported, exit 0);
  UsdValidation ``Info`` findings print as ``INFO``.
- **Stale is an error**: a transfer texture whose recomputed input hash
  differs from ``prt:bake:inputHash`` (see :mod:`prtusd.inspect`) no longer
  shows the stage; so is an inter-reflection texture T1 whose
  ``prt:interreflection:inputHash`` differs (the dome's texture or
  transform, a material or a surface it sees changed;
  :func:`prtusd.inspect.interreflection_state`). A T1 whose own T0 is stale
  or missing is left to the T0 rules (re-baking T0 re-bakes T1).
- **Modes** (``prt:transfer:mode``, :mod:`prtusd.schema`): a texture-mode
  prim (or one without the attribute: a layer from before it) needs its
  texture, checked by the texture rules; an analytic prim needs the empty
  asset path in ``prt:transfer:file`` and no T1 and is accepted without a
  texture (the texture rules skip it; ``prtusd:TransferMode`` reports a
  stray file). An unknown token is an error. The input-hash rules apply to
  both modes alike: an analytic prim whose occluders changed is stale.
- **Decisions** (``prt:bake:decisions``) are informational: one that is not
  a JSON object of entries carrying ``value`` and ``reason`` is a warning
  (``prtusd:BakeDecisions``); "" (none recorded) is fine.
- Findings are sorted by prim path, then validator, then message, so the
  same stage gives the same report.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from . import schema, textures
from .errors import PrtError
from .inspect import (SceneCache, bake_time, interreflection_state, read_texture_header, read_uv_primvar,
                      transfer_state)
from .progress import Reporter

ERROR, WARNING, INFO = "ERROR", "WARNING", "INFO"
KEYWORD = "prtusd"
MIN_BANDS, MAX_BANDS = 1, 16
"""Bands ``check`` accepts: the range of ``prtusd bake --bands``."""

STOCK_VALIDATORS = (
    "usdValidation:CompositionErrorTest",
    "usdValidation:StageMetadataChecker",
    "usdValidation:AttributeTypeMismatch",
    "usdGeomValidators:StageMetadataChecker",
    "usdGeomValidators:EncapsulationChecker",
    "usdGeomValidators:SubsetFamilies",
    "usdGeomValidators:SubsetParentIsImageable",
    "usdShadeValidators:EncapsulationMaterialValidator",
    "usdShadeValidators:EncapsulationRulesValidator",
    "usdShadeValidators:MaterialBindingApiAppliedValidator",
    "usdShadeValidators:MaterialBindingCollectionValidator",
    "usdShadeValidators:MaterialBindingRelationships",
    "usdShadeValidators:NormalMapTextureValidator",
    "usdShadeValidators:ShaderSdrCompliance",
    "usdShadeValidators:SubsetMaterialBindFamilyName",
    "usdShadeValidators:SubsetsMaterialBindFamily",
    "usdLuxValidators:EncapsulationRulesValidator",
    "usdUtilsValidators:MissingReferenceValidator",
)
"""USD's validators that ``check`` runs (see the module docstring for the choice)."""


# --------------------------------------------------------------------------
# findings and rules


@dataclass(frozen=True, order=True)
class Finding:
    """One problem: ``SEVERITY <path>: <message> [<validator>]``."""

    path: str
    validator: str
    message: str
    severity: str = ERROR

    def line(self) -> str:
        return f"{self.severity} {self.path}: {self.message} [{self.validator}]"

    def to_dict(self) -> dict[str, str]:
        return {"severity": self.severity, "path": self.path, "message": self.message,
                "validator": self.validator}


@dataclass(frozen=True)
class Issue:
    """What a rule function yields; the adapter adds the rule's name.

    ``path`` None means the prim the rule ran on (prim rules); stage rules
    name the prim.
    """

    severity: str
    message: str
    path: str | None = None


def error(message: str, path: str | None = None) -> Issue:
    return Issue(ERROR, message, path)


def warning(message: str, path: str | None = None) -> Issue:
    return Issue(WARNING, message, path)


@dataclass(frozen=True)
class Rule:
    """A prtusd validator: ``name`` (``prtusd:...``), ``doc``, ``check``.

    ``check(prim) -> Iterable[Issue]`` for ``scope="prim"`` (called on every
    prim applying ``PrtTransferAPI``), ``check(stage) -> Iterable[Issue]``
    for ``scope="stage"``.
    """

    name: str
    doc: str
    check: Callable[[Any], Iterable[Issue]]
    scope: str = "prim"


# -- attribute access that never raises (read_transfer raises on incomplete records)

def _value(prim, name: str):
    attr = prim.GetAttribute(name)
    return attr.Get() if attr and attr.HasAuthoredValue() else None


def _asset(prim, name: str) -> tuple[str, str]:
    """(absolute file or "", authored asset path or "") of an asset attribute.

    An asset that does not resolve is anchored to the layer of its strongest
    opinion, as :func:`prtusd.schema.read_transfer` does.
    """
    from pxr import Usd

    attr = prim.GetAttribute(name)
    value = attr.Get() if attr and attr.HasAuthoredValue() else None
    if value is None or not getattr(value, "path", ""):
        return "", ""
    if value.resolvedPath:
        return os.path.normpath(value.resolvedPath), value.path
    for spec in attr.GetPropertyStack(Usd.TimeCode.Default()):
        if spec.HasDefaultValue():
            return os.path.normpath(spec.layer.ComputeAbsolutePath(value.path)), value.path
    return "", value.path


def _bands(prim) -> int | None:
    b = _value(prim, schema.TRANSFER_BANDS)
    return b if isinstance(b, int) and not isinstance(b, bool) and MIN_BANDS <= b <= MAX_BANDS else None


def _textures(prim):
    """(slot, attribute, expected kind, channels per coefficient) of each authored texture.

    None for an analytic prim: it has no texture (``prtusd:TransferMode``
    reports any it names).
    """
    if schema.read_mode(prim) == schema.MODE_ANALYTIC:
        return
    for attr, kind, per in ((schema.TRANSFER_FILE, "transfer", 1),
                            (schema.INTERREFLECTION_FILE, "interreflection", 3)):
        file, asset = _asset(prim, attr)
        if asset:
            yield attr, kind, per, file, asset


def _header(file: str):
    try:
        return read_texture_header(file)
    except PrtError:
        return None


def _settings_time(prim) -> float | None:
    try:
        t = json.loads(_value(prim, schema.BAKE_SETTINGS) or "{}").get("time")
    except (ValueError, AttributeError):
        return None
    return None if t is None else float(t)


# -- prim rules

def _rule_on_mesh(prim) -> Iterable[Issue]:
    from pxr import UsdGeom

    if not prim.IsA(UsdGeom.Mesh):
        yield error(f"PrtTransferAPI is applied to a {prim.GetTypeName() or 'typeless prim'}, not a UsdGeomMesh")


def _rule_attributes(prim) -> Iterable[Issue]:
    if not schema.has_transfer(prim):
        return
    required = [schema.TRANSFER_BANDS, schema.UV_PRIMVAR, schema.BAKE_SAMPLES, schema.BAKE_SEED,
                schema.BAKE_INPUT_HASH, schema.TRANSFER_PRECISION, schema.BAKE_SETTINGS]
    analytic = schema.read_mode(prim) == schema.MODE_ANALYTIC
    if analytic:
        required.insert(0, schema.TRANSFER_FILE)  # authored, as the empty asset path
    missing = [n for n in required if _value(prim, n) is None]
    if missing:
        what = (f"{schema.TRANSFER_MODE} = {schema.MODE_ANALYTIC!r}" if analytic else
                schema.TRANSFER_FILE if _asset(prim, schema.TRANSFER_FILE)[1] else schema.TRANSFER_MODE)
        yield error(f"{what} is authored but {', '.join(missing)} "
                    f"{'is' if len(missing) == 1 else 'are'} not: re-run prtusd bake")
    samples = _value(prim, schema.BAKE_SAMPLES)
    if samples is not None and (not isinstance(samples, int) or samples < 1):
        yield error(f"{schema.BAKE_SAMPLES} is {samples!r}; it must be an int >= 1")
    if _value(prim, schema.BAKE_INPUT_HASH) == "":
        yield error(f"{schema.BAKE_INPUT_HASH} is empty: staleness cannot be checked")
    raw = _value(prim, schema.BAKE_SETTINGS)
    if raw is not None:
        try:
            ok = isinstance(json.loads(raw), dict)
        except ValueError:
            ok = False
        if not ok:
            yield error(f"{schema.BAKE_SETTINGS} is not a JSON object: {raw[:60]!r}")


def _rule_mode(prim) -> Iterable[Issue]:
    if not schema.has_transfer(prim):
        return
    mode = _value(prim, schema.TRANSFER_MODE)
    if mode is None:
        return  # a layer from before prt:transfer:mode: texture mode
    if mode not in schema.MODES:
        yield error(f"{schema.TRANSFER_MODE} is {mode!r}; it must be one of {', '.join(schema.MODES)}")
        return
    _file, asset = _asset(prim, schema.TRANSFER_FILE)
    if mode == schema.MODE_TEXTURE:
        if not asset:
            yield error(f"{schema.TRANSFER_MODE} is {mode!r} but {schema.TRANSFER_FILE} names no texture: "
                        "re-run prtusd bake")
        return
    if asset:
        yield error(f"an analytic prim has no texture, but {schema.TRANSFER_FILE} names {asset}: "
                    "it must be the empty asset path @@")
    _t1, t1_asset = _asset(prim, schema.INTERREFLECTION_FILE)
    if t1_asset or _value(prim, schema.INTERREFLECTION_INPUT_HASH):
        yield error(f"an analytic prim has no inter-reflection texture (nothing occludes it, so no "
                    f"secondary hit carries light), but {schema.INTERREFLECTION_FILE} names "
                    f"{t1_asset or '@@'} with {schema.INTERREFLECTION_INPUT_HASH} "
                    f"{_value(prim, schema.INTERREFLECTION_INPUT_HASH)!r}")


def _rule_decisions(prim) -> Iterable[Issue]:
    if not schema.has_transfer(prim):
        return
    raw = _value(prim, schema.BAKE_DECISIONS)
    if not raw:
        return  # none recorded (forced settings, older layers)
    try:
        decisions = json.loads(raw)
    except ValueError as exc:
        yield warning(f"{schema.BAKE_DECISIONS} is not valid JSON ({exc}): {raw[:60]!r}")
        return
    if not isinstance(decisions, dict):
        yield warning(f"{schema.BAKE_DECISIONS} is not a JSON object: {raw[:60]!r}")
        return
    bad = sorted(name for name, entry in decisions.items()
                 if not isinstance(entry, dict) or "value" not in entry or "reason" not in entry)
    if bad:
        yield warning(f"{schema.BAKE_DECISIONS}: {', '.join(bad)} "
                      f"{'lacks' if len(bad) == 1 else 'lack'} an object with \"value\" and \"reason\"")


def _rule_bands(prim) -> Iterable[Issue]:
    if not schema.has_transfer(prim):
        return
    b = _value(prim, schema.TRANSFER_BANDS)
    if b is None:
        return  # TransferAttributes reports it
    if _bands(prim) is None:
        yield error(f"{schema.TRANSFER_BANDS} is {b!r}; it must be an int in {MIN_BANDS}..{MAX_BANDS}")


def _rule_precision(prim) -> Iterable[Issue]:
    if not schema.has_transfer(prim):
        return
    p = _value(prim, schema.TRANSFER_PRECISION)
    if p is not None and p not in textures.PRECISIONS:
        yield error(f"{schema.TRANSFER_PRECISION} is {p!r}; it must be one of {', '.join(textures.PRECISIONS)}")


def _rule_texture_resolves(prim) -> Iterable[Issue]:
    for attr, _kind, _per, file, asset in _textures(prim):
        if not file or not os.path.isfile(file):
            yield error(f"texture {asset} ({attr}) not found" + (f" at {file}" if file else ""))
            continue
        try:
            read_texture_header(file)
        except PrtError as exc:
            yield error(f"{attr}: {exc}")


def _rule_texture_header(prim) -> Iterable[Issue]:
    bands = _bands(prim)
    precision = _value(prim, schema.TRANSFER_PRECISION)
    for attr, kind, _per, file, asset in _textures(prim):
        h = _header(file) if file else None
        if h is None:
            continue  # TransferTextureResolves reports it
        if h.kind != kind:
            yield error(f"texture {asset} has prt:kind {h.kind!r}, expected {kind!r} for {attr}")
        if h.bands is None:
            yield error(f"texture {asset} has no integer prt:bands header")
        elif bands is not None and h.bands != bands:
            yield error(f"texture {asset} has prt:bands {h.bands} but {schema.TRANSFER_BANDS} is {bands}")
        if h.basis != textures.BASIS:
            yield warning(f"texture {asset} has prt:basis {h.basis!r}, expected {textures.BASIS!r}")
        if precision in textures.PRECISIONS and h.precision != precision:
            yield warning(f"texture {asset} stores {h.precision} channels but "
                          f"{schema.TRANSFER_PRECISION} is {precision!r}")


def _rule_channel_count(prim) -> Iterable[Issue]:
    bands = _bands(prim)
    if bands is None:
        return  # TransferBands / TransferAttributes report it
    for _attr, kind, per, file, asset in _textures(prim):
        h = _header(file) if file else None
        if h is None:
            continue
        want = per * bands * bands
        if h.channels != want:
            yield error(f"texture {asset} has {h.channels} channels; {bands} bands need "
                        f"{'3·' if per == 3 else ''}{bands}² = {want}")
            continue
        names = textures.channel_names(bands, kind)
        missing = sorted(set(names) - set(h.channel_names))
        if missing:
            shown = ", ".join(missing[:4]) + (" …" if len(missing) > 4 else "")
            yield error(f"texture {asset} lacks {len(missing)} of its {want} named channels ({shown})")


def _rule_uv_primvar(prim) -> Iterable[Issue]:
    if not schema.has_transfer(prim):
        return
    name = _value(prim, schema.UV_PRIMVAR)
    if not name:
        return  # TransferAttributes reports it
    info = read_uv_primvar(prim, str(name), _settings_time(prim))
    pv = f"primvars:{name}"
    if not info.present:
        yield error(f"UV primvar {pv} named by {schema.UV_PRIMVAR} does not exist")
        return
    if info.type_name not in ("texCoord2f[]", "float2[]", "texCoord2d[]", "double2[]", "texCoord2h[]", "half2[]"):
        yield error(f"UV primvar {pv} is {info.type_name}, not a 2-component float array")
        return
    if info.interpolation != "faceVarying":
        yield warning(f"UV primvar {pv} is {info.interpolation}, not faceVarying (one value per corner)")
    if not info.indices_ok:
        yield error(f"UV primvar {pv} has indices out of range")
    if info.count != info.expected:
        yield error(f"UV primvar {pv} has {info.count} values; {info.interpolation} on this mesh needs "
                    f"{info.expected}")
    if not info.finite:
        yield error(f"UV primvar {pv} holds NaN or infinite values")
    if not info.in_range:
        yield error(f"UV primvar {pv} leaves [0, 1] (range {info.minimum:.6g} … {info.maximum:.6g})")


# -- stage rule

def _rule_input_hash(stage) -> Iterable[Issue]:
    from pxr import Usd

    prims = [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
             if schema.has_transfer(p)]
    scenes = SceneCache(stage)
    for prim in prims:
        path = str(prim.GetPath())
        try:
            record = schema.read_transfer(prim)
        except PrtError:
            continue  # TransferAttributes or TransferMode reports it
        if not _uv_usable(prim, record):
            continue  # TransferUvPrimvar reports it
        try:
            if scenes.mesh(path, bake_time(record)) is None:
                yield warning("the mesh is not renderable at its bake time (invisible, guide, or no "
                              "faces left); its input hash is not checked", path)
                continue
            state, reason = transfer_state(scenes, path, record)
        except PrtError as exc:
            yield error(f"the scene cannot be read, so input hashes cannot be checked: {exc}", "/")
            return
        if state == "stale":
            yield error(f"stale transfer texture: {reason}", path)


def _rule_interreflection_hash(stage) -> Iterable[Issue]:
    from pxr import Usd

    scenes = SceneCache(stage)
    for prim in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        if not schema.has_transfer(prim):
            continue
        path = str(prim.GetPath())
        try:
            record = schema.read_transfer(prim)
        except PrtError:
            continue  # TransferAttributes or TransferMode reports it
        if not record.interreflection_file or not _uv_usable(prim, record):
            continue  # nothing to check, or TransferUvPrimvar reports it
        try:
            if scenes.mesh(path, bake_time(record)) is None:
                continue  # TransferInputHash warns about it
            if transfer_state(scenes, path, record)[0] != "fresh":
                continue  # TransferInputHash / TransferTextureResolves report T0
            state, reason = interreflection_state(scenes, path, record)
        except PrtError as exc:
            yield error(f"the scene cannot be read, so inter-reflection hashes cannot be checked: {exc}", "/")
            return
        if state == "stale":
            yield error(f"stale inter-reflection texture: {reason}", path)


def _uv_usable(prim, record) -> bool:
    info = read_uv_primvar(prim, record.uv_primvar, _settings_time(prim))
    return info.present and info.length_ok and info.finite


RULES: tuple[Rule, ...] = (
    Rule("prtusd:TransferOnMesh", "PrtTransferAPI is applied only to UsdGeomMesh prims.", _rule_on_mesh),
    Rule("prtusd:TransferAttributes",
         "A prim with prt:transfer:file or prt:transfer:mode authors every attribute the renderer and check need "
         "(bands, UV primvar, samples >= 1, seed, input hash, precision, settings as a JSON object).",
         _rule_attributes),
    Rule("prtusd:TransferMode",
         "prt:transfer:mode, where authored, is 'texture' (naming prt:transfer:file) or 'analytic' "
         "(the empty asset path in prt:transfer:file and no inter-reflection texture).",
         _rule_mode),
    Rule("prtusd:BakeDecisions",
         "prt:bake:decisions is empty or a JSON object whose entries carry a value and a reason "
         "(a warning otherwise: the decisions are informational).",
         _rule_decisions),
    Rule("prtusd:TransferBands", f"prt:transfer:bands is an int in {MIN_BANDS}..{MAX_BANDS}.", _rule_bands),
    Rule("prtusd:TransferPrecision", "prt:transfer:precision is 'half' or 'float'.", _rule_precision),
    Rule("prtusd:TransferTextureResolves",
         "prt:transfer:file (and prt:interreflection:file when authored) resolve to files OpenImageIO can open "
         "(analytic prims have none).",
         _rule_texture_resolves),
    Rule("prtusd:TransferTextureHeader",
         "The texture's header agrees with the prim: prt:kind, prt:bands, prt:basis and channel precision.",
         _rule_texture_header),
    Rule("prtusd:TransferChannelCount",
         "The texture has bands² channels (3·bands² for T1), named sh00… in coefficient order.",
         _rule_channel_count),
    Rule("prtusd:TransferUvPrimvar",
         "The primvar named by prt:uvPrimvar exists, is faceVarying with one finite value per "
         "face-vertex corner, and stays in [0, 1].",
         _rule_uv_primvar),
    Rule("prtusd:TransferInputHash",
         "prt:bake:inputHash equals the hash of what the bake read, recomputed from the stage "
         "(a stale texture is an error).",
         _rule_input_hash, scope="stage"),
    Rule("prtusd:InterreflectionInputHash",
         "prt:interreflection:inputHash equals the hash of what the T1 bake read besides the light's scale "
         "(the dome's texture and transform, the materials, the transfer textures it sees), recomputed "
         "from the stage (a stale texture is an error).",
         _rule_interreflection_hash, scope="stage"),
)
"""prtusd's validators, in the order they are documented."""


# --------------------------------------------------------------------------
# registration with UsdValidation


_registered = False


def _to_usd_errors(stage, rule: Rule, issues: Iterable[Issue], default_path):
    from pxr import Sdf, UsdValidation as V

    kinds = {ERROR: V.ValidationErrorType.Error, WARNING: V.ValidationErrorType.Warn,
             INFO: V.ValidationErrorType.Info}
    short = rule.name.split(":", 1)[-1]
    out = []
    for issue in issues:
        path = Sdf.Path(issue.path) if issue.path else default_path
        site = V.ValidationErrorSite(stage, path)
        out.append(V.ValidationError(short, kinds[issue.severity], [site], issue.message))
    return out


def _guarded(rule: Rule, target) -> list[Issue]:
    try:
        return list(rule.check(target))
    except Exception as exc:  # noqa: BLE001 - a crashing rule must not pass silently
        return [error(f"internal error in {rule.name}: {type(exc).__name__}: {exc}")]


def _prim_task(rule: Rule):
    def task(prim, _time_range):
        if prim.IsPseudoRoot():
            return []
        return _to_usd_errors(prim.GetStage(), rule, _guarded(rule, prim), prim.GetPath())
    return task


def _stage_task(rule: Rule):
    def task(stage, _time_range):
        from pxr import Sdf

        return _to_usd_errors(stage, rule, _guarded(rule, stage), Sdf.Path.absoluteRootPath)
    return task


def register_validators() -> list[str]:
    """Register every rule of :data:`RULES` with UsdValidation (idempotent).

    Returns
    -------
    list of str
        The validator names, in :data:`RULES` order.
    """
    global _registered
    from pxr import Plug, UsdValidation as V

    registry = V.ValidationRegistry()
    if not _registered:
        plugin = Plug.Registry().GetPluginWithName(schema.PLUGIN_NAME)
        for rule in RULES:
            if registry.HasValidator(rule.name):
                continue
            kw = dict(name=rule.name, doc=rule.doc, keywords=[KEYWORD])
            if plugin is not None:
                kw["plugin"] = plugin
            if rule.scope == "prim":
                meta = V.ValidatorMetadata(schemaTypes=[schema.SCHEMA_NAME], **kw)
                registry.RegisterPrimValidator(meta, _prim_task(rule))
            else:
                meta = V.ValidatorMetadata(**kw)
                registry.RegisterStageValidator(meta, _stage_task(rule))
        _registered = True
    return [rule.name for rule in RULES]


# --------------------------------------------------------------------------
# running


@dataclass
class CheckResult:
    """What :func:`check_stage` found."""

    stage_path: str
    findings: list[Finding] = field(default_factory=list)
    validators: list[str] = field(default_factory=list)   # names that ran
    unavailable: list[str] = field(default_factory=list)  # stock names this build lacks

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == ERROR]

    @property
    def warnings(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == WARNING]

    @property
    def ok(self) -> bool:
        """True when there is no error (warnings allowed)."""
        return not self.errors

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 1

    def lines(self) -> list[str]:
        return [f.line() for f in self.findings]

    def summary(self) -> str:
        e, w = len(self.errors), len(self.warnings)
        verdict = "ok" if self.ok else "FAILED"
        return (f"check {verdict}: {e} error{'s' * (e != 1)}, {w} warning{'s' * (w != 1)} "
                f"from {len(self.validators)} validators on {self.stage_path}")

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.stage_path, "ok": self.ok, "errors": len(self.errors),
                "warnings": len(self.warnings), "findings": [f.to_dict() for f in self.findings],
                "validators": list(self.validators), "unavailable": list(self.unavailable)}


_SEVERITY = {"Error": ERROR, "Warn": WARNING, "Info": INFO}


def _finding(err) -> Finding | None:
    kind = _SEVERITY.get(err.GetType().displayName)
    if kind is None:
        return None
    path = "/"
    for site in err.GetSites():
        if site.IsPrim():
            path = str(site.GetPrim().GetPath())
            break
        if site.IsProperty():
            path = str(site.GetProperty().GetPath())
            break
        layer = site.GetLayer()
        if layer:
            path = layer.realPath or layer.identifier
    validator = err.GetValidator()
    name = validator.GetMetadata().name if validator else err.GetName()
    message = re.sub(r"\s+", " ", err.GetMessage()).strip()
    return Finding(path=path, validator=str(name), message=message, severity=kind)


def validate(stage, *, stock: bool = True) -> CheckResult:
    """Run the validators on an open stage.

    Parameters
    ----------
    stage : Usd.Stage
    stock : bool
        Include :data:`STOCK_VALIDATORS` (default); False runs prtusd's alone.
    """
    from pxr import Tf, UsdValidation as V

    registry = V.ValidationRegistry()
    names = register_validators()
    unavailable = []
    if stock:
        present = [n for n in STOCK_VALIDATORS if registry.HasValidator(n)]
        unavailable = [n for n in STOCK_VALIDATORS if n not in present]
        names = present + names
    validators = registry.GetOrLoadValidatorsByName(names)
    context = V.ValidationContext(validators)
    with Tf.DiagnosticTrap() as trap:
        errors = context.Validate(stage)
        trap.Clear()
    findings = sorted({f for f in (_finding(e) for e in errors) if f is not None})
    root = stage.GetRootLayer()
    return CheckResult(stage_path=root.realPath or root.identifier, findings=findings,
                       validators=[v.GetMetadata().name for v in validators], unavailable=unavailable)


def check_stage(stage_path: str | os.PathLike, report: Reporter | None = None, *,
                stock: bool = True) -> CheckResult:
    """Open ``stage_path`` and :func:`validate` it.

    Raises
    ------
    PrtError
        The stage is missing or unparsable (exit 2 at the CLI).
    """
    from .scene import open_stage

    return validate(open_stage(stage_path), stock=stock)


__all__ = [
    "ERROR", "WARNING", "INFO", "MIN_BANDS", "MAX_BANDS", "RULES", "STOCK_VALIDATORS",
    "CheckResult", "Finding", "Issue", "Rule", "check_stage", "error", "register_validators",
    "validate", "warning",
]
