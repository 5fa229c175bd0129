"""The scene index: a USD stage as render prims, and what changed since the last sync.

Hydra's shape: the stage is read through :func:`prtusd.usd.stage.read_scene`
(the one door to USD) into *render prims* — :class:`RenderMesh` (geometry,
transfer record, transfer UVs), materials, the dome light and the camera —
and every :meth:`SceneIndex.sync` returns a :class:`DirtySet` naming the
prims the render delegate must re-sync.

Change tracking
---------------
- Authoring on the stage is observed through ``Usd.Notice.ObjectsChanged``
  (resynced and info-only paths), collected between syncs.
- Time: at population the index records which prims have time-varying
  attributes (their own or an ancestor's, e.g. an animated xform or a
  light's rotation). Moving to another time code touches only those.
- When nothing was touched, a sync costs nothing. When only cameras were
  (a camera move: every touched prim a camera with nothing but cameras
  under it), only the cameras are read again: no mesh is re-read or
  re-hashed, and freshness, which no camera is an input of, stays the last
  sync's. Otherwise the scene is
  re-read (after a time change alone, only the meshes a time-varying prim
  is or is above; the others are the last sync's, ``read_scene``'s
  ``reuse``) and each render prim's *fingerprint* (a digest of its data) is
  compared with the last one: only prims whose data changed are dirty, so
  a rotating dome re-projects the light and uploads no geometry.

Render prim ids are the mesh's position in :attr:`RenderScene.meshes`
(traversal order), stable across syncs while the set of meshes is the same;
the ``primId`` AOV holds them.

Camera choice (:func:`prtusd.usd.camera.choose_camera`): ``camera_path`` when given (PrtError
when it names no camera), else the stage's primary camera
(``customLayerData["primaryCamera"]`` of the root layer, or of the first
layer of the layer stack that has one, so a baked overlay over a stage keeps
its camera), else the first camera in traversal order, else a framing camera
(:func:`prtusd.usd.camera.framing_camera`).

Analytic prims: a mesh whose ``prt:transfer:mode`` is ``"analytic"`` has no
texture by design (nothing occludes it), so it is shaded exactly as an unbaked
mesh — the unshadowed clamped cosine about the shading normal (``transfer``
None) — but it is listed in :attr:`RenderScene.analytic_prims`, not in
``fallback_prims`` (no "no transfer texture" warning) nor in
``unbounced_prims`` (nothing occludes it, so there is no indirect light to
miss). Its bands do not set the render's band count (there is no texture to
match). Its staleness is judged like a texture's when it has its UVs (the
input hash covers the occluders: something that comes to occlude it makes
it stale).

Frames: a record with ``prt:transfer:frame = "object"`` (:func:`record_frame`)
gives its render prim ``to_prim = Rᵀ``, R the prim's own frame at the
sync's time code (:func:`prtusd.usd.xform.prim_frame`); world-frame records
and unbaked meshes get the identity. A rotation change is in the mesh's
fingerprint (its points move too), so the delegate re-syncs the prim and
the per-prim light table rewrites its block (:mod:`prtusd.render.primlight`).

PointInstancers: each instance is a render prim of its own (its mesh's
``source`` is the prototype mesh, :mod:`prtusd.usd.instancer`), drawn with
the prototype's record and texture (the delegate loads a texture once per
record) and its own frame, so the light is rotated into every instance's
frame; their staleness is the prototype's, judged once.

Staleness: a baked mesh is *stale* when the input hash the bake recorded
(``prt:bake:inputHash``) differs from the hash of the mesh as read at the
render's time code: the one freshness rule of :mod:`prtusd.store.provenance`
(:class:`~prtusd.store.provenance.StageInputs`), which the bake, ``inspect``
and ``check`` call too; with ``bounces=1`` T1 is judged the same way
(:meth:`RenderScene.stale_interreflection_prims`). A stale mesh still
renders from its texture and is reported.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pxr import Tf, Usd, UsdGeom

from prtusd.core.progress import Reporter, ensure
from prtusd.store.provenance import StageInputs, digest
from prtusd.store.sequence import same_geometry
from prtusd.usd import schema
from prtusd.usd.camera import Camera, choose_camera, read_camera
from prtusd.usd.light import DomeLight
from prtusd.usd.lights import LightSet
from prtusd.usd.material import Material
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene, read_scene
from prtusd.usd.xform import prim_frame


@dataclass
class RenderMesh:
    """One mesh as the delegate sees it.

    Attributes
    ----------
    prim_id : int
        Index in :attr:`RenderScene.meshes`; the ``primId`` AOV value.
    mesh : Mesh
        World-space geometry at the sync's time code.
    transfer : TransferRecord or None
        ``PrtTransferAPI`` of the prim; None when unbaked or analytic
        (unshadowed shading).
    transfer_uv : (C, 2) float32 or None
        The transfer UV of every corner (the ``prt:uvPrimvar`` primvar).
    stale : bool
        The bake's input hash differs from the mesh's (see module docs).
    fingerprint : str
        Digest of everything above; the delegate re-syncs when it changes.
    analytic : bool
        The prim's ``prt:transfer:mode`` is ``"analytic"``: unshadowed by
        design, not for want of a texture.
    to_prim : (3, 3) float64
        ``Rᵀ``, world → the frame the prim's transfer is stored in: ``R`` is
        :func:`prtusd.usd.xform.prim_frame` of its ``local_to_world`` for an
        object-frame record (``prt:transfer:frame = "object"``), the identity
        for a world-frame record or an unbaked mesh. The light is rotated
        into it per prim (:mod:`prtusd.render.primlight`).
    mirrored : bool
        An object-frame prim whose transform mirrors (det < 0): its transfer
        is right only for the scale and mirroring it was baked with.
    """

    prim_id: int
    mesh: Mesh
    transfer: object | None
    transfer_uv: np.ndarray | None
    stale: bool
    fingerprint: str
    analytic: bool = False
    to_prim: np.ndarray = field(default_factory=lambda: np.eye(3))
    mirrored: bool = False

    @property
    def path(self) -> str:
        return self.mesh.path


@dataclass
class RenderScene:
    """Everything one frame renders."""

    meshes: list[RenderMesh]
    materials: list[Material]
    dome: DomeLight
    camera: Camera
    up_axis: str
    bounds: np.ndarray
    time: float | None
    material_fingerprints: list[str] = field(default_factory=list)
    dome_fingerprint: str = ""
    camera_fingerprint: str = ""
    inputs: StageInputs | None = None      # what freshness read, for the T1 question below
    judged_at: float | None = None         # the time freshness was judged at: ``time``, or before a camera move
    lights: LightSet | None = None         # every light (None: the set of ``dome`` alone)
    _stale_t1: list[str] | None = field(default=None, repr=False)

    def stale_interreflection_prims(self) -> list[str]:
        """Meshes whose inter-reflection texture is stale at this time (asked by ``bounces=1`` renders only:
        it hashes every material's texture files), computed once per scene."""
        if self._stale_t1 is None:
            self._stale_t1 = [m.path for m in self.meshes
                              if self.inputs is not None and m.transfer is not None and m.transfer.interreflection_file
                              and self.inputs.interreflection(m.path, m.transfer, self.judged_at).state == "stale"]
        return self._stale_t1

    @property
    def fallback_prims(self) -> list[str]:
        """Meshes shaded with unshadowed SH irradiance for want of a transfer texture (not analytic ones)."""
        return [m.path for m in self.meshes if m.transfer is None and not m.analytic]

    @property
    def analytic_prims(self) -> list[str]:
        """Meshes the bake found unoccluded: unshadowed by design (``prt:transfer:mode = "analytic"``)."""
        return [m.path for m in self.meshes if m.analytic]

    @property
    def stale_prims(self) -> list[str]:
        return [m.path for m in self.meshes if m.stale]

    @property
    def unbounced_prims(self) -> list[str]:
        """Meshes without an inter-reflection texture (no indirect light at ``bounces=1``); not analytic ones."""
        return [m.path for m in self.meshes
                if not m.analytic and (m.transfer is None or not m.transfer.interreflection_file)]


@dataclass
class DirtySet:
    """What changed since the previous sync."""

    meshes: set[int] = field(default_factory=set)   # prim ids to re-sync
    all_meshes: bool = False                        # the mesh list itself changed
    materials: bool = False
    light: bool = False
    camera: bool = False

    @property
    def empty(self) -> bool:
        return not (self.meshes or self.all_meshes or self.materials or self.light or self.camera)


def _mesh_fingerprint(mesh: Mesh, transfer, uv, to_prim) -> str:
    return digest(mesh.path, mesh.points, mesh.triangles, mesh.normals, mesh.face_material,
                   mesh.tri_face, mesh.primvars, mesh.double_sided, repr(transfer), uv, to_prim)


def record_frame(record) -> str:
    """``"world"`` or ``"object"``: the frame ``record``'s transfer is stored in (world when unrecorded)."""
    return "world" if record is None else record.frame


def _frame(mesh: Mesh, record) -> tuple[np.ndarray, bool]:
    """(Rᵀ, mirrored) of a render prim (:class:`RenderMesh`)."""
    if record_frame(record) != "object":
        return np.eye(3), False
    linear = np.asarray(mesh.local_to_world, dtype=np.float64)[:3, :3]
    return prim_frame(linear)[0].T.copy(), bool(np.linalg.det(linear) < 0)


def _texture_fingerprint(t) -> tuple | None:
    return None if t is None else (t.file, t.st_primvar, t.wrap_s, t.wrap_t, t.scale.tolist(), t.bias.tolist(),
                                   t.source_color_space, t.output, np.asarray(t.fallback, float), repr(t.st_transform))


def _material_fingerprint(mat: Material) -> str:
    """Every input the renderer draws and the tracer cuts with (a change re-syncs materials; a sequence
    carries judgements only while every fingerprint is the last frame's)."""
    textures = sorted((k, _texture_fingerprint(t)) for k, t in (getattr(mat, "textures", None) or {}).items())
    return digest(mat.path, np.asarray(mat.diffuse_color, float), _texture_fingerprint(mat.diffuse_texture),
                   mat.roughness, mat.metallic, mat.ior, mat.use_specular_workflow,
                   np.asarray(mat.specular_color, float), mat.opacity, textures,
                   np.asarray(getattr(mat, "emissive_color", np.zeros(3)), float),
                   float(getattr(mat, "opacity_threshold", 0.0)), getattr(mat, "opacity_mode", "transparent"),
                   getattr(mat, "color_primvar", None), getattr(mat, "source", None),
                   *((float(mat.clearcoat), float(mat.clearcoat_roughness)) if getattr(mat, "clearcoat", 0.0) else ()))


def _dome_fingerprint(dome: DomeLight) -> str:
    return digest(dome.path, np.asarray(dome.scale, float), np.asarray(dome.to_world, float),
                   dome.texture_file, None if dome.image is None else dome.image)


def _lights_fingerprint(lights: LightSet) -> str:
    """Every light of the set: the domes' fingerprints, the suns' direction, angle, normalize and scale."""
    return digest(*[digest(_dome_fingerprint(light), _specular(light)) if light.kind == "dome" else _area_fingerprint(light)
                    if light.kind == "area" else
                    digest(light.path, np.asarray(light.direction, float), light.angle_deg, light.normalize,
                           np.asarray(light.scale, float), _specular(light)) for light in lights.lights])


def _specular(light):
    inputs = getattr(light, "inputs", None)
    return None if inputs is None else np.asarray(inputs.specular_scale, float)


def _area_fingerprint(light) -> str:
    return digest(light.path, light.shape, np.asarray(light.to_world, float), light.radius, light.width,
                  light.height, light.length, light.triangles, light.two_sided, light.normalize,
                  np.asarray(light.scale, float), _specular(light))


def _camera_fingerprint(cam: Camera) -> str:
    return digest(cam.path, np.asarray(cam.camera_to_world, float), cam.projection, cam.focal_length,
                   cam.horizontal_aperture, cam.vertical_aperture, cam.horizontal_aperture_offset,
                   cam.vertical_aperture_offset, tuple(cam.clipping_range))


class SceneIndex:
    """Stage → :class:`RenderScene`, with change tracking (see the module docs).

    Parameters
    ----------
    stage : Usd.Stage
    camera_path : str, optional
        Camera to render through; None picks as :func:`choose_camera`.
    aspect : float, optional
        Image aspect, for a framing camera.
    report : Reporter, optional
        Receives the reader's warnings.
    """

    def __init__(self, stage, camera_path: str | None = None, aspect: float | None = None,
                 report: Reporter | None = None) -> None:
        self.stage = stage
        self.camera_path = camera_path
        self.aspect = aspect
        self.report = ensure(report)
        self.current: RenderScene | None = None
        self._time_varying: list[str] = []
        self._touched: set[str] = set()
        self._resynced = False
        self._index = None                  # (geometry digest, OcclusionIndex) of the last sync that judged
        self._shapes: dict = {}             # path → (its arrays, their digest) of the last sync (_shape_digest)
        self._scene: Scene | None = None    # what the last full read read (a camera move re-reads its cameras)
        self._listener = Tf.Notice.Register(Usd.Notice.ObjectsChanged, self._on_objects_changed, stage)

    # ------------------------------------------------------------- notices

    def _on_objects_changed(self, notice, sender) -> None:
        for path in notice.GetResyncedPaths():
            self._touched.add(str(path.GetPrimPath()))
            self._resynced = True
        for path in notice.GetChangedInfoOnlyPaths():
            self._touched.add(str(path.GetPrimPath()))

    def close(self) -> None:
        """Stop listening to the stage."""
        if self._listener is not None:
            self._listener.Revoke()
            self._listener = None

    # ------------------------------------------------------------- syncing

    def _record_time_varying(self) -> None:
        varying = []     # undefined prims too: a PointInstancer's prototypes may live under an ``over``
        for prim in Usd.PrimRange.Stage(self.stage, Usd.TraverseInstanceProxies(Usd.PrimIsActive & Usd.PrimIsLoaded)):
            if any(attr.ValueMightBeTimeVarying() for attr in prim.GetAttributes()):
                varying.append(str(prim.GetPath()))
        self._time_varying = varying

    def sync(self, time: float | None) -> tuple[RenderScene, DirtySet]:
        """Bring the render prims to ``time``; return them and what changed.

        Parameters
        ----------
        time : float or None
            Time code; None is the stage's default time.
        """
        first = self.current is None
        touched = set(self._touched)
        carry = not first and not touched and not self._resynced     # only the time moved: carry judgements
        if not first and time != self.current.time:
            touched.update(self._time_varying)
        if not first and not touched:
            return self.current, DirtySet()
        self._touched.clear()
        if not first and not self._resynced and self._cameras_only(touched):
            new = self._move_cameras(time)
        else:
            if first or self._resynced:
                self._record_time_varying()
                self._resynced = False
            reuse = ({m.path: m.mesh for m in self.current.meshes}, set(self._time_varying)) if carry else None
            self._scene = read_scene(self.stage, time=time, report=self.report, reuse=reuse)
            new = self._build(self._scene, time, carry)
        dirty = self._diff(self.current, new)
        self.current = new
        return new, dirty

    def _cameras_only(self, touched: set[str]) -> bool:
        """Whether every touched prim is a camera with nothing but cameras under it (a camera move)."""
        for path in touched:
            prim = self.stage.GetPrimAtPath(path)
            if not prim or not all(p.IsA(UsdGeom.Camera) for p in
                                   Usd.PrimRange(prim, Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate))):
                return False
        return True

    def _move_cameras(self, time: float | None) -> RenderScene:
        """The current scene with its cameras read at ``time`` (nothing else moved: no mesh is re-read or
        re-hashed, and freshness, which no camera is an input of, is the current scene's)."""
        tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
        xcache = UsdGeom.XformCache(tc)
        cameras = [read_camera(self.stage.GetPrimAtPath(c.path), tc, xcache) for c in self._scene.cameras]
        self._scene = dataclasses.replace(self._scene, cameras=cameras, time=time)
        camera = choose_camera(self.stage, self._scene, self.camera_path, self.aspect)
        return dataclasses.replace(self.current, camera=camera, camera_fingerprint=_camera_fingerprint(camera),
                                   time=time)

    def _shape_digest(self, mesh, last: dict) -> str:
        """The digest of ``mesh``'s points, topology and normals, kept from the last sync while the read hands
        back the same arrays (a sequence's unchanged meshes, ``read_scene``'s ``reuse``): a frame hashes
        what moved, not every mesh's points again."""
        arrays = (mesh.points, mesh.face_vertex_indices, mesh.triangles, mesh.normals)
        kept = last.get(mesh.path)
        if kept is None or any(a is not b for a, b in zip(kept[0], arrays)):
            kept = (arrays, digest(*arrays))
        self._shapes[mesh.path] = kept
        return kept[1]

    def _build(self, scene: Scene, time: float | None, carry: bool = False) -> RenderScene:
        # Freshness is judged by the one rule of prtusd.store.provenance, on the scene just read; the
        # occlusion index is kept while the geometry is the same (a light or camera change re-hashes nothing).
        # From frame to frame (only the time moved) a judgement the changed meshes cannot affect is carried
        # over (prtusd.store.sequence): a sequence hashes its time-varying prims, not the whole stage.
        old = self.current
        changed = None
        if carry and old is not None and [m.path for m in old.meshes] == [m.path for m in scene.meshes] and \
                old.material_fingerprints == [_material_fingerprint(m) for m in scene.materials]:
            changed = {m.path for m, o in zip(scene.meshes, old.meshes) if not same_geometry(m, o.mesh)}
        inputs = StageInputs(self.stage, scenes={time: scene}, previous=old.inputs if changed is not None else None,
                             changed=changed, remember=True)
        records, by_prim = [], {}
        for m in scene.meshes:     # a PointInstancer's instances share their prototype mesh's record
            prim_path = m.source or m.path
            if prim_path not in by_prim:
                prim = self.stage.GetPrimAtPath(prim_path)
                by_prim[prim_path] = schema.read_transfer(prim) if prim else None
            records.append(by_prim[prim_path])
        if any(r is not None for r in records):
            cut = [i for i, m in enumerate(scene.materials) if m.cutout or m.translucent]   # the index holds cutouts
            shapes, self._shapes = self._shapes, {}
            geometry = digest(*[part for m in scene.meshes
                                for part in (m.path, self._shape_digest(m, shapes), m.face_material,
                                             m.primvars if np.isin(m.face_material, cut).any() else None)],
                              *[_material_fingerprint(m) for m in scene.materials])
            if self._index is not None and self._index[0] == geometry:
                inputs.use_index(time, self._index[1])
        meshes = []
        for i, (mesh, record) in enumerate(zip(scene.meshes, records)):
            uv = None
            stale = False
            analytic = record is not None and record.analytic
            to_prim, mirrored = _frame(mesh, record)
            if record is not None:
                stale = inputs.transfer(mesh.source or mesh.path, record, time).state == "stale"
            if analytic:
                record = None   # no texture to sample: shaded as unbaked, without the fallback warning
            elif record is not None:
                uv = mesh.primvars.get(record.uv_primvar)
                if uv is None or uv.ndim != 2 or uv.shape[1] < 2:
                    self.report.warn(f"{mesh.path} names transfer UV primvar {record.uv_primvar!r}, which it "
                                     "does not have; shading it without its transfer texture.")
                    record, uv = None, None
                else:
                    uv = np.ascontiguousarray(uv[:, :2], dtype=np.float32)
            meshes.append(RenderMesh(prim_id=i, mesh=mesh, transfer=record, transfer_uv=uv, stale=stale,
                                     fingerprint=_mesh_fingerprint(mesh, record, uv, to_prim), analytic=analytic,
                                     to_prim=to_prim, mirrored=mirrored))
        if any(r is not None for r in records) and inputs.built_index(time) is not None:
            self._index = (geometry, inputs.built_index(time))       # built only where a judgement needed it
        camera = choose_camera(self.stage, scene, self.camera_path, self.aspect)
        return RenderScene(meshes=meshes, materials=scene.materials, dome=scene.dome, camera=camera,
                           up_axis=scene.up_axis, bounds=scene.bounds(), time=time,
                           material_fingerprints=[_material_fingerprint(m) for m in scene.materials],
                           dome_fingerprint=_lights_fingerprint(scene.lights), lights=scene.lights,
                           camera_fingerprint=_camera_fingerprint(camera), inputs=inputs, judged_at=time)

    @staticmethod
    def _diff(old: RenderScene | None, new: RenderScene) -> DirtySet:
        if old is None:
            return DirtySet(meshes=set(range(len(new.meshes))), all_meshes=True, materials=True,
                            light=True, camera=True)
        dirty = DirtySet()
        if [m.path for m in old.meshes] != [m.path for m in new.meshes]:
            dirty.all_meshes = True
            dirty.meshes = set(range(len(new.meshes)))
        else:
            dirty.meshes = {m.prim_id for m, o in zip(new.meshes, old.meshes) if m.fingerprint != o.fingerprint}
        dirty.materials = old.material_fingerprints != new.material_fingerprints
        dirty.light = old.dome_fingerprint != new.dome_fingerprint
        dirty.camera = old.camera_fingerprint != new.camera_fingerprint
        return dirty
