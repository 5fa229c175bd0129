"""Provenance: every digest prtusd writes or compares, and the one freshness rule.

A baked texture is only as good as the inputs it was baked from. This module
says what those inputs are (the hashes), and whether a texture still matches
the stage (:func:`transfer_freshness`, :func:`interreflection_freshness`).
The bake's plan, ``prtusd inspect``, ``prtusd check`` and the renderer all
call these two functions, so they cannot disagree.

Digests
-------
One hash, SHA-256. :func:`digest` hashes parts in order, each followed by a
NUL byte: an array by its dtype, shape and bytes, a mapping by its items in
key order, anything else by its ``repr`` (so pass large arrays as parts of
their own, never inside a tuple: numpy's repr elides). Input hashes, the bake record, the
plan's identity, the scene fingerprint, shard pieces and the renderer's
change fingerprints use it or :func:`file_digest` / :func:`bytes_digest`.
(The ray RNG keys prim paths with SHA-256 too,
:func:`prtusd.shmath.sampling.string_key`.)

What the hashes cover
    T0 (:func:`transfer_input_hash`, ``prt:bake:inputHash``): the mesh's own
    geometry, transform and path (:func:`mesh_geometry_hash`), its transfer
    UVs, the hashed settings, the ray offset ε (it moves every ray origin) and
    the geometry of every other mesh whose box its rays can reach
    (:mod:`prtusd.geometry.reach`; :class:`OcclusionIndex` holds the scene's
    part). T1 (:func:`interreflection_input_hash`): its own T0 hash, the T0
    hashes of what it sees, the light's distribution (not its scale), every
    material and binding, and the settings. :func:`scene_fingerprint`: paths
    and geometry hashes in scene order, what a farm worker checks it read.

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
from prtusd.store.record import BakeRecord, read_record_in
from prtusd.store.textures import read_texture_header
from prtusd.usd import assets, schema
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene, read_scene

#: Estimator identifiers, part of the hashes: a new estimator makes every texture stale.
TRANSFER_ESTIMATOR = "cv-cosine-hammersley-v1"
INTERREFLECTION_ESTIMATOR = "t1-cosine-hammersley-tpfl-clamp0-v1"

STATES = ("fresh", "stale", "missing", "unbaked")   #: of a transfer texture (module docs)
T1_STATES = ("fresh", "stale", "missing")            #: of an inter-reflection texture


# ----------------------------------------------------------------- digests

def digest(*parts) -> str:
    """Hex SHA-256 of ``parts`` (module docs: arrays by dtype, shape and bytes; mappings by sorted key)."""
    h = hashlib.sha256()
    _update(h, parts)
    return h.hexdigest()


def _update(h, parts) -> None:
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str(p.dtype).encode())
            h.update(str(p.shape).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        elif isinstance(p, Mapping):
            h.update(b"{")
            for key in sorted(p, key=str):
                _update(h, (str(key), p[key]))
            h.update(b"}")
        else:
            h.update(repr(p).encode())
        h.update(b"\0")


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
    """Hash of a mesh's path, world-space geometry and shading normals."""
    return digest(mesh.path, mesh.points.astype(np.float64), mesh.face_vertex_indices.astype(np.int64),
                  mesh.triangles.astype(np.int64), mesh.normals.astype(np.float32))


def uv_hash(uv: np.ndarray) -> str:
    """Hash of a mesh's transfer UVs (float32, as the G-buffer reads them)."""
    return digest("uv", np.asarray(uv, np.float32))


def uv_inputs_hash(mesh: Mesh, resolution: int) -> str:
    """Hash of everything xatlas reads (:func:`prtusd.geometry.uv_atlas.generate_uvs`): equal hashes, equal UVs."""
    return digest("xatlas", mesh.points.astype(np.float64), mesh.face_vertex_counts.astype(np.int64),
                  mesh.face_vertex_indices.astype(np.int64), mesh.triangles.astype(np.int64),
                  mesh.tri_face.astype(np.int64), int(resolution), default_padding(resolution))


def scene_fingerprint(paths: Sequence[str], geometry: Mapping[str, str]) -> str:
    """Paths and geometry hashes of every mesh in scene order (module docs)."""
    return digest("scene", *[(p, geometry[p]) for p in paths])


class OcclusionIndex:
    """The scene-level inputs of T0 hashes, built once per scene.

    ``paths`` (scene order), ``geometry`` (path → :func:`mesh_geometry_hash`),
    ``bounds`` ((M, 2, 3) world boxes), ``epsilon`` (the tracer's ray offset),
    ``margin`` (the reach test's, ``REACH_MARGIN_OFFSETS · epsilon``) and
    ``fingerprint`` (:func:`scene_fingerprint`).
    """

    def __init__(self, scene: Scene) -> None:
        self._meshes = {m.path: m for m in scene.meshes}
        self.paths = [m.path for m in scene.meshes]
        self.geometry = {m.path: mesh_geometry_hash(m) for m in scene.meshes}
        self.bounds = (np.stack([reach.mesh_bounds(m) for m in scene.meshes]) if scene.meshes
                       else np.zeros((0, 2, 3)))
        self.epsilon = float(ray_epsilon(scene))
        self.margin = reach.REACH_MARGIN_OFFSETS * self.epsilon
        self.fingerprint = scene_fingerprint(self.paths, self.geometry)
        self._reach: dict[str, list[str]] = {}

    def geometry_of(self, mesh: Mesh) -> str:
        """:func:`mesh_geometry_hash` of ``mesh``: the index's own when it was built on this mesh."""
        return self.geometry[mesh.path] if self._meshes.get(mesh.path) is mesh else mesh_geometry_hash(mesh)

    def reach(self, mesh: Mesh) -> list[str]:
        """Paths of the other meshes (scene order) whose boxes ``mesh``'s rays can reach."""
        cached = self._meshes.get(mesh.path) is mesh
        if cached and mesh.path in self._reach:
            return self._reach[mesh.path]
        mask = reach.reach_mask(mesh, self.bounds, self.margin)
        found = [p for p, hit in zip(self.paths, mask) if hit and p != mesh.path]
        if cached:
            self._reach[mesh.path] = found
        return found


def transfer_input_hash(index: OcclusionIndex, mesh: Mesh, uv: np.ndarray, settings: Mapping | str) -> str:
    """What a mesh's T0 read (module docs)."""
    occluders = [index.geometry[p] for p in index.reach(mesh)]
    return digest("T0", "reach-v1", index.geometry_of(mesh), repr(index.epsilon), *occluders,
                  np.asarray(uv, np.float32), canonical_settings(settings))


# ----------------------------------------------------------------- what T1 reads

def light_distribution_hash(dome) -> str:
    """Hash of the dome's radiance *distribution* (texture content and transform), not its ``scale``:
    T1 is stored per unit scale and stays valid when only intensity, exposure or colour change."""
    image = "constant" if dome.image is None else np.asarray(dome.image, dtype=np.float32)
    return digest("dome", image, np.asarray(dome.to_world, dtype=np.float64))


def _material_parts(mat) -> tuple:
    tex = mat.diffuse_texture
    tex_parts = None if tex is None else (
        tex.st_primvar, tex.wrap_s, tex.wrap_t, np.asarray(tex.scale, np.float64),
        np.asarray(tex.bias, np.float64), tex.source_color_space, tex.output,
        np.asarray(tex.fallback, np.float64), file_digest(tex.file))
    return (np.asarray(mat.diffuse_color, np.float64), tex_parts, float(mat.roughness), float(mat.metallic),
            float(mat.ior), bool(mat.use_specular_workflow), np.asarray(mat.specular_color, np.float64),
            float(mat.opacity))


def materials_hash(scene: Scene) -> str:
    """Hash of what every surface looks like, conservatively: every material's inputs (a texture by its
    file's bytes and reader settings), and per mesh its bindings, ``doubleSided`` and the ``st`` primvars."""
    parts = []
    for mat in scene.materials:
        parts.extend(_material_parts(mat))
    textured = {t.st_primvar for t in (m.diffuse_texture for m in scene.materials) if t is not None}
    if textured:
        textured.add("st")
    for mesh in sorted(scene.meshes, key=lambda m: m.path):
        parts += [mesh.path, np.asarray(mesh.face_material, np.int64), np.asarray(mesh.tri_face, np.int64),
                  bool(mesh.double_sided)]
        for name in sorted(textured):
            pv = mesh.primvars.get(name)
            parts += [name, None if pv is None else np.asarray(pv, np.float32)]
    return digest("materials", len(scene.materials), *parts)


def interreflection_input_hash(t0_hash: str, seen_t0_hashes: Sequence[str | None], light_hash: str,
                               materials_digest: str, settings: Mapping | str) -> str:
    """What a mesh's T1 read (module docs): its own T0 hash, the T0 hashes it sees (any order; None for
    an unshadowed mesh), :func:`light_distribution_hash`, :func:`materials_hash` and the settings."""
    others = sorted("unshadowed" if h is None else h for h in seen_t0_hashes)
    return digest("T1", INTERREFLECTION_ESTIMATOR, t0_hash, *others, light_hash, materials_digest,
                  canonical_settings(settings))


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


#: The reason when the hash differs and no bake record tells why.
T0_DIFFERS = "input hash differs: geometry, transforms, an occluder, the UVs or the settings changed since the bake"
T1_DIFFERS = ("input hash differs: the dome's texture or transform, a material, or a surface it sees changed "
              "since the bake")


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
        stale = tuple(_transfer_reasons(record, mesh, index, uv if uv is not None else
                                        mesh.primvars[record.uv_primvar], settings, previous))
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
    return None, transfer_input_hash(index, mesh, uv, settings)


def _transfer_reasons(record, mesh: Mesh, index: OcclusionIndex, uv, settings, previous) -> list[str]:
    """What changed since the bake, as far as the record and the bake record tell."""
    try:
        before = record.settings_dict
    except ValueError:
        before = {}
    now = dict(before if settings is None else settings)
    reasons = []
    changed = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    if changed:
        reasons.append("settings changed: " + ", ".join(f"{k} {before.get(k)!r} -> {now.get(k)!r}"
                                                       for k in changed))
    prev = previous.prims.get(mesh.path) if previous is not None else None
    if prev is None or prev.record.get("input_hash") != record.input_hash:
        return reasons or [T0_DIFFERS]
    own = index.geometry_of(mesh) != prev.geometry
    if own:
        reasons.append("its geometry or transform changed")
    if uv_hash(uv) != prev.uv_hash:
        reasons.append("its UVs changed")
    if index.epsilon != previous.epsilon:
        reasons.append("the ray offset changed (the scene's bounds changed)")
    new_reach = set(index.reach(mesh))
    old_reach = set()
    if not own:
        others = [p for p in previous.prims if p != mesh.path]
        if others:
            boxes = np.stack([previous.prims[p].bounds for p in others])
            mask = reach.reach_mask(mesh, boxes, reach.REACH_MARGIN_OFFSETS * previous.epsilon)
            old_reach = {p for p, hit in zip(others, mask) if hit}
    for p in sorted(new_reach | old_reach):
        then = previous.prims[p].geometry if p in previous.prims else None
        now_geo = index.geometry.get(p)
        if then != now_geo:
            what = "appeared" if then is None else "was removed" if now_geo is None else "changed"
            reasons.append(f"occluder {p} {what}")
    return reasons or [T0_DIFFERS]


def interreflection_freshness(record: schema.TransferRecord, transfer: Freshness, seen: Mapping[str, str | None],
                              light: str, materials: str, *, settings: Mapping | None = None,
                              time: float | None = None, previous: BakeRecord | None = None,
                              seen_states: Mapping[str, str] | None = None, size: int | None = None) -> Freshness:
    """The one T1 rule (module docs).

    ``transfer`` is the prim's own T0 state; ``seen`` maps the prim itself
    (first) and every mesh its rays reach to the T0 hash T1 reads of it (None:
    unshadowed); ``light`` and ``materials`` are the hashes now. ``settings``,
    ``time``, ``previous`` and ``size`` as :func:`transfer_freshness`;
    ``seen_states`` (path → T0 state) sharpens the reasons.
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
    expected = interreflection_input_hash(seen[paths[0]], list(seen.values()), light, materials, settings)
    if expected == record.interreflection_input_hash:
        return Freshness("fresh", (), expected, when)
    reasons = []
    if previous is not None:
        if previous.light is not None and previous.light != light:
            reasons.append("the dome's texture or transform changed")
        if previous.materials is not None and previous.materials != materials:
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
    """

    def __init__(self, stage, report: Reporter | None = None, scenes: dict | None = None) -> None:
        self.stage = stage
        self._report = ensure(report)
        self._scenes: dict[float | None, Scene] = dict(scenes or {})
        self._by_path = {t: {m.path: m for m in s.meshes} for t, s in self._scenes.items()}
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
            self._by_path[key] = {m.path: m for m in self._scenes[key].meshes}
        return self._scenes[key]

    def mesh(self, path: str, time: float | None) -> Mesh | None:
        self.scene(time)
        return self._by_path[None if time is None else float(time)].get(path)

    def index(self, time: float | None) -> OcclusionIndex:
        key = None if time is None else float(time)
        if key not in self._index:
            self._index[key] = OcclusionIndex(self.scene(key))
        return self._index[key]

    def use_index(self, time: float | None, index: OcclusionIndex) -> None:
        """Judge at ``time`` with an index already built on the same scene (the renderer's cache)."""
        self._index[None if time is None else float(time)] = index

    def interreflection_inputs(self, time: float | None) -> tuple[str, str]:
        """(light distribution hash, materials hash) at ``time``."""
        key = None if time is None else float(time)
        if key not in self._t1:
            scene = self.scene(key)
            self._t1[key] = (light_distribution_hash(scene.dome), materials_hash(scene))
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
            previous = record_beside(record.file)
            self._fresh[key] = transfer_freshness(record, self.mesh(path, at), self.index(at), time=at,
                                                  previous=previous,
                                                  size=_recorded_size(previous, path, record, "transfer"))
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
        light, materials = self.interreflection_inputs(at)
        previous = record_beside(record.interreflection_file)
        return interreflection_freshness(record, own, seen, light, materials, time=at, previous=previous,
                                         seen_states=states,
                                         size=_recorded_size(previous, path, record, "interreflection"))
