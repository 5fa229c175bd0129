"""Provenance: every digest prtusd writes or compares, and the one freshness rule.

A baked texture is only as good as the inputs it was baked from. This module
says what those inputs are (the hashes), and whether a texture still matches
the stage (:func:`transfer_freshness`, :func:`interreflection_freshness`).
The bake's plan, ``prtusd inspect``, ``prtusd check`` and the renderer all
call these two functions, so they cannot disagree.

Digests
-------
One hash, SHA-256. :func:`digest` (:mod:`prtusd.store.digests`) hashes parts in order, each followed by a
NUL byte: an array by its dtype, shape and bytes, a mapping by its items in
key order, anything else by its ``repr`` (so pass large arrays as parts of
their own, never inside a tuple: numpy's repr elides). Input hashes, the bake record, the
plan's identity, the scene fingerprint, shard pieces and the renderer's
change fingerprints use it or :func:`file_digest` / :func:`bytes_digest`.
(The ray RNG's key, :func:`content_key`, is SHA-256 too:
:func:`prtusd.shmath.sampling.string_key`.)

What the hashes cover (content only, in the prim's own frame: :mod:`prtusd.store.framereach`)
    T0 (:func:`transfer_input_hash`): the mesh's geometry in its frame
    (:func:`mesh_geometry_hash`: no path, no placement; S kept), its UVs, the
    settings, its ε and the geometry of every mesh its rays can reach, in
    its frame (:meth:`OcclusionIndex.relative_reach`). T1
    (:func:`interreflection_input_hash`): its own T0 hash, the T0 hashes of
    what it sees, the light set's shape and its orientation relative to the
    prim (not the scale of a single light: :mod:`prtusd.store.lighthash`), the materials of itself and its reach set, the
    settings. :func:`scene_fingerprint`: paths and geometry hashes in scene
    order, what a farm worker checks it read.

Freshness
---------
States of T0 (:data:`STATES`), in order of precedence:

``missing``
    the record names a texture that does not exist or cannot be read
    (never for an analytic prim, which has none);
``stale``
    the stage no longer gives the inputs the texture was baked from (the
    mesh is not renderable at the time judged, its UV primvar is gone or has
    the wrong length, the recorded settings are not JSON, or the recomputed
    input hash differs), or the file is not the size the bake record holds;
``fresh``
    the recomputed hash equals the recorded one;
``unbaked``
    (inspect's word for a renderable mesh without a record.)

T1 (:data:`T1_STATES`) is ``missing`` as T0, ``stale`` when its recorded
hash is empty, when its own T0 is not fresh, or when the recomputed hash
differs, else ``fresh``. The reasons name what changed where the bake record
(``bake.json``) beside the texture tells (settings, own geometry, UVs, ε, an
occluder that changed, appeared or went; the light, the materials, a surface
it sees), else what may have.

The time judged: a record's own bake time (its settings' ``time``) unless
a time is given (the renderer judges at the frame's: a mesh that moved
since the bake is stale there). :class:`StageInputs` reads a stage once per
time code and answers for any prim.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import SILENT, Reporter, ensure
from prtusd.geometry import reach
from prtusd.geometry.raytrace import ray_epsilon
from prtusd.geometry.uv_atlas import default_padding
from prtusd.shmath.sampling import string_key
from prtusd.store import sequence
from prtusd.store.assetinputs import judged_inputs, watch_kept_reach
from prtusd.store.framereach import (MOVED, NORMAL_QUANTUM, QUANTUM_PHASE, SCALE_CHANGED, T0_DIFFERS,
                                     FrameReach, mesh_frame, prim_points, quantized, transfer_reasons)
from prtusd.store.cuthash import cut_geometry_hash
from prtusd.store.maphash import material_parts, normal_map_hash
from prtusd.store.digests import digest
from prtusd.store.lighthash import light_distribution_hash, light_frame_hash, light_image_hash
from prtusd.store.record import BakeRecord, read_record_in
from prtusd.store.textures import read_texture_header
from prtusd.usd import assets, schema
from prtusd.usd.instancer import meshes_by_path, occluding_scene
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene, read_scene

#: Estimator identifiers, part of the hashes: a new estimator makes every texture stale.
TRANSFER_ESTIMATOR = "cv-cosine-hammersley-v1"
INTERREFLECTION_ESTIMATOR = "t1-cosine-hammersley-tpfl-clamp0-v1"

STATES = ("fresh", "stale", "missing", "unbaked")   #: of a transfer texture (module docs)
T1_STATES = ("fresh", "stale", "missing")            #: of an inter-reflection texture


# ----------------------------------------------------------------- digests

def file_digest(path: str | os.PathLike | None) -> str:
    """Hex SHA-256 of an asset's bytes read through Ar (:mod:`prtusd.usd.assets`: the same inside a
    ``.usdz`` as outside), cached by path, size and mtime; ``"missing"`` when there is none."""
    key = assets.signature(os.fspath(path)) if path else None
    if key is None:
        return "missing"
    return assets.sha256(key[0]) if key[2] is None else _file_digest(*key)   # no timestamp: never cached


@functools.lru_cache(maxsize=256)
def _file_digest(path: str, _size: int, _mtime) -> str:
    return assets.sha256(path)


def bytes_digest(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def files_digest(paths) -> str:
    """Hex SHA-256 of files in order: each name, a NUL, its bytes (``<missing>`` for a missing file)."""
    h = hashlib.sha256()
    for path in map(Path, paths):
        h.update(path.name.encode() + b"\0")
        h.update(path.read_bytes() if path.is_file() else b"<missing>")
    return h.hexdigest()


def canonical_settings(settings: Mapping | str) -> str:
    """The hashed form of bake settings: JSON with sorted keys (what every hash reads)."""
    if isinstance(settings, str):
        settings = json.loads(settings) if settings else {}
    return json.dumps(dict(settings), sort_keys=True)


# ----------------------------------------------------------------- what T0 reads

def mesh_geometry_hash(mesh: Mesh) -> str:
    """Hash of a mesh's geometry and normals *in its own frame* (no path, no placement), ``"<shape>.<scale>"``: the points ``Rᵀ(p − t)`` (keeping S: scale, mirror), topology and normals
    ``Rᵀn``; then S alone (a reason can say so). Quantized (:func:`quantized`): rigid motion keeps it."""
    r, s, _t = mesh_frame(mesh)
    normals = mesh.normals if mesh.normals64 is None else mesh.normals64
    shape = digest("geometry-v3", quantized(prim_points(mesh)), mesh.face_vertex_indices.astype(np.int64),
                   mesh.triangles.astype(np.int64),
                   quantized(np.asarray(normals, np.float64) @ r, NORMAL_QUANTUM, phase=QUANTUM_PHASE))
    return f"{shape[:48]}.{digest('S', quantized(s, NORMAL_QUANTUM))[:16]}"


def content_key(mesh: Mesh) -> int:
    """The ray RNG's prim key: ``string_key`` of its topology's digest (content, not path or size or place)."""
    topology = (a.astype(np.int64) for a in (mesh.face_vertex_counts, mesh.face_vertex_indices, mesh.triangles))
    return string_key("prim:" + digest(*topology))


def uv_hash(uv: np.ndarray) -> str:
    """Hash of a mesh's transfer UVs (float32, as the G-buffer reads them)."""
    return digest("uv", np.asarray(uv, np.float32))


def uv_inputs_hash(mesh: Mesh, resolution: int) -> str:
    """Hash of what xatlas reads (the prim-frame points ``Rᵀ(p − t)``, quantized, and the topology): equal UVs."""
    return digest("xatlas-v2", quantized(prim_points(mesh)), mesh.face_vertex_counts.astype(np.int64),
                  mesh.face_vertex_indices.astype(np.int64), mesh.triangles.astype(np.int64),
                  mesh.tri_face.astype(np.int64), int(resolution), default_padding(resolution))


def scene_fingerprint(paths: Sequence[str], geometry: Mapping[str, str]) -> str:
    """Paths and geometry hashes of every mesh in scene order (module docs)."""
    return digest("scene", *[(p, geometry[p]) for p in paths])


class OcclusionIndex(FrameReach):
    """The scene-level inputs of T0 hashes, built once per scene (reach and ε per prim, in its frame:
    :class:`FrameReach`): ``paths`` (scene order), ``geometry`` (path → :func:`mesh_geometry_hash`),
    ``bounds`` ((M, 2, 3) world boxes, for the bake record), ``epsilon`` (the scene's ray offset, recorded)
    and ``fingerprint`` (:func:`scene_fingerprint`); :meth:`relative_reach` the reached meshes in a prim's frame.
    """

    def __init__(self, scene: Scene, previous: OcclusionIndex | None = None, changed: set[str] | None = None) -> None:
        super().__init__(scene, previous, changed)       # previous, changed: a sequence's last frame
        self.own_geometry = {m.path: previous.own_geometry[m.path] if m.path in self.carried
                             else mesh_geometry_hash(m) for m in scene.meshes}
        self.geometry = {m.path: cut_geometry_hash(self.own_geometry[m.path], m, scene.materials,
                                                           file_digest) for m in scene.meshes}
        self.bounds = (np.stack([previous.bounds[g] if m.path in self.carried else reach.mesh_bounds(m)
                                 for g, m in enumerate(scene.meshes)]) if scene.meshes else np.zeros((0, 2, 3)))
        self.epsilon = float(ray_epsilon(scene))
        self.normal_maps = {m.path: normal_map_hash(m, scene.materials, file_digest) for m in scene.meshes}
        self.fingerprint = scene_fingerprint(self.paths, self.geometry)

    def geometry_of(self, mesh: Mesh) -> str:
        """:func:`mesh_geometry_hash` of ``mesh``: the index's own when it was built on this mesh."""
        return self.geometry[mesh.path] if self._meshes.get(mesh.path) is mesh else mesh_geometry_hash(mesh)

    def relative_reach(self, mesh: Mesh) -> list[str]:
        """The relative reach hash's parts, sorted: per mesh in reach its geometry hash and its frame
        relative to ``mesh``'s (:meth:`FrameReach.relative_frames`)."""
        paths, rel_r, rel_t = self.relative_frames(mesh)
        return sorted(f"{self.geometry[p]}:{r.tobytes().hex()}:{t.tobytes().hex()}" for p, r, t in zip(paths, rel_r, rel_t))


def transfer_input_hash(index: OcclusionIndex, mesh: Mesh, uv: np.ndarray, settings: Mapping | str,
                        frame: str = schema.FRAME_WORLD) -> str:
    """What a mesh's T0 read (module docs): its own-frame geometry, its ε, the relative reach hash; for a
    ``world``-frame record (its coefficients depend on the prim's orientation) its R as well."""
    occluders = index.relative_reach(mesh)
    world = () if frame == schema.FRAME_OBJECT else ("world", quantized(mesh_frame(mesh)[0], NORMAL_QUANTUM))
    mapped = getattr(index, "normal_maps", {}).get(mesh.path)      # baked about its normal maps (store/maphash.py)
    return digest("T0", "frame-v2", index.geometry_of(mesh), repr(index.epsilon_of(mesh)), *occluders,
                  np.asarray(uv, np.float32), canonical_settings(settings), *world, *(() if mapped is None else
                                                                                    ("normal-map", mapped)))


# ----------------------------------------------------------------- what T1 reads

# The light's hashes (light_distribution_hash, light_image_hash, light_frame_hash) are prtusd.store.lighthash's.


def materials_hash(scene: Scene, paths: Sequence[str] | None = None) -> str:
    """Hash of what the surfaces of ``paths`` (default every mesh) look like: per mesh, the inputs of
    each material it binds (a texture by its file's bytes and reader settings) face by face, its
    ``doubleSided`` and the ``st`` primvars it would be sampled with. Content only: no prim or material
    path, no order (a mesh's part is its own digest; the parts are sorted), so a mesh added out of
    reach or a renamed prim changes nothing."""
    mats = [digest(*material_parts(m, file_digest)) for m in scene.materials]
    textured = {t.st_primvar for t in (m.diffuse_texture for m in scene.materials) if t is not None}
    textured |= {m.st_primvar for m in scene.materials if (getattr(m, "textures", None) or {}).get("metallic")}
    if textured:
        textured.add("st")
    textured |= {m.color_primvar for m in scene.materials if getattr(m, "color_primvar", None)}
    chosen = set(paths) if paths is not None else None
    per_mesh = []
    for mesh in scene.meshes:
        if chosen is not None and mesh.path not in chosen:
            continue
        fm = np.asarray(mesh.face_material, np.int64)
        used = sorted(set(fm.tolist()))
        parts = [tuple(mats[i] if 0 <= i < len(mats) else "none" for i in used),
                 np.searchsorted(np.asarray(used, np.int64), fm), np.asarray(mesh.tri_face, np.int64),
                 bool(mesh.double_sided)]
        for name in sorted(textured):
            pv = mesh.primvars.get(name)
            parts += [name, None if pv is None else np.asarray(pv, np.float32)]
        per_mesh.append(digest(*parts))
    return digest("materials-v2", *sorted(per_mesh))


def t1_light_inputs(scene: Scene, mesh: Mesh, deps: Sequence[str], frame: str) -> tuple[str, str, str]:
    """(light, materials, light_frame) of a T1 hash: for an ``object`` record the light set's image, the
    materials of ``deps`` (the prim and its reach set), :func:`light_frame_hash`; ``world``: distribution, all,
    "" (every light of the set: :mod:`prtusd.store.lighthash`)."""
    if frame == schema.FRAME_OBJECT:
        return light_image_hash(scene.lights), materials_hash(scene, deps), light_frame_hash(scene.lights, mesh)
    return light_distribution_hash(scene.lights), materials_hash(scene), ""


def interreflection_input_hash(t0_hash: str, seen_t0_hashes: Sequence[str | None], light_hash: str,
                               materials_digest: str, settings: Mapping | str, light_frame: str = "") -> str:
    """What a mesh's T1 read (module docs): its own T0 hash, the T0 hashes it sees (any order; None for
    an unshadowed mesh), :func:`light_distribution_hash`, :func:`materials_hash`, the settings and
    :func:`light_frame_hash` (the light's orientation relative to the prim)."""
    others = sorted("unshadowed" if h is None else h for h in seen_t0_hashes)
    return digest("T1", INTERREFLECTION_ESTIMATOR, t0_hash, *others, light_hash, materials_digest,
                  canonical_settings(settings), light_frame)


# ----------------------------------------------------------------- the freshness rule

@dataclass(frozen=True)
class Freshness:
    """A texture's state (:data:`STATES`), why (short phrases), and ``expected``, the input hash a bake
    would record now (None where it cannot be computed; a missing texture keeps it, so a T1 that sees the
    prim can still be judged)."""

    state: str
    reasons: tuple[str, ...] = ()
    expected: str | None = None
    when: str = ""

    @property
    def fresh(self) -> bool:
        return self.state == "fresh"

    @property
    def reason(self) -> str | None:
        """One sentence for a report; None when fresh."""
        if not self.reasons:
            return None
        text = "; ".join(self.reasons)
        return f"{text}, at {self.when}" if self.when and self.state == "stale" else text


T1_DIFFERS = ("input hash differs: the dome's texture or transform, a material, or a surface it sees changed, "
              "or the prim turned relative to the light, since the bake")


def texture_problem(file: str, asset: str = "", size: int | None = None) -> tuple[str, str] | None:
    """(state, why) of an unusable texture file, or None: ``missing`` when it is gone or unreadable,
    ``stale`` when it is not the size the bake record holds (another file in its place)."""
    shown = asset or file or "(none)"
    if not file or not assets.exists(file):
        return "missing", f"texture {shown} not found"
    try:
        read_texture_header(file)
    except PrtError as exc:
        return "missing", str(exc)
    if size is not None and assets.size(file) != int(size):
        return "stale", f"texture {shown} changed on disk since the bake"
    return None


def _when(time: float | None) -> str:
    return "the default time" if time is None else f"time {time:g}"


def transfer_freshness(record: schema.TransferRecord, mesh: Mesh | None, index: OcclusionIndex, *,
                       uv: np.ndarray | None = None, settings: Mapping | None = None,
                       time: float | None = None, previous: BakeRecord | None = None,
                       size: int | None = None) -> Freshness:
    """The one T0 rule (module docs): is ``record`` the texture a bake would make from these inputs?

    ``mesh`` is the prim as the stage gives it at the time judged (None: not
    renderable) and ``index`` that scene's :class:`OcclusionIndex`. ``uv`` and
    ``settings`` default to the mesh's ``record.uv_primvar`` and the record's
    own settings (a bake's plan passes the UVs it chose and the settings it is
    asked for). ``time`` is for the reasons; ``previous`` (the bake record of
    the texture) makes them specific, and ``size`` is the file size it holds.
    """
    when = _when(time)
    stale, expected = _transfer_inputs(record, mesh, index, uv, settings, time)
    if stale is None and expected != record.input_hash:
        stale = tuple(transfer_reasons(record, mesh, index, uv_hash(uv if uv is not None else
                                       mesh.primvars[record.uv_primvar]), settings, previous))
    problem = None if record.analytic else texture_problem(record.file, record.file_asset, size)
    if problem is not None and problem[0] == "missing":
        return Freshness("missing", (problem[1],), expected, when)
    if problem is not None or stale is not None:
        return Freshness("stale", ((problem[1],) if problem else ()) + (stale or ()), expected, when)
    return Freshness("fresh", (), expected, when)


def _transfer_inputs(record, mesh, index, uv, settings, time) -> tuple[tuple[str, ...] | None, str | None]:
    """(why the hash cannot be recomputed, or None; the recomputed hash, or None)."""
    if mesh is None:
        return (f"the mesh is not renderable at {_when(time)} (invisible, guide, or no faces left)",), None
    corners = len(mesh.face_vertex_indices)
    if uv is None:
        uv = mesh.primvars.get(record.uv_primvar)
        if uv is None:
            return (f"UV primvar {record.uv_primvar!r} is missing or not one value per corner",), None
    if uv.shape != (corners, 2):
        return (f"UV primvar {record.uv_primvar!r} has {len(uv)} values for {corners} corners",), None
    if settings is None:
        try:
            settings = record.settings_dict
        except ValueError:
            return ("prt:bake:settings is not valid JSON; the hash cannot be recomputed",), None
    return None, transfer_input_hash(index, mesh, uv, settings, record.frame)


def interreflection_freshness(record: schema.TransferRecord, transfer: Freshness, seen: Mapping[str, str | None],
                              light: str, materials: str, *, settings: Mapping | None = None,
                              time: float | None = None, previous: BakeRecord | None = None,
                              seen_states: Mapping[str, str] | None = None, size: int | None = None,
                              light_frame: str = "", scene_light: str | None = None,
                              scene_materials: str | None = None) -> Freshness:
    """The one T1 rule (module docs).

    ``transfer`` is the prim's own T0 state; ``seen`` maps the prim itself
    (first) and every mesh its rays reach to the T0 hash T1 reads of it (None:
    unshadowed); ``light`` and ``materials`` are the hashes now. ``settings``,
    ``time``, ``previous`` and ``size`` as :func:`transfer_freshness`;
    ``seen_states`` (path → T0 state) sharpens the reasons; ``light_frame`` is
    :func:`light_frame_hash` now. ``scene_light`` and ``scene_materials`` (the scene's
    :func:`light_distribution_hash` and :func:`materials_hash` of every mesh, what the bake record
    holds) name the reason; they default to ``light`` and ``materials``.
    """
    when = _when(time)
    problem = texture_problem(record.interreflection_file, record.interreflection_asset, size)
    if problem is not None:
        return Freshness(problem[0], (problem[1],), None, when)
    if not record.interreflection_input_hash:
        return Freshness("stale", (f"{schema.INTERREFLECTION_INPUT_HASH} is empty: staleness cannot be checked",),
                         None, when)
    if not transfer.fresh:
        return Freshness("stale", (f"its transfer texture is {transfer.state} ({'; '.join(transfer.reasons)})",),
                         None, when)
    if settings is None:
        settings = record.settings_dict
    paths = list(seen)
    expected = interreflection_input_hash(seen[paths[0]], list(seen.values()), light, materials, settings,
                                          light_frame)
    if expected == record.interreflection_input_hash:
        return Freshness("fresh", (), expected, when)
    reasons = []
    if previous is not None:
        if previous.light is not None and previous.light != (light if scene_light is None else scene_light):
            reasons.append("the dome's texture or transform changed, or a light was added, removed or turned")
        if previous.materials is not None and previous.materials != (
                materials if scene_materials is None else scene_materials):
            reasons.append("a material or material binding changed")
    for p in paths[1:]:
        state = (seen_states or {}).get(p, "fresh")
        if state != "fresh":
            reasons.append(f"the transfer texture of {p}, which it sees, is {state}")
        elif previous is not None:
            then = previous.prims[p].record.get("input_hash") if p in previous.prims else None
            if then != seen[p]:
                reasons.append(f"the transfer texture of {p}, which it sees, changed")
    return Freshness("stale", tuple(reasons) or (T1_DIFFERS,), expected, when)


# ----------------------------------------------------------------- a stage's inputs

def bake_time(record: schema.TransferRecord) -> float | None:
    """The time code a texture was baked at (``settings["time"]``; None = default)."""
    try:
        value = record.settings_dict.get("time")
    except (ValueError, AttributeError):
        return None
    return None if value is None else float(value)


BAKE_TIME = "bake time"
"""Judge a record at the time code it was baked at (the default of :class:`StageInputs`)."""


@functools.lru_cache(maxsize=32)
def _record_in(folder: str, _mtime_ns: int) -> BakeRecord | None:
    return read_record_in(Path(folder))


def record_beside(file: str) -> BakeRecord | None:
    """The bake record in the folder of a texture file, None when there is none."""
    if not file:
        return None
    folder = os.path.dirname(os.path.abspath(file))
    try:
        mtime = os.stat(os.path.join(folder, "bake.json")).st_mtime_ns
    except OSError:
        return None
    return _record_in(folder, mtime)


def _recorded_size(previous: BakeRecord | None, path: str, record, kind: str) -> int | None:
    """The size the bake record holds for ``path``'s texture of ``kind`` (None: it does not describe it:
    another input hash, or another file than the layer names, as a record one bake behind its layer)."""
    prim = previous.prims.get(path) if previous is not None else None
    info = prim.files.get(kind) if prim is not None and prim.record.get("input_hash") == record.input_hash else None
    file = record.file if kind == "transfer" else record.interreflection_file
    return int(info["bytes"]) if info and os.path.basename(info["path"]) == os.path.basename(file or "") else None


class StageInputs:
    """What freshness reads from one stage, once per time code: scenes, occlusion indices, T1's inputs.

    Parameters
    ----------
    stage : Usd.Stage
    report : Reporter, optional
        The first scene read reports its warnings here; later reads (other
        time codes) are silent, so a warning is not repeated per time.
    scenes : dict, optional
        Scenes already read, by time code (the renderer passes its own).
    previous, changed : StageInputs and set of str, optional
        The previous frame's inputs and the meshes whose geometry changed since: T0 judgements those
        meshes cannot affect are carried over (:mod:`prtusd.store.sequence`).
    remember : bool
        Keep what each T0 judgement depended on, for the next frame's ``previous`` (the renderer's).
    """

    def __init__(self, stage, report: Reporter | None = None, scenes: dict | None = None,
                 previous: StageInputs | None = None, changed: set[str] | None = None,
                 remember: bool = False) -> None:
        self.stage = stage
        self._previous, self._changed = (previous, set(changed)) if previous is not None and changed is not None \
            else (None, set())
        self._remember = remember
        self._carry: dict[tuple, tuple] = {}     # (path, record) -> (Freshness, sequence.dependencies)
        self._report = ensure(report)
        self._scenes: dict[float | None, Scene] = dict(scenes or {})
        self._by_path = {t: meshes_by_path(s) for t, s in self._scenes.items()}
        self._index: dict[float | None, OcclusionIndex] = {}
        self._t1: dict[float | None, tuple[str, str]] = {}
        self._t0: dict[tuple[str, float | None], Freshness | None] = {}
        self._fresh: dict[tuple, Freshness] = {}

    # -- reading
    def scene(self, time: float | None) -> Scene:
        key = None if time is None else float(time)
        if key not in self._scenes:
            report = self._report if not self._scenes else SILENT
            self._scenes[key] = read_scene(self.stage, time=key, report=report)
            self._by_path[key] = meshes_by_path(self._scenes[key])
        return self._scenes[key]

    def mesh(self, path: str, time: float | None) -> Mesh | None:
        self.scene(time)
        return self._by_path[None if time is None else float(time)].get(path)

    def index(self, time: float | None) -> OcclusionIndex:
        key = None if time is None else float(time)
        if key not in self._index:
            last = next(iter(self._previous._index.values()), None) if self._previous is not None else None
            self._index[key] = OcclusionIndex(occluding_scene(self.scene(key)), last, self._changed if last else None)
        return self._index[key]

    def built_index(self, time: float | None) -> OcclusionIndex | None:
        """The occlusion index at ``time`` when a judgement built (or was given) one, else None."""
        return self._index.get(None if time is None else float(time))

    def use_index(self, time: float | None, index: OcclusionIndex) -> None:
        """Judge at ``time`` with an index already built on the same scene (the renderer's cache)."""
        self._index[None if time is None else float(time)] = index

    def interreflection_inputs(self, time: float | None) -> tuple[str, str]:
        """(light distribution hash, every mesh's materials hash) at ``time``: what the bake record holds."""
        key = None if time is None else float(time)
        if key not in self._t1:
            scene = self.scene(key)
            self._t1[key] = (light_distribution_hash(scene.lights), materials_hash(scene))
        return self._t1[key]

    def record(self, path: str) -> schema.TransferRecord | None:
        """The prim's transfer record; PrtError when it is malformed."""
        prim = self.stage.GetPrimAtPath(path)
        return schema.read_transfer(prim) if prim else None

    # -- the rule, on this stage
    @staticmethod
    def _at(record, time):
        return bake_time(record) if time is BAKE_TIME else None if time is None else float(time)

    def transfer(self, path: str, record: schema.TransferRecord, time=BAKE_TIME) -> Freshness:
        """:func:`transfer_freshness` of ``path``'s record judged at ``time`` (None: the default time)."""
        at = self._at(record, time)
        key = (path, at, record)                         # records are frozen: one answer per record and time
        if key not in self._fresh:
            carried = sequence.carried_freshness(self._previous, self, path, record, at, self._changed)
            if carried is not None:
                self._fresh[key] = carried
                return carried
            previous = record_beside(record.file)
            self._fresh[key] = watch_kept_reach(self, path, record, at, transfer_freshness(
                record, **judged_inputs(self, path, record, at, OcclusionIndex), time=at, previous=previous,
                size=_recorded_size(previous, path, record, "transfer")))
            if self._remember:
                self._carry[path, record] = (self._fresh[key], sequence.dependencies(self, path, record, at))
        return self._fresh[key]

    def _seen_t0(self, path: str, time: float | None) -> tuple[str | None, str]:
        """(T0 hash a bake would give ``path`` now or "unavailable"; its state) of a mesh a T1 sees."""
        key = (path, None if time is None else float(time))
        if key not in self._t0:
            try:
                record = self.record(path)
            except PrtError:
                self._t0[key] = None
            else:
                self._t0[key] = Freshness("unbaked") if record is None else self.transfer(path, record, time)
        got = self._t0[key]
        if got is None:
            return "unavailable", "stale"
        if got.state == "unbaked":
            return None, "unbaked"
        return (got.expected or "unavailable"), got.state

    def interreflection(self, path: str, record: schema.TransferRecord, time=BAKE_TIME) -> Freshness:
        """:func:`interreflection_freshness` of ``path``'s record judged at ``time`` (None: the default time)."""
        at = self._at(record, time)
        own = self.transfer(path, record, at)
        mesh = self.mesh(path, at)
        if not own.fresh or mesh is None:
            return interreflection_freshness(record, own, {}, "", "", time=at)
        deps = [path, *self.index(at).reach(mesh)]
        seen, states = {}, {}
        for p in deps:
            seen[p], states[p] = self._seen_t0(p, at)
        world_light, all_materials = self.interreflection_inputs(at)
        light, materials, light_frame = t1_light_inputs(self.scene(at), mesh, deps, record.frame)
        previous = record_beside(record.interreflection_file)
        return interreflection_freshness(record, own, seen, light, materials, time=at,
                                         previous=previous, seen_states=states, light_frame=light_frame,
                                         scene_light=world_light, scene_materials=all_materials,
                                         size=_recorded_size(previous, path, record, "interreflection"))
