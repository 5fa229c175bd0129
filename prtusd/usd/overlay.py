"""The overlay layer written by ``prtusd uv`` and ``prtusd bake``.

An overlay is a new layer OUT (text ``.usda``/``.usd``, or binary ``.usdc``) that sublayers the source stage
IN and holds only ``over``s: the UV primvars, ``PrtTransferAPI`` and its
attributes, and ``instanceable = false`` on the instances it had to open.

Conventions
-----------
- **Never writes the source.** IN and every layer it uses are only read; an
  OUT that is one of them is refused (PrtError).
- **Relative paths.** The sublayer and every texture asset path are relative
  to OUT's folder (``./in.usda``, ``../scenes/in.usda``, ``./mesh.exr``), so
  OUT, IN and the textures can move together. Texture paths handed to the
  helpers may be absolute or already relative to OUT's folder (asset-path
  style, ``./out.textures/mesh.exr``); a relative path is never taken
  relative to the working directory.
- **Stage metadata.** USD ignores a sublayer's stage metadata and rescales a
  sublayer's time samples when its time-code rate differs, so the overlay
  copies :data:`COPIED_METADATA` from IN's root layer, each one only when IN
  authors it: an unauthored value falls back to the same default on both
  stages, so the composed overlay stage reports what IN's stage reports.
- **Authoring.** The overlay keeps an in-memory layer (never saved under its
  identifier, a hidden unique name in OUT's folder so relative paths resolve
  as they will in OUT) and a stage opened on it with the overlay as edit
  target; authoring goes through that stage, so USD creates the ``over``
  chain to each edited prim.
- **Instances.** USD allows no opinions inside instance proxies.
  :func:`set_instanceable_off` authors ``instanceable = false`` on an
  instance prim (the proxies under it become ordinary prims that take their
  own opinions); :func:`make_editable` does it for every instance above a
  path, outermost first. The authoring helpers call :func:`make_editable`
  themselves; every instance opened is listed in
  ``Overlay.opened_instances`` so the caller can say so (the bake warns
  :func:`opened_instance_warning` per instance); :func:`de_instanced` finds
  them again on a composed stage (``prtusd inspect``).
- **Atomic saves.** :meth:`Overlay.save` exports to a temporary name in OUT's
  folder and renames it (:func:`prtusd.core.output.atomic_output`); :meth:`Overlay.save_to`
  writes to a path the caller made temporary (:class:`prtusd.core.output.OutputSet`, which
  renames the layer last, after its textures).
"""

from __future__ import annotations

import itertools
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from prtusd.core.errors import PrtError
from prtusd.core.output import atomic_output
from prtusd.usd import schema

COPIED_METADATA = (
    "defaultPrim",
    "upAxis",
    "metersPerUnit",
    "kilogramsPerUnit",
    "timeCodesPerSecond",
    "framesPerSecond",
    "startTimeCode",
    "endTimeCode",
    "startFrame",
    "endFrame",
    "renderSettingsPrimPath",
    "colorConfiguration",
    "colorManagementSystem",
    "expressionVariables",
    "fallbackPrimTypes",
)
"""Root-layer metadata copied from IN to OUT when IN authors it: every stage
metadatum that changes how the composed stage reads (``startFrame``/``endFrame``
are the legacy spellings the time codes fall back to; ``colorConfiguration`` is
an asset path, re-anchored to OUT's folder by :func:`_copied_info`)."""

COPIED_CUSTOM_DATA = ("primaryCamera",)
"""``customLayerData`` keys copied from IN (the sample stages' primary camera)."""

OVERLAY_DOC = "prtusd overlay: overs on the sublayered stage, which is never written."
"""The ``documentation`` of every overlay layer; :func:`de_instanced` tells prtusd's layers by it."""

OPENED_INSTANCE_REASON = (
    "stage-scope bake: each instance is baked on its own (every copy sees a different neighbourhood, "
    "and USD takes no per-copy opinions inside an instance), so the layer authors instanceable = false "
    "on it; `--scope asset` keeps instancing (component assets baked once, on their own)")
"""Why a bake opens instances: its warnings and ``prtusd inspect`` give this reason."""

TEXT_SUFFIXES = (".usda", ".usd")
LAYER_SUFFIXES = (*TEXT_SUFFIXES, ".usdc")
"""Suffixes OUT may have: text (``.usd`` is written as text) or ``.usdc`` (binary crate)."""
_counter = itertools.count()


def _anchored(target: Path, folder: Path) -> str:
    """``target`` as a USD anchored path relative to ``folder`` (``./x``, ``../x``)."""
    rel = Path(os.path.relpath(target, folder)).as_posix()
    return rel if rel.startswith("../") else f"./{rel}"


def _tf_message(exc: Exception) -> str:
    """The message of a Tf error, without its C++ location, on one line."""
    text = str(exc).strip()
    match = re.search(r" : '(.*)'\s*$", text, re.S)
    return " ".join((match.group(1) if match else text).split())


def _copied_info(src_layer: Sdf.Layer, key: str, value, folder: Path):
    """``value`` of IN's metadatum ``key`` as OUT must author it.

    An asset path (``colorConfiguration``) that IN's layer resolves relative to
    itself (``./``, ``../``, or a search path found beside IN) is re-anchored
    to OUT's folder; anything else is copied as it is.
    """
    path = value.path if isinstance(value, Sdf.AssetPath) else ""
    if not path or os.path.isabs(path) or ":" in path.split("/")[0] or not src_layer.realPath:
        return value      # nothing, absolute, a URI or a layer without a file: as it is
    local = Path(os.path.normpath(Path(src_layer.realPath).parent / path))
    if path.startswith(("./", "../")) or local.exists():
        return Sdf.AssetPath(_anchored(local, folder))
    return value          # a search path the resolver looks up elsewhere


def _open_source_layer(source: Path) -> Sdf.Layer:
    if not source.is_file():
        raise PrtError(f"stage {source} does not exist")
    try:
        layer = Sdf.Layer.FindOrOpen(str(source))
    except Exception as exc:  # Tf.ErrorException: keep the parser's message only
        raise PrtError(f"cannot read stage {source}: {_tf_message(exc)}") from None
    if layer is None:
        raise PrtError(f"cannot read stage {source}")
    return layer


def _check_out_folder(folder: Path) -> None:
    """PrtError unless ``folder`` exists writable or can be created (it is not created here)."""
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise PrtError(f"cannot create output folder {folder}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PrtError(f"output folder {existing} is not writable")


@dataclass
class Overlay:
    """An overlay layer being authored over a source stage.

    Attributes
    ----------
    source_path, out_path : Path
        Absolute paths of IN and OUT.
    layer : Sdf.Layer
        The in-memory overlay layer (only ``over``s).
    stage : Usd.Stage
        The composed stage (overlay over IN), edit target = ``layer``.
    opened_instances : list of str
        Instance prims whose ``instanceable`` this overlay turned off.
    """

    source_path: Path
    out_path: Path
    layer: Sdf.Layer
    stage: Usd.Stage
    opened_instances: list[str] = field(default_factory=list)

    @property
    def folder(self) -> Path:
        """OUT's folder: relative asset paths are relative to it."""
        return self.out_path.parent

    def prim(self, prim_path: str | Sdf.Path) -> Usd.Prim:
        """The composed prim at ``prim_path``; ValueError when there is none."""
        prim = self.stage.GetPrimAtPath(Sdf.Path(str(prim_path)))
        if not prim:
            raise ValueError(f"no prim at {prim_path} in {self.source_path}")
        return prim

    def asset_path(self, file: str | os.PathLike) -> str:
        """The asset path to author for ``file``, relative to OUT's folder (``./name.exr``).

        ``file`` is absolute, or relative to OUT's folder (not to the working
        directory).
        """
        path = Path(file)
        return _anchored(Path(os.path.normpath(self.folder / path)), self.folder)

    def to_string(self) -> str:
        """The layer as .usda text."""
        return self.layer.ExportToString()

    def save_to(self, path: str | os.PathLike) -> None:
        """Write the layer to ``path`` in OUT's format (not atomic; for ``OutputSet`` temporaries).

        ``path`` must be in OUT's folder, or the relative paths would be wrong.
        """
        path = Path(os.path.abspath(path))
        if path.parent != self.folder:
            raise ValueError(f"{path} is not in OUT's folder {self.folder}")
        _export_layer(self.layer, path)

    def save(self) -> Path:
        """Write OUT atomically (temporary name in its folder, then rename); returns OUT."""
        with atomic_output(self.out_path) as tmp:
            self.save_to(tmp)
        return self.out_path


def _export_layer(layer: Sdf.Layer, path: Path) -> None:
    # The format follows the suffix (.usdc: crate), and .usd is text (it would default to crate).
    args = {"format": "usda"} if path.suffix == ".usd" else {}
    if not layer.Export(str(path), args=args):
        raise PrtError(f"cannot write layer {path}")


def _check_out_name(out: Path) -> None:
    if out.suffix == ".usdz":
        raise PrtError(f"output {out}: a bake writes a .usda or .usdc layer beside its textures; "
                       f"package it afterwards with `prtusd package`")
    if out.suffix not in LAYER_SUFFIXES:
        raise PrtError(f"output {out} must be a .usda, .usdc or .usd file")
    if out.is_dir():
        raise PrtError(f"output {out} is a folder")
    _check_out_folder(out.parent)


def _check_not_input(out: Path, stage: Usd.Stage, overlay: Sdf.Layer | None = None) -> None:
    target = os.path.realpath(out)
    for used in stage.GetUsedLayers():
        if used != overlay and used.realPath and os.path.realpath(used.realPath) == target:
            raise PrtError(f"output {out} is the input stage or one of its layers; choose another name")


def check_output_path(source_path: str | os.PathLike, out_path: str | os.PathLike) -> None:
    """Refuse an OUT that :func:`create_overlay` would refuse, before any work is done.

    PrtError when IN is missing or unparsable, OUT is not ``.usda``/``.usdc``/``.usd``,
    its folder cannot be written or created, or OUT is IN or one of the
    layers IN's stage uses (sublayers, references, payloads).
    """
    source = Path(os.path.abspath(source_path))
    out = Path(os.path.abspath(out_path))
    _check_out_name(out)
    _open_source_layer(source)
    stage = Usd.Stage.Open(str(source), Usd.Stage.LoadAll)
    _check_not_input(out, stage)


def create_overlay(source_path: str | os.PathLike, out_path: str | os.PathLike) -> Overlay:
    """Start an overlay OUT over the stage IN (nothing is written until ``save``).

    Parameters
    ----------
    source_path : path
        IN, a USD stage file.
    out_path : path
        OUT, a ``.usda`` (or text ``.usd``) or ``.usdc`` file; its folder must be writable
        or creatable (it is created by ``save``, not here).

    Returns
    -------
    Overlay
        With IN sublayered by a path relative to OUT's folder and IN's stage
        metadata copied (:data:`COPIED_METADATA`, where IN authors it).

    Raises
    ------
    PrtError
        IN is missing or unparsable; OUT has another suffix, is IN or one of
        IN's layers, or its folder is not writable.
    """
    source = Path(os.path.abspath(source_path))
    out = Path(os.path.abspath(out_path))
    _check_out_name(out)
    src_layer = _open_source_layer(source)

    ident = out.parent / f".{out.stem}.overlay-{os.getpid()}-{next(_counter)}.usda"
    layer = Sdf.Layer.New(Sdf.FileFormat.FindByExtension("usda"), str(ident))
    layer.subLayerPaths.append(_anchored(source, out.parent))
    layer.documentation = OVERLAY_DOC
    src_root = src_layer.pseudoRoot
    for key in COPIED_METADATA:
        if src_root.HasInfo(key):
            layer.pseudoRoot.SetInfo(key, _copied_info(src_layer, key, src_root.GetInfo(key), out.parent))
    # customLayerData is per layer too: keep the keys prtusd reads.
    src_custom = dict(src_layer.customLayerData)
    kept = {k: src_custom[k] for k in COPIED_CUSTOM_DATA if k in src_custom}
    if kept:
        layer.customLayerData = kept

    stage = Usd.Stage.Open(layer, Usd.Stage.LoadAll)
    if stage is None:
        raise PrtError(f"cannot compose stage {source}")
    _check_not_input(out, stage, layer)
    stage.SetEditTarget(Usd.EditTarget(layer))
    return Overlay(source_path=source, out_path=out, layer=layer, stage=stage)


# --------------------------------------------------------------------------
# Authoring helpers


def _open_instance(overlay: Overlay, prim: Usd.Prim) -> str:
    prim.SetInstanceable(False)
    path = str(prim.GetPath())
    if path not in overlay.opened_instances:
        overlay.opened_instances.append(path)
    return path


#: customData key on an opened instance in the overlay: why the bake opened it (read by :func:`de_instanced`).
OPEN_REASON_KEY = "prt:deInstanced"


def note_open_reason(overlay: Overlay, prim: str, reason: str) -> None:
    """Record in the overlay why the instance ``prim`` was opened (``customData``, :data:`OPEN_REASON_KEY`)."""
    spec = overlay.layer.GetPrimAtPath(prim)
    if spec is not None:
        spec.SetInfo("customData", {**dict(spec.GetInfo("customData") or {}), OPEN_REASON_KEY: reason})


def opened_instance_warning(prim: str, reason: str | None = None) -> str:
    """The warning a bake gives for the instance ``prim`` its layer opened (``reason``: why, else the general
    :data:`OPENED_INSTANCE_REASON`)."""
    return f"de-instanced {prim}: {reason or OPENED_INSTANCE_REASON}"


def de_instanced(stage: Usd.Stage) -> list[dict[str, str]]:
    """The prims of ``stage`` whose strongest ``instanceable`` opinion is false over a weaker true.

    Returns
    -------
    list of dict
        Per such prim, sorted by path: ``path``, ``layer`` (identifier of the
        layer saying false), ``instancedIn`` (the strongest layer saying
        true) and ``reason``: the reason the bake noted (:func:`note_open_reason`),
        else :data:`OPENED_INSTANCE_REASON`, when the false opinion is in a
        prtusd overlay (:data:`OVERLAY_DOC`); else which layer turned it off.
    """
    found = []
    for prim in Usd.PrimRange.Stage(stage):
        if not prim.HasAuthoredInstanceable():
            continue
        opinions = [(spec.layer, spec.GetInfo("instanceable")) for spec in prim.GetPrimStack()
                    if spec.HasInfo("instanceable")]
        if not opinions or opinions[0][1]:
            continue
        weaker = next((layer for layer, value in opinions[1:] if value), None)
        if weaker is None:
            continue
        layer = opinions[0][0]
        noted = (layer.GetPrimAtPath(prim.GetPath()).customData or {}).get(OPEN_REASON_KEY)
        reason = ((noted or OPENED_INSTANCE_REASON) if layer.documentation == OVERLAY_DOC
                  else f"instanceable = false authored in {layer.identifier}")
        found.append({"path": str(prim.GetPath()), "layer": layer.identifier,
                      "instancedIn": weaker.identifier, "reason": reason})
    return sorted(found, key=lambda d: d["path"])


def make_editable(overlay: Overlay, prim_path: str | Sdf.Path) -> list[str]:
    """Turn off ``instanceable`` on every instance above ``prim_path``, outermost first.

    Afterwards ``prim_path`` is no instance proxy and takes opinions.

    Returns
    -------
    list of str
        The instance prims opened by this call (empty when ``prim_path`` was
        not inside an instance).
    """
    opened = []
    path = Sdf.Path(str(prim_path))
    while overlay.prim(path).IsInstanceProxy():
        # The nearest ancestor that is no proxy is the outermost instance left.
        outer = overlay.prim(path).GetParent()
        while outer.IsInstanceProxy():
            outer = outer.GetParent()
        opened.append(_open_instance(overlay, outer))
    return opened


def set_instanceable_off(overlay: Overlay, prim_path: str | Sdf.Path) -> list[str]:
    """Author ``instanceable = false`` on the instance at ``prim_path``.

    Instances above it (nested instancing) are opened first, outermost first;
    the prims under it stop being instance proxies and can take opinions (a
    primvar, the schema). A prim that is no instance is left alone.

    Returns
    -------
    list of str
        The instance prims opened by this call, also appended to
        ``overlay.opened_instances``.
    """
    opened = make_editable(overlay, prim_path)
    prim = overlay.prim(prim_path)
    if prim.IsInstance():
        opened.append(_open_instance(overlay, prim))
    return opened


def _editable_prim(overlay: Overlay, prim_path: str | Sdf.Path) -> Usd.Prim:
    make_editable(overlay, prim_path)
    return overlay.prim(prim_path)


def author_uv_primvar(
    overlay: Overlay,
    prim_path: str | Sdf.Path,
    name: str,
    uv: np.ndarray,
    *,
    resolution: int,
    padding: int,
) -> None:
    """Author the transfer UVs of a mesh and record them in ``PrtTransferAPI``.

    Parameters
    ----------
    overlay : Overlay
    prim_path : str
        A ``UsdGeomMesh``; instances above it are opened (:func:`make_editable`).
    name : str
        Primvar name without ``primvars:``; also authored as ``prt:uvPrimvar``.
    uv : (C, 2) float
        One UV per face-vertex corner (C = len(faceVertexIndices)), USD's st
        convention ((0, 0) = lower-left of the image).
    resolution, padding : int
        Texels per side the UVs were packed for, and the gap between charts.

    Notes
    -----
    The primvar is faceVarying ``texCoord2f[]`` without indices; when IN's
    primvar of that name is indexed, the overlay blocks its indices.
    """
    prim = _editable_prim(overlay, prim_path)
    mesh = UsdGeom.Mesh(prim)
    if not mesh:
        raise ValueError(f"{prim_path} is not a UsdGeomMesh")
    uv = np.asarray(uv, dtype=np.float32)
    corners = len(mesh.GetFaceVertexIndicesAttr().Get() or [])
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.shape[0] != corners:
        raise ValueError(f"uv for {prim_path} must be ({corners}, 2), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError(f"uv for {prim_path} holds NaN/Inf")
    primvar = UsdGeom.PrimvarsAPI(prim).CreatePrimvar(
        name, Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying
    )
    primvar.Set(Vt.Vec2fArray.FromNumpy(uv))
    if primvar.IsIndexed():  # indices from IN would re-index our per-corner values
        primvar.BlockIndices()
    schema.apply_uv(prim, uv_primvar=name, resolution=resolution, padding=padding)


def author_transfer(overlay: Overlay, prim_path: str | Sdf.Path, record: schema.TransferRecord) -> None:
    """Apply ``PrtTransferAPI`` with every attribute of ``record`` on ``prim_path``.

    ``record.file`` (and ``record.interreflection_file`` when set) are the
    texture files, absolute or relative to OUT's folder; they are authored
    relative to OUT (``./name.exr``). Instances above ``prim_path`` are
    opened (:func:`make_editable`). ``record.uv_resolution``/``uv_padding``
    of 0 keep what the prim already records. ``record.mode`` and
    ``record.decisions`` are authored as given; an analytic record's empty
    ``file`` is authored as the empty asset path.
    """
    prim = _editable_prim(overlay, prim_path)
    schema.apply_transfer(
        prim,
        file=overlay.asset_path(record.file) if record.file else "",
        bands=record.bands,
        uv_primvar=record.uv_primvar,
        samples=record.samples,
        seed=record.seed,
        input_hash=record.input_hash,
        precision=record.precision,
        settings=record.settings,
        version=record.version or None,
        interreflection_file=(
            overlay.asset_path(record.interreflection_file) if record.interreflection_file else ""
        ),
        interreflection_input_hash=record.interreflection_input_hash,
        uv_resolution=record.uv_resolution or None,
        uv_padding=record.uv_padding or None,
        mode=record.mode,
        decisions=record.decisions,
        back_file=overlay.asset_path(record.back_file) if record.back_file else "",
        emission_file=overlay.asset_path(record.emission_file) if record.emission_file else "",
        frame=record.frame,
    )
