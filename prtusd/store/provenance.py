"""TODO: prtusd.store.provenance (from prtusd.bake, prtusd.tools.inspection, prtusd.bake.interreflection, prtusd.render.sceneindex)."""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import SILENT, Reporter, ensure
from prtusd.geometry import reach
from prtusd.geometry import uv_atlas as uvmod
from prtusd.geometry.raytrace import ray_epsilon
from prtusd.store.textures import read_texture_header
from prtusd.usd import schema
from prtusd.usd.light import DomeLight
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene

# ----------------------------------------------------------------- hashing

def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str(p.dtype).encode())
            h.update(str(p.shape).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b"\0")
    return h.hexdigest()


def mesh_geometry_hash(mesh: Mesh) -> str:
    """Hash of a mesh's world-space geometry and shading normals."""
    return _digest(mesh.path, mesh.points.astype(np.float64), mesh.face_vertex_indices.astype(np.int64),
                   mesh.triangles.astype(np.int64), mesh.normals.astype(np.float32))


def uv_hash(uv: np.ndarray) -> str:
    """Hash of a mesh's transfer UVs (float32, as the G-buffer reads them)."""
    return _digest("uv", np.asarray(uv, np.float32))


def uv_inputs_hash(mesh: Mesh, resolution: int) -> str:
    """Hash of everything :func:`prtusd.geometry.uv_atlas.generate_uvs` reads: equal hashes give equal UVs."""
    return _digest("xatlas", mesh.points.astype(np.float64), mesh.face_vertex_counts.astype(np.int64),
                   mesh.face_vertex_indices.astype(np.int64), mesh.triangles.astype(np.int64),
                   mesh.tri_face.astype(np.int64), int(resolution), uvmod.default_padding(resolution))


class OcclusionIndex:
    """The scene-level inputs of T0 hashes: per mesh its geometry hash and box, the ray offset.

    Parameters
    ----------
    scene : Scene

    Attributes
    ----------
    paths : list of str
        Mesh paths in scene order.
    geometry : dict
        Path → :func:`mesh_geometry_hash`.
    bounds : (M, 2, 3) float64
        World boxes (:func:`prtusd.geometry.reach.mesh_bounds`).
    epsilon : float
        :func:`prtusd.geometry.raytrace.ray_epsilon`, what the tracer offsets rays by.
    margin : float
        The reach test's margin, ``REACH_MARGIN_OFFSETS · epsilon``.
    """

    def __init__(self, scene: Scene) -> None:
        self._meshes = {m.path: m for m in scene.meshes}
        self.paths = [m.path for m in scene.meshes]
        self.geometry = {m.path: mesh_geometry_hash(m) for m in scene.meshes}
        self.bounds = (np.stack([reach.mesh_bounds(m) for m in scene.meshes]) if scene.meshes
                       else np.zeros((0, 2, 3)))
        self.epsilon = float(ray_epsilon(scene))
        self.margin = reach.REACH_MARGIN_OFFSETS * self.epsilon
        self._reach: dict[str, list[str]] = {}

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


def occlusion_index(scene: Scene) -> OcclusionIndex:
    """:class:`OcclusionIndex` of ``scene``: build once, hash every mesh against it."""
    return OcclusionIndex(scene)


def transfer_input_hash(index: OcclusionIndex, mesh: Mesh, uv: np.ndarray, hashed_settings: dict) -> str:
    """What a mesh's T0 read: its geometry, its UVs, the settings, the ray offset and
    the geometry of every mesh its rays can reach (module docs)."""
    occluders = [index.geometry[p] for p in index.reach(mesh)]
    return _digest("T0", "reach-v1", mesh_geometry_hash(mesh), repr(index.epsilon), *occluders,
                   np.asarray(uv, np.float32), json.dumps(hashed_settings, sort_keys=True))

#: Estimator identifier, part of T1's input hash.
ESTIMATOR = "t1-cosine-hammersley-tpfl-clamp0-v1"


# ----------------------------------------------------------------- hashing

def _file_digest(path: str | None) -> str:
    if not path or not os.path.isfile(path):
        return "missing"
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def light_distribution_hash(dome: DomeLight) -> str:
    """Hash of the dome's radiance *distribution*: texture content and transform.

    Not its ``scale`` (intensity, exposure, colour, colour temperature): T1 is
    stored per unit scale and stays valid when only the scale changes.
    """

    image = "constant" if dome.image is None else np.asarray(dome.image, dtype=np.float32)
    return _digest("dome", image, np.asarray(dome.to_world, dtype=np.float64))


def _material_parts(mat) -> tuple:
    tex = mat.diffuse_texture
    tex_parts = None if tex is None else (
        tex.st_primvar, tex.wrap_s, tex.wrap_t, np.asarray(tex.scale, np.float64),
        np.asarray(tex.bias, np.float64), tex.source_color_space, tex.output,
        np.asarray(tex.fallback, np.float64), _file_digest(tex.file))
    return (np.asarray(mat.diffuse_color, np.float64), tex_parts, float(mat.roughness), float(mat.metallic),
            float(mat.ior), bool(mat.use_specular_workflow), np.asarray(mat.specular_color, np.float64),
            float(mat.opacity))


def materials_hash(scene: Scene) -> str:
    """Hash of what every surface looks like: all materials, conservatively.

    Covers each material's inputs (a diffuseColor texture by its file's
    bytes and its reader settings), and per mesh its bindings
    (``face_material``, ``tri_face``), ``doubleSided`` and the ``st``
    primvars a texture may read.
    """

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
    return _digest("materials", len(scene.materials), *parts)


def interreflection_input_hash(t0_hash: str, scene_t0_hashes: Sequence[str | None], light_hash: str,
                               materials_digest: str, hashed_settings: dict) -> str:
    """What a mesh's T1 read, for ``prt:interreflection:inputHash``.

    Parameters
    ----------
    t0_hash : str
        The mesh's own T0 input hash (:func:`prtusd.store.provenance.transfer_input_hash`):
        its geometry, every occluder, its UVs, the settings.
    scene_t0_hashes : sequence of (str or None)
        The T0 input hashes of **every** mesh of the scene (the secondary
        surfaces' T0 and UVs), None for a mesh without a T0 texture
        (unshadowed). Order does not matter (each hash names its mesh).
    light_hash : str
        :func:`light_distribution_hash` of the bake's dome.
    materials_digest : str
        :func:`materials_hash` of the scene.
    hashed_settings : dict
        :meth:`prtusd.bake.BakeSettings.hashed`.

    Returns
    -------
    str
        Hex SHA-256.
    """

    others = sorted("unshadowed" if h is None else h for h in scene_t0_hashes)
    return _digest("T1", ESTIMATOR, t0_hash, *others, light_hash, materials_digest,
                   json.dumps(hashed_settings, sort_keys=True))


def _bake_hashing():
    """bake.py's (occlusion_index, transfer_input_hash), or None where it cannot be imported."""
    return occlusion_index, transfer_input_hash


def _is_stale(record, mesh: Mesh, uv, scene_hash) -> bool:
    """The bake's recorded input hash against this mesh's (bake.py's hashing)."""
    hashing = _bake_hashing()
    if hashing is None:
        return False
    hasher = hashing[1]
    try:
        settings = json.loads(record.settings) if record.settings else {}
    except ValueError:
        return True
    return hasher(scene_hash, mesh, uv, settings) != record.input_hash


# --------------------------------------------------------------------------
# freshness


class SceneCache:
    """:func:`prtusd.usd.stage.read_scene` of one stage, once per time code.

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
        from prtusd.usd.stage import read_scene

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
        """The scene's :class:`prtusd.store.provenance.OcclusionIndex` at ``time`` (what T0 hashes read)."""

        key = None if time is None else float(time)
        if key not in self._hashes:
            self._hashes[key] = occlusion_index(self.scene(key))
        return self._hashes[key]


    def interreflection_inputs(self, time: float | None) -> tuple[str, str]:
        """(light distribution hash, materials hash) at ``time``: what T1 hashes read besides T0."""

        key = None if time is None else float(time)
        if key not in self._t1_inputs:
            scene = self.scene(key)
            self._t1_inputs[key] = (light_distribution_hash(scene.dome), materials_hash(scene))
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

    return transfer_input_hash(scenes.geometry_hash(time), mesh,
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

    from prtusd.store import record as record_m

    try:
        doc = json.loads((Path(folder) / record_m.RECORD_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != record_m.RECORD_FORMAT:
        return None
    return doc.get("light"), doc.get("materials")


def _recorded_t1_inputs(t1_file: str) -> tuple[str | None, str | None] | None:
    try:
        from prtusd.bake import plan
        from prtusd.store import record as record_m
    except ImportError:
        return None
    folder = os.path.dirname(t1_file)
    try:
        mtime = os.stat(os.path.join(folder, record_m.RECORD_NAME)).st_mtime_ns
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
    expected = interreflection_input_hash(hashes[path], [hashes[p] for p in deps], light, materials,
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
