"""Validation of a stage (``prtusd check``): USD's own validators plus prtusd's.

:func:`check_stage` opens a stage and runs one ``UsdValidation``
``ValidationContext`` holding the stock validators of
:data:`STOCK_VALIDATORS` (those this USD build has) and prtusd's rules
(:data:`RULES`). It returns a :class:`CheckResult` whose findings print as
one line each::

    ERROR /World/Sphere: texture ./out.textures/_world-_sphere.transfer.0123456789abcdef.exr not found [prtusd:TransferTextureResolves]

Conventions
-----------
- **prtusd's rules are real UsdValidation validators.** usd-core 26.11 lets
  Python register validators with explicit metadata
  (``ValidationRegistry().RegisterPrimValidator(metadata, fn)`` and
  ``RegisterStageValidator``); :func:`register_validators` registers every
  :class:`Rule` of :data:`RULES` under its ``prtusd:`` name, keyword
  ``prtusd``, with the ``prtUsd`` plugin as owner. Prim rules declare the
  schema's type (its ``TfType`` name, :data:`prtusd.usd.plugin.TYPE_NAME`,
  as USD's validators name ``UsdShadeMaterialBindingAPI``), so
  UsdValidation calls them only on prims that apply ``PrtTransferAPI``.
  (Plugin-declared registration,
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
  sublayers, references, dome and material textures). The usdz package
  rules (:data:`USDZ_VALIDATORS`: file types the usdz format allows,
  stored uncompressed and 64-byte aligned, no reference out of the
  package) run when the stage uses a package (a ``.usdz`` input, a bake
  that sublayers one, a ``prtusd package`` output). Left out: the physics,
  skeleton and media families (schemas prtusd never reads). A name this build lacks is skipped and
  listed in :attr:`CheckResult.unavailable`. USD's own diagnostic warnings
  emitted while validating (they repeat the findings) are trapped.
- **Without Python validators** (a usd-core before 26.5, which has no
  ``UsdValidation`` or cannot register validators from Python:
  :data:`prtusd.usd.compat.PYTHON_VALIDATORS`) prtusd's rules run alone, the
  same functions on the same prims (every prim applying ``PrtTransferAPI``,
  instance proxies included, and the stage), giving the same findings;
  every stock name is listed in :attr:`CheckResult.unavailable`,
  :attr:`CheckResult.usd_validators` is False (``usdValidators`` in the JSON
  document) and :func:`check_stage` warns once that USD's validators are
  not available on this usd-core.
- **The schema must be known**: without it every prim reads as unbaked, so
  :func:`validate` raises :class:`~prtusd.core.errors.PrtError` with the
  reason (:func:`prtusd.usd.plugin.require_schema`) instead of passing.
- **Severity**: ``ERROR`` (exit 1) and ``WARNING`` (reported, exit 0);
  UsdValidation ``Info`` findings print as ``INFO``.
- **Stale is an error**: a transfer texture whose recomputed input hash
  differs from ``prt:bake:inputHash`` no longer shows the stage; so is an
  inter-reflection texture T1 whose ``prt:interreflection:inputHash``
  differs (the dome's texture or transform, a material or a surface it
  sees changed). Both are judged by the one rule of
  :mod:`prtusd.store.provenance`, as ``inspect``, the bake and the renderer
  judge them; a T1 whose own T0 is not fresh is reported through that T0
  (re-baking T0 re-bakes T1), so one cause gives one error.
- **Modes** (``prt:transfer:mode``, :mod:`prtusd.usd.schema`): a texture-mode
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

import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from pxr import Plug, Sdf, Usd

from prtusd.core.progress import Reporter, ensure
from prtusd.tools.check_rules import (
    ERROR,
    INFO,
    KEYWORD,
    RULES,
    WARNING,
    Issue,
    Rule,
    error,
)
from prtusd.usd import compat, mtlx, schema
from prtusd.usd.compat import UsdValidation as V
from prtusd.usd.plugin import TYPE_NAME, require_schema
from prtusd.usd.stage import open_stage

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

CHECK_FORMAT = "prtusd.check/1"
"""``format`` of :meth:`CheckResult.to_dict`."""

USDZ_VALIDATORS = (
    "usdUtilsValidators:FileExtensionValidator",
    "usdUtilsValidators:RootPackageValidator",
    "usdUtilsValidators:UsdzPackageValidator",
    "usdUtilsValidators:PackageEncapsulationValidator",
)
"""USD's usdz package validators, run on stages that use a package (:func:`uses_package`)."""


def uses_package(stage) -> bool:
    """True when a layer of ``stage`` is a package (``.usdz``): its root, a sublayer or a reference."""
    return any(layer.GetFileFormat().IsPackage() for layer in stage.GetUsedLayers())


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


# --------------------------------------------------------------------------
# registration with UsdValidation


_registered = False


def _to_usd_errors(stage, rule: Rule, issues: Iterable[Issue], default_path):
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
                meta = V.ValidatorMetadata(schemaTypes=[TYPE_NAME], **kw)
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
    usd_validators: bool = True                           # False: prtusd's rules ran alone (no UsdValidation)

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
        """The ``--json`` document of ``prtusd check`` (:data:`CHECK_FORMAT`)."""
        return {"format": CHECK_FORMAT, "stage": self.stage_path, "ok": self.ok, "errors": len(self.errors),
                "warnings": len(self.warnings), "findings": [f.to_dict() for f in self.findings],
                "validators": list(self.validators), "unavailable": list(self.unavailable),
                "usdValidators": self.usd_validators}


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


_MTLX_ID = re.compile(r"shaderId '(ND_\w+)' .* not found in sdrRegistry")
_INVALID_TARGET = re.compile(r"targets an invalid material <([^>]+)>")


def _mtlx_handled(stage, finding: Finding) -> Finding:
    """usd-core has no MaterialX plugin: its validators' errors about what prtusd maps itself (a MaterialX
    node id in the ``mtlx`` context, a ``.mtlx`` reference that cannot compose and a binding to it) are
    warnings that say so (docs/materials.md)."""
    if finding.severity != ERROR:
        return finding
    found = _MTLX_ID.search(finding.message)
    handled = bool(found) and (found.group(1) in mtlx.SURFACE_IDS or
                               any(found.group(1).startswith(f"ND_{n}_") for n in mtlx.IMAGE_NODES))
    handled = handled or (".mtlx" in finding.message and "Cannot determine file format" in finding.message)
    target = _INVALID_TARGET.search(finding.message)
    if target is not None:
        handled = mtlx.referenced_material(stage, Sdf.Path(target.group(1))) is not None
    if not handled:
        return finding
    return Finding(path=finding.path, validator=finding.validator, severity=WARNING,
                   message=f"{finding.message} (usd-core has no MaterialX plugin; prtusd maps this MaterialX "
                           "material itself)")


def validate(stage, *, stock: bool = True) -> CheckResult:
    """Run the validators on an open stage.

    Parameters
    ----------
    stage : Usd.Stage
    stock : bool
        Include :data:`STOCK_VALIDATORS` (default); False runs prtusd's alone.

    Raises
    ------
    PrtError
        USD does not know ``PrtTransferAPI`` (the module docstring).
    """
    require_schema()
    if not compat.PYTHON_VALIDATORS:
        return _validate_alone(stage, stock=stock)
    registry = V.ValidationRegistry()
    names = register_validators()
    unavailable = []
    if stock:
        wanted = STOCK_VALIDATORS + (USDZ_VALIDATORS if uses_package(stage) else ())
        present = [n for n in wanted if registry.HasValidator(n)]
        unavailable = [n for n in wanted if n not in present]
        names = present + names
    validators = registry.GetOrLoadValidatorsByName(names)
    context = V.ValidationContext(validators)
    with compat.diagnostic_trap() as trap:
        errors = context.Validate(stage)
        trap.Clear()
    findings = sorted({_mtlx_handled(stage, f) for f in (_finding(e) for e in errors) if f is not None})
    root = stage.GetRootLayer()
    return CheckResult(stage_path=root.realPath or root.identifier, findings=findings,
                       validators=[v.GetMetadata().name for v in validators], unavailable=unavailable)


def check_stage(stage_path: str | os.PathLike, report: Reporter | None = None, *,
                stock: bool = True) -> CheckResult:
    """Open ``stage_path`` and :func:`validate` it; warn once when USD's validators are not available.

    Raises
    ------
    PrtError
        The stage is missing or unparsable (exit 2 at the CLI), or USD does
        not know the schema.
    """
    result = validate(open_stage(stage_path), stock=stock)
    if stock and not result.usd_validators:
        ensure(report).warn(NO_USD_VALIDATORS)
    return result


NO_USD_VALIDATORS = (f"USD's validators are not available on this usd-core ({'.'.join(map(str, Usd.GetVersion()[1:]))};"
                     " they need usd-core 26.5 or newer): prtusd's rules ran alone")
"""The one warning of :func:`check_stage` without :data:`prtusd.usd.compat.PYTHON_VALIDATORS`."""


def _validate_alone(stage, *, stock: bool) -> CheckResult:
    """:func:`validate` without UsdValidation: each rule of :data:`RULES` called directly."""
    prims = [p for p in stage.Traverse(Usd.TraverseInstanceProxies()) if p.HasAPI(schema.SCHEMA_NAME)]
    found = set()
    for rule in RULES:
        for target in (prims if rule.scope == "prim" else [stage]):
            default = str(target.GetPath()) if rule.scope == "prim" else "/"
            found.update(Finding(path=issue.path or default, validator=rule.name,
                                 message=re.sub(r"\s+", " ", issue.message).strip(), severity=issue.severity)
                         for issue in _guarded(rule, target))
    wanted = (STOCK_VALIDATORS + (USDZ_VALIDATORS if uses_package(stage) else ())) if stock else ()
    root = stage.GetRootLayer()
    return CheckResult(stage_path=root.realPath or root.identifier, findings=sorted(found),
                       validators=[rule.name for rule in RULES], unavailable=list(wanted), usd_validators=False)
