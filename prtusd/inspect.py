"""What a stage holds and the state of its PRT data (``prtusd inspect``).

:func:`inspect_stage` reads a stage and returns a JSON-able document;
:func:`format_table` turns it into the aligned plain-text table the CLI
prints on a terminal. The helpers below it (:func:`read_texture_header`,
:func:`read_uv_primvar`, :func:`transfer_state`) are shared with
:mod:`prtusd.check`, so inspect and check can never disagree.

Conventions
-----------
- **States** of a mesh's transfer texture T0 (:data:`STATES`), in order of
  precedence:

  ``missing``
      the prim names a texture that does not exist or that OpenImageIO
      cannot open;
  ``stale``
      the texture exists but the stage no longer gives the inputs it was
      baked from: the recomputed input hash differs from
      ``prt:bake:inputHash``, the UV primvar is gone or has the wrong length,
      or the mesh is no longer renderable;
  ``fresh``
      the recomputed hash equals the stored one;
  ``unbaked``
      a renderable mesh without ``prt:transfer:file``.

- **The input hash** is recomputed exactly as the bake computes it:
  ``bake.transfer_input_hash(bake.occlusion_index(scene), mesh,
  mesh.primvars[record.uv_primvar], record.settings_dict)``, with ``scene``
  read at the bake's time code (``settings["time"]``) unless ``time`` is
  given, in which case every texture is judged at that time (a mesh that
  moved since the bake is then stale). A hash cannot say *which* input
  changed; the reason says what can be told cheaply (texture gone, UV
  primvar gone or resized, mesh not renderable) and otherwise "input hash
  differs".
- **T1** (``prt:interreflection:file``) has its own state
  (:data:`T1_STATES`, :func:`interreflection_state`), judged at the same
  time code as T0 and counted apart (``interreflectionCounts``): ``missing``
  as for T0; ``stale`` when its own T0 is not fresh, or when
  ``prt:interreflection:inputHash`` differs from the hash recomputed as the
  bake computes it (:mod:`prtusd.plan`):
  ``interreflection.interreflection_input_hash(T0 hash of the mesh, T0 hashes
  of the mesh and of every mesh its rays reach, light_distribution_hash(dome),
  materials_hash(scene), record.settings_dict)``, every T0 hash recomputed
  from the stage (None for an unbaked mesh). So a change of the dome's
  texture or transform, of a material or binding, or of a surface the mesh
  sees makes T1 stale while T0 stays fresh; a change of the dome's intensity,
  exposure or colour does not (T1 is stored per unit light scale). The
  reason names what changed where it can be told: a reached mesh whose T0 is
  not fresh, and — from the bake record beside the texture
  (``bake.json``, :data:`prtusd.plan.RECORD_NAME`) — the light or the
  materials; otherwise it lists what may have. The mesh's ``state`` stays
  T0's.
- **Modes.** A prim in ``"analytic"`` mode (``prt:transfer:mode``, see
  :mod:`prtusd.schema`) has no texture: it is never ``missing``; its state
  is ``fresh`` or ``stale`` by the same input hash as a texture (the hash
  covers its occluders), its ``prt.transfer`` is None and its bytes are 0.
  ``modeCounts`` counts the baked prims per mode.
- **Bytes.** ``textureBytes`` is the in-memory size Σ width·height·
  channels·bytes per channel (2 for half, 4 for float; the paper's
  measure, :func:`prtusd.textures.texture_bytes`); ``fileBytes`` the size
  on disk. Both are given per texture, per mesh (T0 + T1) and in total;
  ``transferBytes`` and ``interreflectionBytes`` split ``textureBytes`` into
  T0 and T1, per mesh and in total. Textures are sized from their EXR header
  only (OpenImageIO ``ImageInput.spec``): no pixels are read.
- **Decisions** (``prt:bake:decisions``): ``prt.decisions`` is the parsed
  object (``{}`` when none was recorded; None with ``prt.decisionsError``
  when it is not a JSON object); :func:`decision_lines` turns it into one
  line per decision, value, figures and reason
  (``bands 4 (error 0.61 % ≤ 1 %, max 5): ...``), which the table prints
  under the meshes.
- **Document keys** are camelCase; paths are prim paths or absolute file
  paths, ``asset`` fields hold asset paths as authored. ``format`` names the
  document's version (:data:`DOC_FORMAT`).
- The module never prints; scene warnings go to ``report`` and into the
  document's ``warnings``.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import schema, textures
from .errors import PrtError
from .progress import Reporter, SILENT, ensure
from .scene import Material, Mesh, Scene

DOC_FORMAT = "prtusd.inspect/1"
"""Identifier of the document layout; bumped when keys change meaning."""

STATES = ("fresh", "stale", "missing", "unbaked")
"""The states of a mesh's transfer texture, counted in ``counts``."""

T1_STATES = ("fresh", "stale", "missing")
"""The states of an inter-reflection texture, counted in ``interreflectionCounts``."""

UV_RANGE_TOL = 1e-6
"""UVs this far outside [0, 1] still count as inside (float32 round-off)."""


# --------------------------------------------------------------------------
# texture headers


@dataclass(frozen=True)
class TextureHeader:
    """What an EXR header says about an SH texture (no pixels read)."""

    path: str                      # absolute file path
    width: int
    height: int
    channel_names: tuple[str, ...]
    precision: str                 # half | float | the OpenImageIO type name if neither
    bands: int | None              # prt:bands, None when absent or not an int
    kind: str | None               # prt:kind
    basis: str | None              # prt:basis
    version: str | None            # prt:version
    file_bytes: int
    texture_bytes: int

    @property
    def channels(self) -> int:
        return len(self.channel_names)


def read_texture_header(path: str | os.PathLike) -> TextureHeader:
    """Read an SH texture's EXR header.

    Cached per (path, modification time, size), so the several check rules
    that look at one texture open it once.

    Raises
    ------
    PrtError
        The file does not exist or OpenImageIO cannot open it.
    """
    path = os.path.abspath(os.fspath(path))
    try:
        st = os.stat(path)
    except OSError:
        raise PrtError(f"texture {path} does not exist") from None
    return _read_header_cached(path, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=256)
def _read_header_cached(path: str, _mtime_ns: int, size: int) -> TextureHeader:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        reason = oiio.geterror().strip() or "unknown format"
        raise PrtError(f"texture {path} cannot be read: {reason}")
    try:
        spec = inp.spec()
        formats = [str(f) for f in spec.channelformats] or [str(spec.format)] * spec.nchannels
        names = tuple(str(n) for n in spec.channelnames)
        kinds = set(formats)
        precision = "half" if kinds == {"half"} else "float" if kinds == {"float"} else "/".join(sorted(kinds))
        bands = spec.getattribute(textures.ATTR_BANDS)
        kind = spec.getattribute(textures.ATTR_KIND)
        basis = spec.getattribute(textures.ATTR_BASIS)
        version = spec.getattribute(textures.ATTR_VERSION)
        if precision in textures.BYTES_PER_CHANNEL:
            tex_bytes = textures.texture_bytes(spec.width, spec.height, len(names), precision)
        else:
            tex_bytes = int(spec.width) * int(spec.height) * int(spec.pixel_bytes(True))
    finally:
        inp.close()
    return TextureHeader(
        path=path, width=int(spec.width), height=int(spec.height), channel_names=names,
        precision=precision, bands=bands if isinstance(bands, int) else None,
        kind=str(kind) if kind is not None else None,
        basis=str(basis) if basis is not None else None,
        version=str(version) if version is not None else None,
        file_bytes=int(size), texture_bytes=int(tex_bytes))


# --------------------------------------------------------------------------
# UV primvars


@dataclass(frozen=True)
class UvPrimvarInfo:
    """An authored UV primvar as USD holds it (before expansion to corners).

    ``count`` is the number of elements the interpolation addresses (the
    indices when the primvar is indexed, else the values); ``expected`` what
    the mesh topology asks for (corners for faceVarying, points for
    vertex/varying, faces for uniform, 1 for constant).
    """

    name: str
    present: bool
    type_name: str = ""
    interpolation: str = ""
    count: int = 0
    expected: int = 0
    indices_ok: bool = True        # every index addresses a value
    finite: bool = True
    minimum: float | None = None
    maximum: float | None = None

    @property
    def length_ok(self) -> bool:
        return self.present and self.count == self.expected and self.indices_ok

    @property
    def in_range(self) -> bool:
        if self.minimum is None or self.maximum is None:
            return True
        return self.minimum >= -UV_RANGE_TOL and self.maximum <= 1.0 + UV_RANGE_TOL

    def to_dict(self) -> dict[str, Any]:
        return {"primvar": self.name, "present": self.present, "type": self.type_name or None,
                "interpolation": self.interpolation or None, "count": self.count,
                "expected": self.expected, "lengthOk": self.length_ok, "finite": self.finite,
                "inRange": self.in_range, "min": self.minimum, "max": self.maximum}


_UV_COMPONENT_TYPES = ("texCoord2f[]", "float2[]", "texCoord2d[]", "double2[]", "texCoord2h[]", "half2[]")


def read_uv_primvar(prim, name: str, time: float | None = None) -> UvPrimvarInfo:
    """The UV primvar ``primvars:<name>`` of a mesh prim, measured against its topology."""
    from pxr import Usd, UsdGeom

    tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasValue():
        return UvPrimvarInfo(name=name, present=False)
    mesh = UsdGeom.Mesh(prim)
    interp = str(pv.GetInterpolation())
    corners = len(mesh.GetFaceVertexIndicesAttr().Get(tc) or []) if mesh else 0
    expected = {
        "faceVarying": corners,
        "vertex": len(mesh.GetPointsAttr().Get(tc) or []) if mesh else 0,
        "varying": len(mesh.GetPointsAttr().Get(tc) or []) if mesh else 0,
        "uniform": len(mesh.GetFaceVertexCountsAttr().Get(tc) or []) if mesh else 0,
        "constant": 1,
    }.get(interp, corners)
    values = pv.Get(tc)
    arr = np.asarray(values if values is not None else [], dtype=np.float64)
    type_name = str(pv.GetTypeName())
    if arr.ndim != 2 or (arr.size and arr.shape[1] != 2):
        arr = arr.reshape(-1, 2) if arr.size % 2 == 0 else arr.reshape(-1, 1)
    count, indices_ok = len(arr), True
    if pv.IsIndexed():
        idx = np.asarray(pv.GetIndices(tc) or [], dtype=np.int64)
        count = len(idx)
        indices_ok = bool(np.all((idx >= 0) & (idx < len(arr)))) if len(idx) else True
    finite = bool(np.all(np.isfinite(arr)))
    good = arr[np.isfinite(arr)]
    lo = float(good.min()) if good.size else None
    hi = float(good.max()) if good.size else None
    return UvPrimvarInfo(name=name, present=True, type_name=type_name, interpolation=interp,
                         count=count, expected=expected, indices_ok=indices_ok, finite=finite,
                         minimum=lo, maximum=hi)


# --------------------------------------------------------------------------
# freshness


class SceneCache:
    """:func:`prtusd.scene.read_scene` of one stage, once per time code.

    The first read reports its warnings to ``report``; later reads (other
    time codes) are silent, so a warning is not repeated per time.
    """

    def __init__(self, stage, report: Reporter | None = None) -> None:
        self.stage = stage
        self._report = ensure(report)
        self._scenes: dict[float | None, Scene] = {}
        self._hashes: dict[float | None, object] = {}
        self._by_path: dict[float | None, dict[str, Mesh]] = {}
        self._t1_inputs: dict[float | None, tuple[str, str]] = {}
        self._t0_now: dict[tuple[str, float | None], str | None] = {}

    def scene(self, time: float | None) -> Scene:
        from .scene import read_scene

        key = None if time is None else float(time)
        if key not in self._scenes:
            report = self._report if not self._scenes else SILENT
            scene = read_scene(self.stage, time=key, report=report)
            self._scenes[key] = scene
            self._by_path[key] = {m.path: m for m in scene.meshes}
        return self._scenes[key]

    def mesh(self, path: str, time: float | None) -> Mesh | None:
        self.scene(time)
        return self._by_path[None if time is None else float(time)].get(path)

    def geometry_hash(self, time: float | None):
        """The scene's :class:`prtusd.bake.OcclusionIndex` at ``time`` (what T0 hashes read)."""
        from . import bake

        key = None if time is None else float(time)
        if key not in self._hashes:
            self._hashes[key] = bake.occlusion_index(self.scene(key))
        return self._hashes[key]


    def interreflection_inputs(self, time: float | None) -> tuple[str, str]:
        """(light distribution hash, materials hash) at ``time``: what T1 hashes read besides T0."""
        from . import interreflection as ir

        key = None if time is None else float(time)
        if key not in self._t1_inputs:
            scene = self.scene(key)
            self._t1_inputs[key] = (ir.light_distribution_hash(scene.dome), ir.materials_hash(scene))
        return self._t1_inputs[key]


def bake_time(record: schema.TransferRecord) -> float | None:
    """The time code a texture was baked at (``settings["time"]``; None = default)."""
    try:
        value = record.settings_dict.get("time")
    except (ValueError, AttributeError):
        return None
    return None if value is None else float(value)


def expected_input_hash(scenes: SceneCache, mesh: Mesh, record: schema.TransferRecord,
                        time: float | None) -> str:
    """The input hash a bake of ``mesh`` with ``record``'s settings would store now."""
    from . import bake

    return bake.transfer_input_hash(scenes.geometry_hash(time), mesh,
                                    mesh.primvars[record.uv_primvar], record.settings_dict)


def transfer_state(scenes: SceneCache, path: str, record: schema.TransferRecord,
                   time: float | None = None) -> tuple[str, str | None]:
    """(state, reason) of a prim's T0 texture; see the module docstring.

    Parameters
    ----------
    scenes : SceneCache
        The stage's scenes.
    path : str
        The prim path.
    record : TransferRecord
        ``schema.read_transfer`` of the prim.
    time : float or None
        Judge at this time code; None judges at the bake's own time code.

    Returns
    -------
    state : {"fresh", "stale", "missing"}
        Never ``"missing"`` for an analytic prim (it has no texture).
    reason : str or None
        One sentence for ``stale`` and ``missing``; None when fresh.
    """
    if not record.analytic:
        if not record.file or not os.path.isfile(record.file):
            return "missing", f"texture {record.file_asset or record.file or '(none)'} not found"
        try:
            read_texture_header(record.file)
        except PrtError as exc:
            return "missing", str(exc)
    at = bake_time(record) if time is None else float(time)
    when = "the default time" if at is None else f"time {at:g}"
    mesh = scenes.mesh(path, at)
    if mesh is None:
        return "stale", f"the mesh is not renderable at {when} (invisible, guide, or no faces left)"
    uv = mesh.primvars.get(record.uv_primvar)
    if uv is None:
        return "stale", f"UV primvar {record.uv_primvar!r} is missing or not one value per corner"
    if uv.shape != (len(mesh.face_vertex_indices), 2):
        return "stale", f"UV primvar {record.uv_primvar!r} has {len(uv)} values for {len(mesh.face_vertex_indices)} corners"
    try:
        record.settings_dict
    except ValueError:
        return "stale", "prt:bake:settings is not valid JSON; the hash cannot be recomputed"
    if expected_input_hash(scenes, mesh, record, at) != record.input_hash:
        return "stale", (f"input hash differs at {when}: geometry, transforms, an occluder, "
                         "the UVs or the settings changed since the bake")
    return "fresh", None


def _current_t0_hash(scenes: SceneCache, path: str, time: float | None) -> str | None:
    """The T0 hash a bake would give ``path`` now: None when unbaked, "unavailable" when not computable."""
    key = (path, None if time is None else float(time))
    if key not in scenes._t0_now:
        scenes._t0_now[key] = _compute_t0_hash(scenes, path, time)
    return scenes._t0_now[key]


def _compute_t0_hash(scenes: SceneCache, path: str, time: float | None) -> str | None:
    prim = scenes.stage.GetPrimAtPath(path)
    try:
        record = schema.read_transfer(prim) if prim else None
    except PrtError:
        return "unavailable"
    if record is None:
        return None
    mesh = scenes.mesh(path, time)
    uv = mesh.primvars.get(record.uv_primvar) if mesh is not None else None
    if uv is None or uv.shape != (len(mesh.face_vertex_indices), 2):
        return "unavailable"
    try:
        return expected_input_hash(scenes, mesh, record, time)
    except ValueError:  # prt:bake:settings is not JSON
        return "unavailable"


def _dependency_state(scenes: SceneCache, path: str, time: float | None) -> str:
    """T0 state of a mesh another mesh's T1 sees: a :data:`STATES` value."""
    prim = scenes.stage.GetPrimAtPath(path)
    try:
        record = schema.read_transfer(prim) if prim else None
    except PrtError:
        return "stale"
    return "unbaked" if record is None else transfer_state(scenes, path, record, time)[0]


@functools.lru_cache(maxsize=32)
def _bake_record_hashes(folder: str, _mtime_ns: int) -> tuple[str | None, str | None] | None:
    """(light, materials) hashes of the bake record in ``folder``, None when it has no readable one."""
    import json

    from . import plan

    try:
        doc = json.loads((Path(folder) / plan.RECORD_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != plan.RECORD_FORMAT:
        return None
    return doc.get("light"), doc.get("materials")


def _recorded_t1_inputs(t1_file: str) -> tuple[str | None, str | None] | None:
    try:
        from . import plan
    except ImportError:
        return None
    folder = os.path.dirname(t1_file)
    try:
        mtime = os.stat(os.path.join(folder, plan.RECORD_NAME)).st_mtime_ns
    except OSError:
        return None
    return _bake_record_hashes(folder, mtime)


def interreflection_state(scenes: SceneCache, path: str, record: schema.TransferRecord,
                          time: float | None = None) -> tuple[str, str | None]:
    """(state, reason) of a prim's T1 texture; see the module docstring.

    Parameters
    ----------
    scenes : SceneCache
    path : str
        The prim path.
    record : TransferRecord
        ``schema.read_transfer`` of the prim, with ``interreflection_file``.
    time : float or None
        Judge at this time code; None judges at the bake's own time code.

    Returns
    -------
    state : {"fresh", "stale", "missing"}
    reason : str or None
        One sentence for ``stale`` and ``missing``; None when fresh.
    """
    from . import interreflection as ir

    file = record.interreflection_file
    if not file or not os.path.isfile(file):
        return "missing", f"texture {record.interreflection_asset or file or '(none)'} not found"
    try:
        read_texture_header(file)
    except PrtError as exc:
        return "missing", str(exc)
    if not record.interreflection_input_hash:
        return "stale", f"{schema.INTERREFLECTION_INPUT_HASH} is empty: staleness cannot be checked"
    t0_state, t0_reason = transfer_state(scenes, path, record, time)
    if t0_state != "fresh":
        return "stale", f"its transfer texture is {t0_state} ({t0_reason})"
    at = bake_time(record) if time is None else float(time)
    mesh = scenes.mesh(path, at)
    deps = [path, *scenes.geometry_hash(at).reach(mesh)]
    hashes = {p: _current_t0_hash(scenes, p, at) for p in deps}
    light, materials = scenes.interreflection_inputs(at)
    expected = ir.interreflection_input_hash(hashes[path], [hashes[p] for p in deps], light, materials,
                                             record.settings_dict)
    if expected == record.interreflection_input_hash:
        return "fresh", None
    reasons = []
    for p in deps[1:]:
        seen = _dependency_state(scenes, p, time)
        if seen != "fresh":
            reasons.append(f"the transfer texture of {p}, which it sees, is {seen}")
    recorded = _recorded_t1_inputs(file)
    if recorded is not None:
        if recorded[0] is not None and recorded[0] != light:
            reasons.append("the dome's texture or transform changed since the bake")
        if recorded[1] is not None and recorded[1] != materials:
            reasons.append("a material or material binding changed since the bake")
    if not reasons:
        reasons.append("input hash differs: the dome's texture or transform, a material, or a surface it sees "
                       "changed since the bake")
    when = "the default time" if at is None else f"time {at:g}"
    return "stale", f"at {when}: " + "; ".join(reasons)


# --------------------------------------------------------------------------
# the document


def _texture_doc(asset: str, file: str, header: TextureHeader | None, error: str | None) -> dict[str, Any]:
    doc: dict[str, Any] = {"asset": asset, "file": file, "exists": bool(file) and os.path.isfile(file)}
    if header is not None:
        doc.update(width=header.width, height=header.height, channels=header.channels,
                   precision=header.precision, headerBands=header.bands, kind=header.kind,
                   basis=header.basis, textureBytes=header.texture_bytes, fileBytes=header.file_bytes)
    else:
        doc.update(width=None, height=None, channels=None, precision=None, headerBands=None,
                   kind=None, basis=None, textureBytes=0,
                   fileBytes=os.path.getsize(file) if doc["exists"] else 0)
    if error:
        doc["error"] = error
    return doc


def _header_or_error(file: str) -> tuple[TextureHeader | None, str | None]:
    if not file:
        return None, "no texture authored"
    try:
        return read_texture_header(file), None
    except PrtError as exc:
        return None, str(exc)


def material_summary(material: Material) -> dict[str, Any]:
    """The parts of a material the renderer shades with, JSON-able."""
    tex = material.diffuse_texture
    return {"path": material.path, "source": material.source,
            "diffuseColor": [round(float(c), 6) for c in material.diffuse_color],
            "diffuseTexture": tex.file if tex is not None else None,
            "roughness": float(material.roughness), "metallic": float(material.metallic)}


def _prt_doc(scenes: SceneCache, prim, record: schema.TransferRecord, time: float | None) -> dict[str, Any]:
    state, reason = transfer_state(scenes, str(prim.GetPath()), record, time)
    t0 = None
    if not record.analytic:
        header, error = _header_or_error(record.file)
        t0 = _texture_doc(record.file_asset, record.file, header, error if state == "missing" else None)
    try:
        settings = record.settings_dict
    except ValueError:
        settings = None
    decisions_error = None
    try:
        decisions = record.decisions_dict
    except ValueError as exc:
        decisions, decisions_error = None, f"{schema.BAKE_DECISIONS} is not a JSON object: {exc}"
    doc: dict[str, Any] = {
        "state": state, "reason": reason, "mode": record.mode, "bands": record.bands,
        "coefficients": record.coefficients,
        "precision": record.precision, "uvPrimvar": record.uv_primvar, "samples": record.samples,
        "seed": record.seed, "inputHash": record.input_hash, "bakeTime": bake_time(record),
        "settings": settings, "version": record.version, "decisions": decisions,
        "transfer": t0, "interreflection": None}
    if decisions_error:
        doc["decisionsError"] = decisions_error
    if record.interreflection_asset:
        h1, e1 = _header_or_error(record.interreflection_file)
        t1_state, t1_reason = interreflection_state(scenes, str(prim.GetPath()), record, time)
        t1 = _texture_doc(record.interreflection_asset, record.interreflection_file, h1,
                          e1 if t1_state == "missing" else None)
        t1.update(state=t1_state, reason=t1_reason, inputHash=record.interreflection_input_hash)
        doc["interreflection"] = t1
    return doc


def _uv_doc(prim, record: schema.TransferRecord | None, time: float | None) -> dict[str, Any]:
    uv = schema.read_uv(prim)
    name = record.uv_primvar if record is not None else (uv.primvar if uv is not None else None)
    if name is None:
        return {"primvar": None, "present": False, "lengthOk": None, "resolution": 0, "padding": 0}
    at = time if time is not None or record is None else bake_time(record)
    doc = read_uv_primvar(prim, name, at).to_dict()
    doc["resolution"] = uv.resolution if uv is not None else 0
    doc["padding"] = uv.padding if uv is not None else 0
    return doc


def _mesh_doc(scenes: SceneCache, prim, mesh: Mesh | None, scene: Scene, time: float | None) -> dict[str, Any]:
    record, broken = None, None
    try:
        record = schema.read_transfer(prim) if prim else None
    except PrtError as exc:  # prt:transfer:file without bands, UV primvar, samples or seed
        broken = str(exc)
    used = sorted(set(int(i) for i in mesh.face_material)) if mesh is not None else []
    doc: dict[str, Any] = {
        "path": str(prim.GetPath()) if prim else mesh.path,
        "renderable": mesh is not None,
        "triangles": mesh.triangle_count if mesh is not None else 0,
        "faces": len(mesh.face_vertex_counts) if mesh is not None else 0,
        "corners": len(mesh.face_vertex_indices) if mesh is not None else 0,
        "materials": [material_summary(scene.materials[i]) for i in used],
        "uv": _uv_doc(prim, record, time),
        "prt": None, "state": "unbaked", "reason": None, "transferBytes": 0, "interreflectionBytes": 0,
        "textureBytes": 0, "fileBytes": 0}
    if broken is not None:
        doc.update(state="stale", reason=broken)
    if record is not None:
        prt = _prt_doc(scenes, prim, record, time)
        doc.update(prt=prt, state=prt["state"], reason=prt["reason"])
        for key, tex in (("transferBytes", prt["transfer"]), ("interreflectionBytes", prt["interreflection"])):
            if tex is not None:
                doc[key] = tex["textureBytes"]
                doc["textureBytes"] += tex["textureBytes"]
                doc["fileBytes"] += tex["fileBytes"]
    return doc


def _dome_doc(scene: Scene) -> dict[str, Any]:
    d = scene.dome
    return {"path": d.path, "texture": d.texture_file, "scale": [float(s) for s in d.scale],
            "default": bool(d.is_default), "poleAxis": d.pole_axis,
            "resolution": [int(d.image.shape[1]), int(d.image.shape[0])] if d.image is not None else None}


def _other_lights(stage, dome_path: str | None) -> list[dict[str, Any]]:
    from pxr import Usd, UsdLux

    out = []
    for prim in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        if prim.HasAPI(UsdLux.LightAPI) and str(prim.GetPath()) != dome_path:
            out.append({"path": str(prim.GetPath()), "type": str(prim.GetTypeName()),
                        "supported": False})
    return out


def _baked_prims(stage) -> list:
    from pxr import Usd

    return [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
            if schema.has_transfer(p)]


def inspect_stage(stage_path: str | os.PathLike, time: float | None = None,
                  report: Reporter | None = None) -> dict[str, Any]:
    """Describe a stage and the state of its PRT data.

    Parameters
    ----------
    stage_path : path
        A USD stage (typically a bake's overlay layer).
    time : float or None
        Time code to read the scene at and to judge textures at; None reads
        the default time and judges every texture at its own bake time.
    report : Reporter or None
        Receives the scene reader's warnings.

    Returns
    -------
    dict
        JSON-able: ``format``, ``stage``, ``time``, ``upAxis``,
        ``metersPerUnit``, ``meshes`` (one entry per renderable mesh and per
        prim with a transfer record, sorted by path: ``path``,
        ``renderable``, ``triangles``, ``faces``, ``corners``, ``materials``,
        ``uv``, ``prt`` (with ``mode`` and ``decisions``), ``state``,
        ``reason``, ``transferBytes``, ``interreflectionBytes``,
        ``textureBytes``, ``fileBytes``), ``dome``, ``otherLights``,
        ``cameras``, ``transferBytes``, ``interreflectionBytes``,
        ``textureBytes``, ``fileBytes``, ``counts`` (per state of
        :data:`STATES`), ``modeCounts`` (baked prims per mode of
        :data:`prtusd.schema.MODES`), ``interreflectionCounts`` (T1
        textures per state of :data:`T1_STATES`) and ``warnings``.

    Raises
    ------
    PrtError
        The stage is missing or unparsable, or the scene cannot be read
        (see :func:`prtusd.scene.read_scene`).
    """
    from .scene import open_stage

    stage = open_stage(stage_path)
    scenes = SceneCache(stage, report)
    scene = scenes.scene(time)
    by_path = {m.path: m for m in scene.meshes}
    paths = sorted(set(by_path) | {str(p.GetPath()) for p in _baked_prims(stage)})
    meshes = [_mesh_doc(scenes, stage.GetPrimAtPath(p), by_path.get(p), scene, time) for p in paths]
    counts = {s: sum(1 for m in meshes if m["state"] == s) for s in STATES}
    t1s = [m["prt"]["interreflection"] for m in meshes if m["prt"] and m["prt"]["interreflection"]]
    t1_counts = {s: sum(1 for t in t1s if t["state"] == s) for s in T1_STATES}
    primary = scene.primary_camera
    return {
        "format": DOC_FORMAT,
        "stage": str(Path(stage_path).absolute()),
        "time": time,
        "upAxis": scene.up_axis,
        "metersPerUnit": scene.meters_per_unit,
        "meshes": meshes,
        "dome": _dome_doc(scene),
        "otherLights": _other_lights(stage, scene.dome.path),
        "cameras": [{"path": c.path, "projection": c.projection, "focalLength": c.focal_length,
                     "primary": c.path == primary} for c in scene.cameras],
        "transferBytes": sum(m["transferBytes"] for m in meshes),
        "interreflectionBytes": sum(m["interreflectionBytes"] for m in meshes),
        "textureBytes": sum(m["textureBytes"] for m in meshes),
        "fileBytes": sum(m["fileBytes"] for m in meshes),
        "counts": counts,
        "modeCounts": {mode: sum(1 for m in meshes if m["prt"] and m["prt"]["mode"] == mode)
                       for mode in schema.MODES},
        "interreflectionCounts": t1_counts,
        "warnings": list(scene.warnings),
    }


# --------------------------------------------------------------------------
# the table


def human_bytes(n: int) -> str:
    """``1536`` → ``"1.5 KiB"`` (binary units, one decimal)."""
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{int(value)} B" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{n} B"  # pragma: no cover


def _table(headers: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(str(r[i])) for r in [headers] + rows) for i in range(len(headers))]

    def line(cells):
        parts = [str(c).rjust(w) if i in right else str(c).ljust(w)
                 for i, (c, w) in enumerate(zip(cells, widths))]
        return "  ".join(parts).rstrip()

    return [line(headers)] + [line(r) for r in rows]


def _figure(x, scale: float = 1.0) -> str:
    """A number with 3 significant digits (``0.0061`` → ``0.0061``); anything else as ``str``."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    return f"{float(x) * scale:.3g}"


def _decision_figures(name: str, entry: dict[str, Any]) -> list[str]:
    """The figures of one decision entry, as short phrases (the known keys of each decision)."""
    parts = []
    if name == "bands":
        if "error" in entry and "target" in entry:
            try:
                rel = "≤" if float(entry["error"]) <= float(entry["target"]) else ">"
            except (TypeError, ValueError):
                rel = "vs"
            parts.append(f"error {_figure(entry['error'], 100)} % {rel} {_figure(entry['target'], 100)} %")
        elif "error" in entry:
            parts.append(f"error {_figure(entry['error'], 100)} %")
        if "max" in entry:
            parts.append(f"max {_figure(entry['max'])}")
    elif name == "resolution":
        if "area" in entry:
            parts.append(f"area {_figure(entry['area'])}")
        if "density" in entry:
            parts.append(f"density {_figure(entry['density'])}")
    elif name == "samples":
        parts.append("mean rays per texel")
        if "cap" in entry:
            parts.append(f"cap {_figure(entry['cap'])}")
        if "tolerance" in entry:
            parts.append(f"tolerance {_figure(entry['tolerance'])}")
        if "saved" in entry:
            parts.append(f"{_figure(entry['saved'], 100)} % of the cap saved")
    else:
        known = {"value", "reason", "light"}
        parts += [f"{k} {_figure(v)}" for k, v in sorted(entry.items())
                  if k not in known and not isinstance(v, (dict, list))]
    return parts


def decision_lines(decisions: dict[str, Any] | None) -> list[str]:
    """One line per recorded decision: name, value, figures, reason.

    ``bands 4 (error 0.61 % ≤ 1 %, max 5): <reason>``; decisions come in
    :data:`prtusd.schema.DECISION_ORDER`, then any others by name. Entries
    may lack any key (older layers, forced settings); booleans print as
    ``on``/``off``; the ``light`` entry of ``bands`` (an object) is left to
    the JSON document.

    Parameters
    ----------
    decisions : dict or None
        ``TransferRecord.decisions_dict``; None or ``{}`` give no lines.
    """
    if not decisions:
        return []
    names = [n for n in schema.DECISION_ORDER if n in decisions]
    names += sorted(n for n in decisions if n not in schema.DECISION_ORDER)
    lines = []
    for name in names:
        entry = decisions[name]
        if not isinstance(entry, dict):
            lines.append(f"{name} {_figure(entry)}")
            continue
        value = entry.get("value")
        shown = "" if value is None else (" on" if value is True else " off" if value is False
                                          else f" {_figure(value)}")
        parts = _decision_figures(name, entry)
        line = f"{name}{shown}" + (f" ({', '.join(parts)})" if parts else "")
        reason = entry.get("reason")
        lines.append(line + (f": {reason}" if reason else ""))
    return lines


def _color(c) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in c) + ")"


def format_table(doc: dict[str, Any]) -> str:
    """The document of :func:`inspect_stage` as aligned plain text."""
    time = "default time" if doc["time"] is None else f"time {doc['time']:g}"
    out = [f"stage {doc['stage']}  (upAxis {doc['upAxis']}, {doc['metersPerUnit']:g} m/unit, {time})", ""]
    rows, notes = [], []
    for m in doc["meshes"]:
        uv = m["uv"]
        uv_cell = "-" if not uv["primvar"] else (
            f"{uv['primvar']} " + ("ok" if uv["present"] and uv["lengthOk"] else
                                   "missing" if not uv["present"] else "bad length"))
        prt = m["prt"]
        t0 = prt["transfer"] if prt else None
        has_header = t0 is not None and t0["width"] is not None
        rows.append([
            m["path"], str(m["triangles"]), uv_cell,
            prt["mode"] if prt else "-",
            f"{t0['width']}x{t0['height']}" if has_header else "-",
            str(prt["bands"]) if prt else "-",
            str(t0["channels"]) if has_header else "-",
            t0["precision"] if has_header else (prt["precision"] if prt else "-"),
            human_bytes(m["transferBytes"]) if prt else "-",
            human_bytes(m["interreflectionBytes"]) if prt else "-",
            human_bytes(m["textureBytes"]) if prt else "-",
            human_bytes(m["fileBytes"]) if prt else "-",
            m["state"] + ("" if not prt or not prt["interreflection"] else
                          f" (+T1 {prt['interreflection']['state']})"),
        ])
        if m["reason"]:
            notes.append(f"  {m['path']}: {m['state']}: {m['reason']}")
        t1 = prt["interreflection"] if prt else None
        if t1 is not None and t1["reason"]:
            notes.append(f"  {m['path']}: T1 {t1['state']}: {t1['reason']}")
        if prt and prt.get("decisionsError"):
            notes.append(f"  {m['path']}: {prt['decisionsError']}")
    out += _table(["MESH", "TRIS", "UV", "MODE", "TEXTURE", "BANDS", "CH", "PREC", "T0BYTES", "T1BYTES",
                   "TEXBYTES", "FILEBYTES", "STATE"], rows, right={1, 5, 6, 8, 9, 10, 11})
    out += notes
    decided = [(m["path"], decision_lines(m["prt"]["decisions"])) for m in doc["meshes"] if m["prt"]]
    decided = [(path, lines) for path, lines in decided if lines]
    if decided:
        out += ["", "decisions"]
        for path, lines in decided:
            out.append(f"  {path}")
            out += [f"    {line}" for line in lines]

    materials: dict[Any, tuple[dict, list[str]]] = {}
    for m in doc["meshes"]:
        for mat in m["materials"]:
            key = mat["path"] or (mat["source"], tuple(mat["diffuseColor"]))
            materials.setdefault(key, (mat, []))[1].append(m["path"])
    if materials:
        out.append("")
        mrows = [[mat["path"] or f"({mat['source']})", mat["source"],
                  os.path.basename(mat["diffuseTexture"]) if mat["diffuseTexture"] else _color(mat["diffuseColor"]),
                  f"{mat['roughness']:.2f}", f"{mat['metallic']:.2f}", ", ".join(users)]
                 for mat, users in materials.values()]
        out += _table(["MATERIAL", "SOURCE", "DIFFUSE", "ROUGH", "METAL", "USED BY"], mrows, right={3, 4})

    out.append("")
    dome = doc["dome"]
    if dome["default"]:
        out.append("light   default environment (constant white dome, radiance 1)")
    else:
        tex = dome["texture"] or "constant"
        out.append(f"light   {dome['path']}  texture {tex}  scale {_color(dome['scale'])}")
    for light in doc["otherLights"]:
        out.append(f"light   {light['path']}  {light['type']} (not supported, ignored)")
    for cam in doc["cameras"]:
        out.append(f"camera  {cam['path']}  {cam['projection']} {cam['focalLength']:g} mm"
                   + ("  (primary)" if cam["primary"] else ""))
    if not doc["cameras"]:
        out.append("camera  none")

    c = doc["counts"]
    out += ["", f"{len(doc['meshes'])} meshes: {c['fresh']} fresh, {c['stale']} stale, {c['missing']} missing, "
                f"{c['unbaked']} unbaked; textureBytes {human_bytes(doc['textureBytes'])} "
                f"({doc['textureBytes']}: T0 {doc['transferBytes']}, T1 {doc['interreflectionBytes']}), "
                f"fileBytes {human_bytes(doc['fileBytes'])} ({doc['fileBytes']})"]
    analytic = (doc.get("modeCounts") or {}).get(schema.MODE_ANALYTIC, 0)
    if analytic:
        out[-1] += f"; {analytic} analytic (no texture)"
    t1c = doc.get("interreflectionCounts") or {}
    if any(t1c.values()):
        out[-1] += (f"; inter-reflection (T1): {t1c['fresh']} fresh, {t1c['stale']} stale, "
                    f"{t1c['missing']} missing")
    return "\n".join(out)


__all__ = [
    "DOC_FORMAT", "STATES", "T1_STATES", "UV_RANGE_TOL", "SceneCache", "TextureHeader", "UvPrimvarInfo",
    "bake_time", "decision_lines", "expected_input_hash", "format_table", "human_bytes", "inspect_stage",
    "interreflection_state", "material_summary", "read_texture_header", "read_uv_primvar", "transfer_state",
]
