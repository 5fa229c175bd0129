"""prtusd's own validators of ``prtusd check``: the :class:`Rule` table and the rule functions.

:data:`RULES` lists every rule in the order they are documented: a
``prtusd:`` name, a one-sentence doc and a function that yields
:class:`Issue` records (:func:`error`, :func:`warning`). Prim rules
(``scope="prim"``) run on every prim applying ``PrtTransferAPI``: it is on a
mesh, its attributes are complete, its mode is coherent, its decisions are
well-formed, bands and precision are valid, its textures resolve and their
headers (:func:`prtusd.store.textures.read_texture_header`) and channel
counts agree with the prim, its UV primvar
(:func:`prtusd.usd.primvars.read_uv_primvar`) fits the mesh and [0, 1]. The
two stage rules recompute the T0 and T1 input hashes with the one freshness
rule (:class:`prtusd.store.provenance.StageInputs`) and report a stale
texture as an error. Attributes are read without raising (a rule whose
precondition another rule reports stays silent, so each problem is reported
once). :mod:`prtusd.tools.check` registers these functions as UsdValidation
validators and runs them with USD's own.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pxr import Usd, UsdGeom

from prtusd.bake.preview import preview_frame, preview_inputs
from prtusd.core.errors import PrtError
from prtusd.store import textures
from prtusd.store.provenance import StageInputs, bake_time
from prtusd.store.textures import read_texture_header
from prtusd.usd import assets, schema
from prtusd.usd.preview import preview_of, preview_texture
from prtusd.usd.primvars import read_uv_primvar

ERROR, WARNING, INFO = "ERROR", "WARNING", "INFO"
MIN_BANDS, MAX_BANDS = schema.MIN_BANDS, schema.MAX_BANDS
"""Bands ``check`` accepts: the range of ``prtusd bake --bands``."""


KEYWORD = "prtusd"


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
    opinion, as :func:`prtusd.usd.schema.read_transfer` does.
    """
    attr = prim.GetAttribute(name)
    value = attr.Get() if attr and attr.HasAuthoredValue() else None
    if value is None or not getattr(value, "path", ""):
        return "", ""
    if value.resolvedPath:
        return assets.shown(value.resolvedPath), value.path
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
                            (schema.INTERREFLECTION_FILE, "interreflection", 3),
                            (schema.TRANSFER_BACK_FILE, "transfer", 1),        # a two-sided mesh's back T0
                            (schema.INTERREFLECTION_EMISSION_FILE, "interreflection", 3)):   # one band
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
        if not file or not assets.exists(file):
            yield error(f"texture {asset} ({attr}) not found" + (f" at {file}" if file else ""))
            continue
        try:
            read_texture_header(file)
        except PrtError as exc:
            yield error(f"{attr}: {exc}")


def _rule_texture_header(prim) -> Iterable[Issue]:
    bands = _bands(prim)
    precision = _value(prim, schema.TRANSFER_PRECISION)
    prim_bands = bands
    for attr, kind, _per, file, asset in _textures(prim):
        bands = 1 if attr == schema.INTERREFLECTION_EMISSION_FILE else prim_bands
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
    prim_bands = bands
    for attr, kind, per, file, asset in _textures(prim):
        bands = 1 if attr == schema.INTERREFLECTION_EMISSION_FILE else prim_bands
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
    prims = [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
             if schema.has_transfer(p)]
    inputs = StageInputs(stage)
    for prim in prims:
        path = str(prim.GetPath())
        try:
            record = schema.read_transfer(prim)
        except PrtError:
            continue  # TransferAttributes or TransferMode reports it
        if not _uv_usable(prim, record):
            continue  # TransferUvPrimvar reports it
        try:
            if inputs.mesh(path, bake_time(record)) is None:
                yield warning("the mesh is not renderable at its bake time (invisible, guide, or no "
                              "faces left); its input hash is not checked", path)
                continue
            fresh = inputs.transfer(path, record)
        except PrtError as exc:
            yield error(f"the scene cannot be read, so input hashes cannot be checked: {exc}", "/")
            return
        if fresh.state == "stale":
            yield error(f"stale transfer texture: {fresh.reason}", path)


def _rule_interreflection_hash(stage) -> Iterable[Issue]:
    inputs = StageInputs(stage)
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
            if inputs.mesh(path, bake_time(record)) is None:
                continue  # TransferInputHash warns about it
            if not inputs.transfer(path, record).fresh:
                continue  # reported through its T0 (TransferInputHash, TransferTextureResolves)
            fresh = inputs.interreflection(path, record)
        except PrtError as exc:
            yield error(f"the scene cannot be read, so inter-reflection hashes cannot be checked: {exc}", "/")
            return
        if fresh.state == "stale":
            yield error(f"stale inter-reflection texture: {fresh.reason}", path)


def _rule_preview(stage) -> Iterable[Issue]:
    inputs = StageInputs(stage)
    now: dict = {}
    for prim in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        if not schema.has_transfer(prim):
            continue
        found = preview_of(prim)
        if found is None:
            continue
        path, (material, made) = str(prim.GetPath()), found
        texture = preview_texture(material)
        if texture is None or not texture.resolvedPath or not assets.exists(texture.resolvedPath):
            yield error(f"the preview material {material.GetPath()} names a texture that does not resolve "
                        f"({texture.path if texture else 'none'})", path)
            continue
        try:
            record = schema.read_transfer(prim)
        except PrtError:
            continue  # TransferAttributes reports it
        at = bake_time(record)
        if at not in now:
            try:
                now[at] = preview_inputs(inputs.scene(at))
            except PrtError as exc:
                yield error(f"the scene cannot be read, so previews cannot be checked: {exc}", "/")
                return
        mesh = inputs.mesh(path, at)
        frame = preview_frame(inputs.scene(at), mesh) if mesh is not None else ""
        changed = [what for what, key, value in (
            ("its orientation to the lights", "frame", frame),
            ("its transfer texture", "transfer", record.input_hash),
            ("its inter-reflection texture", "interreflection", record.interreflection_input_hash),
            ("the lights", "light", now[at]["light"]), ("the lights' intensity", "scale", now[at]["scale"]),
            ("a material", "materials", now[at]["materials"])) if made.get(key, "") != value]
        if made.get("prim") != path and made.get("prim") is not None and not changed:
            changed = [f"the prim it was made for ({made.get('prim')})"]
        if changed:
            yield error(f"stale preview look ({material.GetPath()}): {', '.join(changed)} changed since the "
                        "bake; re-bake with --preview", path)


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
    Rule("prtusd:PreviewLook",
         "A preview-purpose material a bake authored (bake --preview) names a texture that resolves and was "
         "made from the prim's current textures, the stage's lights (their intensity too) and materials "
         "(a stale look is an error).",
         _rule_preview, scope="stage"),
)
"""prtusd's validators, in the order they are documented."""
