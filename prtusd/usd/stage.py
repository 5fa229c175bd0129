"""USD stage → plain scene data: the :class:`Scene` of meshes, materials, the dome and cameras.

The reading door of :mod:`prtusd.usd` (:mod:`prtusd.usd.schema` and
:mod:`prtusd.usd.overlay` write). :func:`read_scene` is the entry point: it
traverses the stage once, classifies each prim, and assembles what the
modules of each concern read: meshes :mod:`prtusd.usd.mesh`
(:class:`~prtusd.usd.mesh.Mesh`), materials and their bindings
:mod:`prtusd.usd.material` (:class:`~prtusd.usd.material.Material`), the
DomeLight :mod:`prtusd.usd.light` (:class:`~prtusd.usd.light.DomeLight`),
cameras :mod:`prtusd.usd.camera` (:class:`~prtusd.usd.camera.Camera`).
:func:`open_stage` opens a file with every payload loaded, or raises a clear
error.

Contract (the dataclasses of those modules are what every later layer consumes):

- Renderable meshes: every ``UsdGeomMesh`` whose computed visibility is not
  ``invisible`` and whose computed purpose is ``default`` or ``render``,
  traversed with ``Usd.TraverseInstanceProxies`` (each placement of an
  instanceable prim is its own :class:`Mesh`, path through the instance
  proxy, ``instance_root`` set) on a stage opened with every payload loaded.
  ``UsdGeomPointInstancer`` instances are meshes of their own, one per
  instance and prototype mesh, named by :func:`prtusd.usd.instancer.instance_path`
  with ``Mesh.source`` the prototype mesh (:mod:`prtusd.usd.instancer`); the
  instancer's children are not read as plain prims. Implicit gprims
  (Sphere, Cube, …) and UsdLux lights other than the ones below are
  warned about once each and ignored.
- Skinned meshes (``UsdSkelBindingAPI`` with a bound Skeleton) are posed at
  the scene's time code by UsdSkel, in skeleton space placed by the
  Skeleton's world transform (:mod:`prtusd.usd.skel`), or refused with one
  line; never read at rest.
- All geometry is in **world space** at the scene's time code, float64.
  ``time=None`` reads ``Usd.TimeCode.Default()`` and records
  ``Scene.time = None``.
- Matrices are numpy **column-vector** matrices: ``p_world = M @ [p, 1]``
  (``Mesh.local_to_world``, ``Camera.camera_to_world``). USD's
  ``GfMatrix4d`` is row-vector, i.e. the transpose (:mod:`prtusd.usd.xform`).
- Meshes (:func:`prtusd.usd.mesh.read_raw_mesh`, then
  :func:`prtusd.usd.mesh.finish_mesh` once the scene's size is known).
  A mesh keeps USD's face-vertex *corners*: ``face_vertex_indices[c]`` is the
  point of corner ``c``. Triangles index corners, not points (n-gons are
  fan-triangulated over their corners: ``(c0, c_i, c_i+1)``), so
  faceVarying data stays addressable and every corner has exactly one UV.
- ``triangles`` are wound so that ``cross(p1 - p0, p2 - p0)`` points to the
  front side in world space (``orientation = leftHanded`` and mirroring
  transforms, negative determinant, already accounted for).
- ``normals`` are unit, per corner, world space (inverse-transpose of the
  local-to-world matrix). Authored ``primvars:normals`` (or ``normals``)
  win, any interpolation, indexed or not; otherwise they are computed from
  the world-space triangles: faceted for ``subdivisionScheme = "none"``,
  smooth (each face's area vector summed at its points) for every subdivision scheme. Subdivision
  surfaces are **not refined**: they are read (and baked) on their control
  cage with smooth normals, and a warning says so once per mesh.
- ``primvars`` holds every 2-component float primvar (``texCoord2f[]``,
  ``float2[]``, their double/half twins) expanded to corners, ``(C, 2)``
  float32, keyed by name without ``primvars:``.
- Zero-area faces (area below ``ZERO_AREA_REL · size²``, ``size`` the
  diagonal of the world box of every renderable mesh) are left out of
  ``triangles`` and counted in ``skipped_faces`` with a warning; so are
  zero-area fan triangles inside larger polygons (silently: the polygon's
  area is intact). A mesh with no face left is skipped with a warning.
- Materials: ``face_material[f]`` indexes ``Scene.materials``. Bindings come
  from ``UsdShadeMaterialBindingAPI.ComputeBoundMaterial`` (purpose
  ``full``, falling back to all-purpose) on the mesh and on its
  ``materialBind`` GeomSubsets (elementType ``face``). Without a bound
  material, a mesh with ``primvars:displayColor`` gets one ``displayColor``
  material whose colour is the **mean over corners** of the (expanded)
  displayColor; otherwise the shared 0.18 grey ``default``. Materials are
  deduplicated by prim path (displayColor ones by colour)
  (:class:`prtusd.usd.material.MaterialBindings`).
- The lights: every visible DomeLight (or ``DomeLight_1``),
  DistantLight, Sphere/Disk/Rect/CylinderLight and mesh light (``MeshLightAPI``:
  its geometry is a mesh too), read into ``Scene.lights`` (:class:`prtusd.usd.lights.LightSet`,
  :func:`prtusd.usd.lights.read_lights`); they add up. Without any light the
  default environment, a constant white dome of radiance 1 (a warning says
  so). ``Scene.dome`` is the set's first dome (the background; a black
  constant dome when the stage has only suns). ``Scene.primary_camera`` is the root layer's
  ``customLayerData["primaryCamera"]`` when it names a camera.
- Warnings go to ``report.warn`` and into ``Scene.warnings``, each distinct
  message once; the module never prints. Bad input raises
  :class:`~prtusd.core.errors.PrtError` with one sentence naming the path.

Latlong convention (UsdLux DomeLight = OpenEXR latitude-longitude map; the
mapping's one home is :mod:`prtusd.shmath.latlong`, the light's frame
:class:`prtusd.usd.light.DomeLight`): in the light frame, pixel column ``u ∈ [0, 1)`` has
longitude ``φ = π(1 − 2u)`` and row ``v ∈ [0, 1]`` (top = 0) latitude
``θ = π(½ − v)``; the direction is ``(cos θ sin φ, sin θ, cos θ cos φ)``.
So the image centre looks toward +Z, ``u = 0.25`` toward +X, the top row
toward +Y. This agrees with the UsdLux DomeLight documentation (which quotes
OpenEXR: pixel (min x, min y) has latitude +π/2 and longitude +π; latitude 0,
longitude 0 is +Z; longitude +π/2 is +X).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pxr import Tf, Usd, UsdGeom, UsdLux

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.usd import assets
from prtusd.usd.camera import Camera, read_camera
from prtusd.usd.instancer import finish_instance, read_instancer
from prtusd.usd.light import DomeLight
from prtusd.usd.arealights import SHAPES as AREA_SHAPES
from prtusd.usd.lights import LightSet, read_lights
from prtusd.usd.material import Material, MaterialBindings
from prtusd.usd.mesh import ZERO_AREA_REL, Mesh, RawMesh, finish_mesh, kept_raw, read_raw_mesh
from prtusd.usd.skel import SkelPoser, is_skinned


@dataclass
class Scene:
    stage_path: str
    meshes: list[Mesh]
    materials: list[Material]
    dome: DomeLight
    cameras: list[Camera]
    up_axis: str = "Y"
    meters_per_unit: float = 0.01
    time: float | None = None      # None: the stage's default time
    warnings: list[str] = field(default_factory=list)
    #: root layer ``customLayerData["primaryCamera"]`` when it names a camera, else None
    primary_camera: str | None = None
    #: every light (:class:`prtusd.usd.lights.LightSet`); None: the set of ``dome`` alone
    lights: LightSet | None = None

    def __post_init__(self) -> None:
        if self.lights is None:
            self.lights = LightSet.of(self.dome)

    def bounds(self) -> np.ndarray:
        """(2, 3) world-space box of every mesh point."""
        pts = np.concatenate([m.points for m in self.meshes]) if self.meshes else np.zeros((1, 3))
        return np.stack([pts.min(0), pts.max(0)])

    def size(self) -> float:
        """Diagonal of :meth:`bounds`, the length every epsilon is relative to."""
        lo, hi = self.bounds()
        d = float(np.linalg.norm(hi - lo))
        return d if d > 0 else 1.0


# --------------------------------------------------------------------------
# opening


def _tf_reason(exc: Exception) -> str:
    """The first quoted message of a Tf error, else its first non-empty line."""
    text = str(exc)
    found = re.findall(r": '(.*)'\s*$", text, flags=re.MULTILINE)
    if found:
        return found[0]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def open_stage(path: str | os.PathLike):
    """Open a stage (payloads loaded); PrtError for a missing or unparsable file.

    ``path`` is a file (``.usda``, ``.usdc``, ``.usd``, a ``.usdz`` package) or
    anything else USD's asset resolver resolves (:mod:`prtusd.usd.assets`).
    """
    p = Path(path)
    if not p.exists() and not assets.exists(assets.resolve(os.fspath(path))):
        raise PrtError(f"stage file {p} does not exist.")
    if p.is_dir():
        raise PrtError(f"stage file {p} is a folder, not a USD layer.")
    try:
        stage = Usd.Stage.Open(os.fspath(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise PrtError(f"stage file {p} could not be read: {_tf_reason(exc)}.") from None
    if stage is None:
        raise PrtError(f"stage file {p} could not be read.")
    return stage


# --------------------------------------------------------------------------
# reading


class _Warnings:
    """Warnings to the reporter and the scene, each distinct message once."""

    def __init__(self, report: Reporter) -> None:
        self.report = report
        self.messages: list[str] = []

    def __call__(self, message: str) -> None:
        if message not in self.messages:
            self.messages.append(message)
            self.report.warn(message)


def read_scene(stage_or_path, time: float | None = None,
               report: Reporter | None = None, reuse: tuple[dict, set] | None = None) -> Scene:
    """Read a stage into a :class:`Scene` (see the module docstring).

    Parameters
    ----------
    stage_or_path : Usd.Stage or path-like
        A path is opened with :func:`open_stage`.
    time : float or None
        Time code; None reads the default time.
    report : Reporter or None
        Receives the warnings (also in ``Scene.warnings``).
    reuse : ({path: Mesh}, set of prim paths) or None
        A previous read of the same stage and the prims with time-varying attributes: a mesh that neither
        it nor an ancestor has, and that no skeleton poses, is that read's :class:`Mesh` (its material
        indices taken again), not read anew (a sequence reads what moves). Its zero-area faces are those of
        the previous read's scene size.

    Raises
    ------
    PrtError
        A missing or unparsable file; a mesh with NaN/Inf points, indices out
        of range or bad face counts; a DomeLight texture that is missing,
        unreadable or not latlong; a stage with no renderable mesh.
    """
    report = ensure(report)
    warn = _Warnings(report)
    stage = stage_or_path if isinstance(stage_or_path, Usd.Stage) else open_stage(stage_or_path)
    root = stage.GetRootLayer()
    stage_path = root.realPath or root.identifier
    tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
    xcache = UsdGeom.XformCache(tc)
    poser = SkelPoser()

    raws: list[RawMesh] = []
    domes, suns, areas = [], [], []
    mesh_light_prims: dict = {}
    cameras: list[Camera] = []
    it = iter(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    for prim in it:
        kind = _classify(prim)
        if kind is None:
            continue
        if kind in ("mesh", "meshlight"):
            old = _unchanged(prim, reuse)
            raw = kept_raw(prim, old) if old is not None else read_raw_mesh(prim, tc, xcache, warn, skel=poser)
            if raw is not None:
                raws.append(raw)
                if kind == "meshlight":
                    mesh_light_prims[raw.path] = prim
        elif kind in ("dome", "distant", "area"):
            if UsdGeom.Imageable(prim).ComputeVisibility(tc) != UsdGeom.Tokens.invisible:
                {"dome": domes, "distant": suns, "area": areas}[kind].append(prim)
        elif kind == "camera":
            cameras.append(read_camera(prim, tc, xcache))
        elif kind == "instancer":
            raws.extend(read_instancer(prim, tc, xcache, warn))
            it.PruneChildren()
        elif kind == "light":
            warn(f"{prim.GetTypeName() or 'light'} {prim.GetPath()} is not supported yet "
                 "(DomeLight, DistantLight, Sphere/Disk/Rect/CylinderLight and mesh lights are); ignored.")
        elif kind == "gprim":
            warn(f"UsdGeom{prim.GetTypeName()} {prim.GetPath()} is not a mesh and is not "
                 "supported yet; ignored.")

    if not raws:
        raise PrtError(f"stage {stage_path} has no renderable mesh (visible UsdGeomMesh "
                       "with purpose default or render).")
    all_pts = np.concatenate([r.points for r in raws])
    size = float(np.linalg.norm(all_pts.max(0) - all_pts.min(0))) or 1.0
    area_tol = ZERO_AREA_REL * size * size

    materials = MaterialBindings(tc, warn)
    meshes = []
    finished: dict = {}                 # PointInstancer templates, finished once each
    for raw in raws:
        if raw.kept is not None:        # the last read's mesh: its materials (and the primvars they read) again
            corner_face = np.repeat(np.arange(len(raw.counts)), raw.counts)
            face_material = materials.for_mesh(raw, corner_face)
            mesh = replace(raw.kept, face_material=face_material, primvars={
                **raw.kept.primvars, **materials.color_primvars(raw, corner_face, face_material)})
        else:
            mesh = (finish_instance(raw, finished, area_tol, materials, tc, warn) if raw.template is not None
                    else finish_mesh(raw, area_tol, materials, tc, warn))
        if mesh is not None:
            meshes.append(mesh)
    if not meshes:
        raise PrtError(f"stage {stage_path} has no renderable mesh left after skipping "
                       "zero-area faces.")

    up_axis = str(UsdGeom.GetStageUpAxis(stage))
    mesh_lights = [(mesh_light_prims[m.path], m) for m in meshes if m.path in mesh_light_prims]
    lights = read_lights(domes, suns, tc, xcache, up_axis, warn, areas, mesh_lights, meshes)
    world_up = np.eye(3)[1 if up_axis == "Y" else 2]
    for dome in lights.domes:
        if not dome.is_default and dome.pole_axis is None and float(dome.to_world[:, 1] @ world_up) < 0.5:
            warn(f"DomeLight {dome.path}'s top pole (+Y of its frame, as UsdLux specifies) is "
                 f"not near the stage's up axis {up_axis}; author xformOp:rotateX = 90 "
                 "(UsdLuxDomeLight.OrientToStageUpAxis) or use DomeLight_1 poleAxis if the sky "
                 "should be up.")
    if lights.is_default:
        warn(f"stage {stage_path} has no DomeLight; using the default environment, "
             "a constant white dome of radiance 1.")

    primary = root.customLayerData.get("primaryCamera")
    if primary is not None and str(primary) not in {c.path for c in cameras}:
        warn(f"primaryCamera {primary} in {stage_path} is not a camera on the stage; ignored.")
        primary = None

    return Scene(
        stage_path=stage_path, meshes=meshes, materials=materials.list, dome=lights.dome, lights=lights,
        cameras=cameras, up_axis=up_axis,
        meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
        time=None if time is None else float(time), warnings=warn.messages,
        primary_camera=None if primary is None else str(primary))


def _unchanged(prim, reuse) -> Mesh | None:
    """The previous read's mesh of ``prim`` when nothing time-varying can have changed it (``reuse``)."""
    if reuse is None:
        return None
    old = reuse[0].get(str(prim.GetPath()))
    if old is None or any(str(p) in reuse[1] for p in prim.GetPath().GetPrefixes()) or is_skinned(prim):
        return None
    return old


def _classify(prim) -> str | None:
    if prim.IsA(UsdGeom.Mesh):
        return "meshlight" if prim.HasAPI(UsdLux.LightAPI) else "mesh"
    if prim.IsA(UsdLux.DomeLight) or prim.IsA(UsdLux.DomeLight_1):
        return "dome"
    if prim.IsA(UsdLux.DistantLight):
        return "distant"
    if str(prim.GetTypeName()) in AREA_SHAPES:
        return "area"
    if prim.IsA(UsdGeom.Camera):
        return "camera"
    if prim.IsA(UsdGeom.PointInstancer):
        return "instancer"
    if prim.HasAPI(UsdLux.LightAPI) or prim.IsA(UsdLux.LightFilter):
        return "light"
    if prim.IsA(UsdGeom.Gprim):
        img = UsdGeom.Imageable(prim)
        if img.ComputeVisibility() != UsdGeom.Tokens.invisible and \
                img.ComputePurpose() in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render):
            return "gprim"
    return None
