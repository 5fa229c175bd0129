"""The ``PrtTransferAPI`` schema: authoring and reading of prt: attributes.

``PrtTransferAPI`` is a codeless, single-apply API schema defined in
``schemas/schema.usda``; ``usdGenSchema`` turns it into
``schemas/generatedSchema.usda`` and ``schemas/plugInfo.json``. Where the
plugin is installed, its registration with USD and its regeneration are
:mod:`prtusd.usd.plugin`'s (``SCHEMA_NAME`` and ``PLUGIN_NAME`` come from
there).

Conventions
-----------
- Authoring and reading need USD to know the schema
  (:func:`prtusd.usd.plugin.require_schema`): without it a
  :class:`~prtusd.core.errors.PrtError` says why, nothing is authored, and
  no prim reads as unbaked (``HasAPI`` would be false on every prim).
- The schema declares **no fallback values**. :func:`apply_transfer` authors
  every attribute explicitly, so a reader without the plugin and a reader
  with it see the same values, and an unauthored attribute means "no value".
- Attribute names live in this module as constants (``TRANSFER_FILE`` ...);
  :data:`ATTRIBUTES` lists every one with its value type and variability, in
  the order of the schema table of docs/conventions.md.
- Asset paths are authored as given (the overlay layer passes ``./name.exr``,
  relative to the layer); :func:`read_transfer` resolves them to absolute
  file paths, anchored to the layer that authored the opinion when the file
  does not exist.
- ``prt:bake:settings`` is JSON with sorted keys and no whitespace, so equal
  settings give equal strings (and equal input hashes downstream);
  ``prt:bake:decisions`` is canonical JSON the same way
  (:func:`decisions_json`), or "" when the bake decided nothing.
- **Modes** (``prt:transfer:mode``, :data:`MODES`): ``"texture"`` names the
  SH texture T0 in ``prt:transfer:file``; ``"analytic"`` stores no texture:
  nothing occludes the prim within the bake's tolerance, so its transfer is
  the unshadowed clamped cosine about the shading normal, which the renderer
  evaluates. An analytic prim authors ``prt:transfer:file`` and
  ``prt:interreflection:file`` as the empty asset path ``@@`` (authored, not
  left out, like a T1 that was not baked) and
  ``prt:interreflection:inputHash`` as ""; bands, UV primvar, samples, seed,
  input hash, precision and settings are authored as for a texture (the
  input hash covers the occluders, so an analytic prim goes stale when
  something comes to occlude it). ``prt:transfer:backFile`` names a second T0,
  of the back faces (normal −n, same UVs and bands), on a ``doubleSided``
  open mesh; the empty asset path (or none authored: older layers) means the
  back faces need none (a closed mesh never shows them).
  ``prt:interreflection:emissionFile`` names T1's emitted term (light of
  emissive materials reaching the prim, which does not scale with the light),
  beside T1 and stale with it; the empty asset path means none. A prim with a file and no mode attribute
  (a layer from before the attribute existed) reads as ``"texture"``.
- A prim *has a transfer record* (:func:`has_transfer`) when it applies the
  schema and authors a non-empty ``prt:transfer:file`` or any
  ``prt:transfer:mode``; a prim ``prtusd uv`` alone touched has neither.
- Wrong arguments from code raise ``ValueError``; a stage whose prt: data is
  incomplete raises :class:`~prtusd.core.errors.PrtError` naming the prim.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pxr import Sdf, Usd

from prtusd.core.errors import PrtError
from prtusd.core.version import __version__
from prtusd.usd.plugin import PLUGIN_NAME, SCHEMA_NAME, require_schema  # the names readers use as schema.*

TRANSFER_FILE = "prt:transfer:file"
TRANSFER_BANDS = "prt:transfer:bands"
UV_PRIMVAR = "prt:uvPrimvar"
BAKE_SAMPLES = "prt:bake:samples"
BAKE_SEED = "prt:bake:seed"
BAKE_INPUT_HASH = "prt:bake:inputHash"
INTERREFLECTION_FILE = "prt:interreflection:file"
INTERREFLECTION_INPUT_HASH = "prt:interreflection:inputHash"
UV_RESOLUTION = "prt:uv:resolution"
UV_PADDING = "prt:uv:padding"
BAKE_VERSION = "prt:bake:version"
BAKE_SETTINGS = "prt:bake:settings"
TRANSFER_PRECISION = "prt:transfer:precision"
TRANSFER_MODE = "prt:transfer:mode"
TRANSFER_FRAME = "prt:transfer:frame"
BAKE_DECISIONS = "prt:bake:decisions"
TRANSFER_BACK_FILE = "prt:transfer:backFile"
INTERREFLECTION_EMISSION_FILE = "prt:interreflection:emissionFile"

ATTRIBUTES: dict[str, tuple[Sdf.ValueTypeName, Sdf.Variability]] = {
    TRANSFER_FILE: (Sdf.ValueTypeNames.Asset, Sdf.VariabilityVarying),
    TRANSFER_BANDS: (Sdf.ValueTypeNames.Int, Sdf.VariabilityUniform),
    UV_PRIMVAR: (Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform),
    BAKE_SAMPLES: (Sdf.ValueTypeNames.Int, Sdf.VariabilityUniform),
    BAKE_SEED: (Sdf.ValueTypeNames.Int, Sdf.VariabilityUniform),
    BAKE_INPUT_HASH: (Sdf.ValueTypeNames.String, Sdf.VariabilityUniform),
    INTERREFLECTION_FILE: (Sdf.ValueTypeNames.Asset, Sdf.VariabilityVarying),
    INTERREFLECTION_INPUT_HASH: (Sdf.ValueTypeNames.String, Sdf.VariabilityUniform),
    UV_RESOLUTION: (Sdf.ValueTypeNames.Int, Sdf.VariabilityUniform),
    UV_PADDING: (Sdf.ValueTypeNames.Int, Sdf.VariabilityUniform),
    BAKE_VERSION: (Sdf.ValueTypeNames.String, Sdf.VariabilityUniform),
    BAKE_SETTINGS: (Sdf.ValueTypeNames.String, Sdf.VariabilityUniform),
    TRANSFER_PRECISION: (Sdf.ValueTypeNames.String, Sdf.VariabilityUniform),
    TRANSFER_MODE: (Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform),
    TRANSFER_FRAME: (Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform),
    BAKE_DECISIONS: (Sdf.ValueTypeNames.String, Sdf.VariabilityUniform),
    TRANSFER_BACK_FILE: (Sdf.ValueTypeNames.Asset, Sdf.VariabilityVarying),
    INTERREFLECTION_EMISSION_FILE: (Sdf.ValueTypeNames.Asset, Sdf.VariabilityVarying),
}
"""Every attribute of ``PrtTransferAPI``: name → (value type, variability)."""

PRECISIONS = ("half", "float")
MODE_TEXTURE = "texture"
MODE_ANALYTIC = "analytic"
MODES = (MODE_TEXTURE, MODE_ANALYTIC)
"""The ``prt:transfer:mode`` tokens (the schema's allowedTokens)."""
FRAME_WORLD = "world"
FRAME_OBJECT = "object"
FRAMES = (FRAME_WORLD, FRAME_OBJECT)
"""The ``prt:transfer:frame`` tokens: ``object`` (every bake now: T0/T1 in the prim's own frame,
:func:`prtusd.usd.xform.prim_frame`), ``world`` (the fallback: layers from before it existed)."""
DECISION_ORDER = ("bands", "resolution", "mode", "samples", "precision", "interreflection")
"""The decisions a bake records in ``prt:bake:decisions``, in the order reports list them."""
MIN_BANDS, MAX_BANDS = 1, 16
"""The range of ``prt:transfer:bands``: what a bake may be asked for (``--bands``, ``--max-bands``), what
authoring accepts and what ``check`` accepts."""

# --------------------------------------------------------------------------
# Records


@dataclass(frozen=True)
class UvRecord:
    """The UV attributes of ``PrtTransferAPI`` on one prim."""

    primvar: str                   # primvar name without "primvars:"
    resolution: int                # texels per side the UVs were packed for; 0 = unknown
    padding: int                   # texels between charts at that resolution; 0 = unknown


@dataclass(frozen=True)
class TransferRecord:
    """Everything ``PrtTransferAPI`` says about one baked prim.

    For authoring (:func:`prtusd.usd.overlay.author_transfer`) ``file`` and
    ``interreflection_file`` are the texture files, absolute or relative to
    the overlay's folder, and ``uv_resolution``/``uv_padding`` of 0 keep what
    the prim already records; read back by
    :func:`read_transfer` they are absolute paths ("" where none is authored)
    and ``file_asset`` / ``interreflection_asset`` hold the asset paths as
    authored.

    ``mode`` is ``"texture"`` or ``"analytic"`` (module docs; ``file`` and
    ``interreflection_file`` are "" for an analytic prim). ``decisions`` is
    the canonical JSON of ``prt:bake:decisions`` ("" when none); for
    authoring it may also be a mapping.
    """

    file: str
    bands: int
    uv_primvar: str
    samples: int
    seed: int
    input_hash: str
    precision: str = "half"
    settings: str = "{}"           # JSON, sorted keys
    version: str = ""
    interreflection_file: str = ""
    interreflection_input_hash: str = ""
    uv_resolution: int = 0
    uv_padding: int = 0
    file_asset: str = ""
    interreflection_asset: str = ""
    mode: str = MODE_TEXTURE
    decisions: str = ""            # JSON, sorted keys; "" = none recorded
    frame: str = FRAME_WORLD       # FRAMES; "world" where unauthored (older layers)
    back_file: str = ""            # the back-face T0 of a two-sided open mesh; "" for none
    back_asset: str = ""
    emission_file: str = ""        # T1's emitted term (one band, RGB, absolute units); "" for none
    emission_asset: str = ""

    @property
    def analytic(self) -> bool:
        """True when the prim has no texture: the renderer evaluates the unshadowed clamped cosine."""
        return self.mode == MODE_ANALYTIC

    @property
    def decisions_dict(self) -> dict[str, Any]:
        """``decisions`` parsed: decision name → entry (``{"value": ..., "reason": ..., ...}``).

        Returns ``{}`` for "" (older layers, forced settings). Entries may be
        missing; readers must not assume any.

        Raises
        ------
        ValueError
            ``decisions`` is not JSON or not a JSON object.
        """
        return _decisions_dict(self.decisions)

    @property
    def coefficients(self) -> int:
        """k = B², the channel count of the transfer texture."""
        return self.bands * self.bands

    @property
    def settings_dict(self) -> dict[str, Any]:
        """``settings`` parsed from JSON."""
        return json.loads(self.settings) if self.settings else {}


def settings_json(settings: Mapping[str, Any] | str) -> str:
    """Canonical JSON of bake settings: sorted keys, no whitespace."""
    if isinstance(settings, str):
        settings = json.loads(settings)
    return json.dumps(dict(settings), sort_keys=True, separators=(",", ":"))


def _decisions_dict(decisions: Mapping[str, Any] | str | None) -> dict[str, Any]:
    if not decisions:
        return {}
    value = json.loads(decisions) if isinstance(decisions, str) else decisions
    if not isinstance(value, Mapping):
        raise ValueError(f"{BAKE_DECISIONS} must be a JSON object, got {type(value).__name__}")
    return dict(value)


def decisions_json(decisions: Mapping[str, Any] | str | None) -> str:
    """Canonical JSON of per-prim bake decisions (sorted keys, no whitespace); "" for none.

    Parameters
    ----------
    decisions : mapping, JSON str or None
        Decision name → ``{"value": ..., "reason": ..., ...}``; an empty
        mapping, "" or None give "".

    Raises
    ------
    ValueError
        A string that is not JSON, or JSON that is not an object.
    """
    value = _decisions_dict(decisions)
    return json.dumps(value, sort_keys=True, separators=(",", ":")) if value else ""


# --------------------------------------------------------------------------
# Authoring


def _check_uv_primvar(name: str) -> None:
    if name.startswith("primvars:") or not Sdf.Path.IsValidNamespacedIdentifier(name):
        raise ValueError(f"uv_primvar must be a primvar name without 'primvars:', got {name!r}")


def _set(prim: Usd.Prim, name: str, value: Any) -> None:
    type_name, variability = ATTRIBUTES[name]
    # CreateAttribute authors the type and variability too: the layer stays
    # readable by a USD without this plugin.
    attr = prim.CreateAttribute(name, type_name, custom=False, variability=variability)
    if not attr.Set(value):
        raise RuntimeError(f"could not author {name} on {prim.GetPath()}")


def _apply(prim: Usd.Prim) -> None:
    require_schema()
    if not prim or not prim.IsValid():
        raise ValueError(f"not a valid prim: {prim}")
    if prim.IsInstanceProxy() or prim.IsInPrototype():
        raise ValueError(
            f"{prim.GetPath()} is inside an instance: turn instanceable off on the "
            "instance first (prtusd.usd.overlay.set_instanceable_off)"
        )
    if not prim.HasAPI(SCHEMA_NAME) and not prim.ApplyAPI(SCHEMA_NAME):
        raise RuntimeError(f"could not apply {SCHEMA_NAME} to {prim.GetPath()}")


def apply_uv(prim: Usd.Prim, *, uv_primvar: str, resolution: int, padding: int) -> None:
    """Apply ``PrtTransferAPI`` and author the UV attributes (``prtusd uv``).

    Authors ``prt:uvPrimvar``, ``prt:uv:resolution`` and ``prt:uv:padding``
    on the stage's current edit target.
    """
    _check_uv_primvar(uv_primvar)
    if resolution < 0 or padding < 0:
        raise ValueError(f"resolution and padding must be >= 0, got {resolution}, {padding}")
    _apply(prim)
    _set(prim, UV_PRIMVAR, uv_primvar)
    _set(prim, UV_RESOLUTION, int(resolution))
    _set(prim, UV_PADDING, int(padding))


def apply_transfer(
    prim: Usd.Prim,
    *,
    file: str,
    bands: int,
    uv_primvar: str,
    samples: int,
    seed: int,
    input_hash: str,
    precision: str,
    settings: Mapping[str, Any] | str,
    version: str | None = None,
    interreflection_file: str = "",
    interreflection_input_hash: str = "",
    uv_resolution: int | None = None,
    uv_padding: int | None = None,
    mode: str = MODE_TEXTURE,
    decisions: Mapping[str, Any] | str | None = "",
    frame: str = FRAME_WORLD,
    back_file: str = "",
    emission_file: str = "",
) -> None:
    """Apply ``PrtTransferAPI`` to ``prim`` and author every one of its attributes.

    Writes to the stage's current edit target (the overlay layer).

    Parameters
    ----------
    prim : Usd.Prim
        A mesh prim, not inside an instance.
    file : str
        Asset path of the transfer texture T0, as it should be authored
        (``./name.exr``, relative to the edit target's layer); "" for an
        analytic prim (authored as the empty asset path).
    bands : int
        SH bands B (``MIN_BANDS`` … ``MAX_BANDS``).
    uv_primvar : str
        Name of the UV primvar, without ``primvars:``.
    samples, seed : int
        Rays per texel (cap) and the RNG seed.
    input_hash : str
        Hash of what the bake of T0 read.
    precision : {"half", "float"}
        Channel type of the textures.
    settings : mapping or JSON str
        The bake settings; stored as canonical JSON.
    version : str, optional
        prtusd's version; default the running package's.
    interreflection_file, interreflection_input_hash : str
        T1's asset path and hash; "" (authored as such) when no T1 was baked.
    uv_resolution, uv_padding : int, optional
        What the UVs were packed for; None keeps the prim's composed value
        (0 when it has none: UVs that prtusd did not pack).
    mode : {"texture", "analytic"}
        ``"texture"`` needs ``file``; ``"analytic"`` needs ``file``,
        ``interreflection_file`` and ``interreflection_input_hash`` empty.
    decisions : mapping, JSON str or None
        The per-prim decisions of the bake; stored as canonical JSON
        (:func:`decisions_json`), "" when none.
    back_file : str
        Asset path of the back-face T0 (a ``doubleSided`` open mesh, texture mode only); "" (authored
        as the empty asset path) for none.
    emission_file : str
        Asset path of T1's emitted term (light from emissive materials reaching the prim, one band);
        "" for none.

    Raises
    ------
    ValueError
        An argument out of range, or ``file`` / T1 arguments that disagree
        with ``mode``; nothing is authored then.
    """
    _check_uv_primvar(uv_primvar)
    if not MIN_BANDS <= int(bands) <= MAX_BANDS:
        raise ValueError(f"bands must be in {MIN_BANDS}..{MAX_BANDS}, got {bands}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if int(samples) < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    if mode == MODE_TEXTURE and not file:
        raise ValueError("file must name the transfer texture")
    if mode == MODE_ANALYTIC and (file or interreflection_file or interreflection_input_hash or back_file
                                  or emission_file):
        raise ValueError("an analytic prim has no texture: file, interreflection_file and "
                         "interreflection_input_hash must be empty")
    decisions = decisions_json(decisions)
    if version is None:
        version = __version__
    settings = settings_json(settings)
    uv = read_uv(prim) if prim.HasAPI(SCHEMA_NAME) else None
    if uv_resolution is None:
        uv_resolution = uv.resolution if uv is not None else 0
    if uv_padding is None:
        uv_padding = uv.padding if uv is not None else 0

    _apply(prim)
    values = {
        TRANSFER_FILE: Sdf.AssetPath(file),
        TRANSFER_BANDS: int(bands),
        UV_PRIMVAR: uv_primvar,
        BAKE_SAMPLES: int(samples),
        BAKE_SEED: int(seed),
        BAKE_INPUT_HASH: str(input_hash),
        INTERREFLECTION_FILE: Sdf.AssetPath(interreflection_file),
        INTERREFLECTION_INPUT_HASH: str(interreflection_input_hash),
        UV_RESOLUTION: int(uv_resolution),
        UV_PADDING: int(uv_padding),
        BAKE_VERSION: str(version),
        BAKE_SETTINGS: settings,
        TRANSFER_PRECISION: precision,
        TRANSFER_MODE: mode,
        TRANSFER_FRAME: frame,
        BAKE_DECISIONS: decisions,
        TRANSFER_BACK_FILE: Sdf.AssetPath(back_file),
        INTERREFLECTION_EMISSION_FILE: Sdf.AssetPath(emission_file),
    }
    assert values.keys() == ATTRIBUTES.keys()
    for name, value in values.items():
        _set(prim, name, value)


# --------------------------------------------------------------------------
# Reading


def _get(prim: Usd.Prim, name: str) -> Any:
    attr = prim.GetAttribute(name)
    return attr.Get() if attr and attr.HasAuthoredValue() else None


def _resolve_asset(prim: Usd.Prim, name: str) -> tuple[str, str]:
    """(absolute path or "", authored asset path or "") of an asset attribute."""
    attr = prim.GetAttribute(name)
    value = attr.Get() if attr and attr.HasAuthoredValue() else None
    if value is None or not value.path:
        return "", ""
    if value.resolvedPath:
        return os.path.normpath(value.resolvedPath), value.path
    # The file does not exist (yet): anchor to the layer of the strongest opinion.
    stack = attr.GetPropertyStack(Usd.TimeCode.Default())
    for spec in stack:
        if spec.HasDefaultValue():
            return os.path.normpath(spec.layer.ComputeAbsolutePath(value.path)), value.path
    return value.path, value.path


def has_transfer(prim: Usd.Prim) -> bool:
    """True when ``prim`` applies ``PrtTransferAPI`` and holds a bake's transfer record.

    That is: it names a transfer texture, or it authors ``prt:transfer:mode``
    (an analytic prim names no texture). A prim only ``prtusd uv`` touched
    has neither.

    Raises
    ------
    PrtError
        USD does not know the schema (:func:`prtusd.usd.plugin.require_schema`):
        every prim would read as unbaked.
    """
    require_schema()
    if not prim or not prim.HasAPI(SCHEMA_NAME):
        return False
    if _get(prim, TRANSFER_MODE) is not None:
        return True
    value = _get(prim, TRANSFER_FILE)
    return value is not None and bool(getattr(value, "path", ""))


def read_mode(prim: Usd.Prim) -> str:
    """``prt:transfer:mode`` as authored; ``"texture"`` when unauthored (older layers).

    The token is returned as is, also when it is not one of :data:`MODES`.
    """
    value = _get(prim, TRANSFER_MODE) if prim else None
    return MODE_TEXTURE if value is None else str(value)


def read_uv(prim: Usd.Prim) -> UvRecord | None:
    """The UV attributes of ``prim``, or None when it has no ``prt:uvPrimvar``.

    Missing ``prt:uv:resolution``/``padding`` read as 0 (unknown). PrtError
    when USD does not know the schema, as :func:`has_transfer`.
    """
    require_schema()
    if not prim or not prim.HasAPI(SCHEMA_NAME):
        return None
    name = _get(prim, UV_PRIMVAR)
    if not name:
        return None
    return UvRecord(
        primvar=str(name),
        resolution=int(_get(prim, UV_RESOLUTION) or 0),
        padding=int(_get(prim, UV_PADDING) or 0),
    )


def read_transfer(prim: Usd.Prim) -> TransferRecord | None:
    """The transfer record of ``prim``, or None when it has none (:func:`has_transfer`).

    Raises
    ------
    PrtError
        The prim has a transfer record but lacks bands, UV primvar, samples
        or seed; its mode is not one of :data:`MODES`; or it is in texture
        mode with no texture. (An analytic prim that also names a texture is
        returned as read, ``mode`` winning; ``prtusd check`` reports it.)
    """
    if not has_transfer(prim):
        return None
    mode = read_mode(prim)
    if mode not in MODES:
        raise PrtError(f"{prim.GetPath()} has {TRANSFER_MODE} = {mode!r}; it must be one of "
                       f"{', '.join(MODES)}: re-run prtusd bake")
    required = (TRANSFER_BANDS, UV_PRIMVAR, BAKE_SAMPLES, BAKE_SEED)
    missing = [name for name in required if _get(prim, name) is None]
    if missing:
        what = TRANSFER_FILE if mode == MODE_TEXTURE else f"{TRANSFER_MODE} = {mode!r}"
        raise PrtError(
            f"{prim.GetPath()} has {what} but no {', '.join(missing)}: "
            "re-run prtusd bake"
        )
    file, file_asset = _resolve_asset(prim, TRANSFER_FILE)
    t1, t1_asset = _resolve_asset(prim, INTERREFLECTION_FILE)
    back, back_asset = _resolve_asset(prim, TRANSFER_BACK_FILE)
    emission, emission_asset = _resolve_asset(prim, INTERREFLECTION_EMISSION_FILE)
    if mode == MODE_TEXTURE and not file_asset:
        raise PrtError(f"{prim.GetPath()} is in {MODE_TEXTURE} mode but names no {TRANSFER_FILE}: "
                       "re-run prtusd bake")
    return TransferRecord(
        file=file,
        bands=int(_get(prim, TRANSFER_BANDS)),
        uv_primvar=str(_get(prim, UV_PRIMVAR)),
        samples=int(_get(prim, BAKE_SAMPLES)),
        seed=int(_get(prim, BAKE_SEED)),
        input_hash=_get(prim, BAKE_INPUT_HASH) or "",
        precision=_get(prim, TRANSFER_PRECISION) or "half",
        settings=_get(prim, BAKE_SETTINGS) or "{}",
        version=_get(prim, BAKE_VERSION) or "",
        interreflection_file=t1,
        interreflection_input_hash=_get(prim, INTERREFLECTION_INPUT_HASH) or "",
        uv_resolution=int(_get(prim, UV_RESOLUTION) or 0),
        uv_padding=int(_get(prim, UV_PADDING) or 0),
        file_asset=file_asset,
        interreflection_asset=t1_asset,
        mode=mode,
        decisions=_get(prim, BAKE_DECISIONS) or "",
        frame=_read_frame(prim),
        back_file=back,
        back_asset=back_asset,
        emission_file=emission,
        emission_asset=emission_asset,
    )


def _read_frame(prim: Usd.Prim) -> str:
    """``prt:transfer:frame``; ``world`` when unauthored. PrtError for another token."""
    value = _get(prim, TRANSFER_FRAME)
    if value is None or value == "":
        return FRAME_WORLD
    if value not in FRAMES:
        raise PrtError(f"{prim.GetPath()} has {TRANSFER_FRAME} = {value!r}; it must be one of "
                       f"{', '.join(FRAMES)}: re-run prtusd bake")
    return str(value)
