"""USD stage → plain scene data: meshes, materials, lights, cameras.

This module is the one door from USD into the pipeline (schema.py and
layer.py write; everything else reads plain arrays from here).
:func:`read_scene` is the entry point, :func:`open_stage` the way to open a
file with a clear error.

Contract (the dataclasses below are what every later stage consumes):

- Renderable meshes: every ``UsdGeomMesh`` whose computed visibility is not
  ``invisible`` and whose computed purpose is ``default`` or ``render``,
  traversed with ``Usd.TraverseInstanceProxies`` (each placement of an
  instanceable prim is its own :class:`Mesh`, path through the instance
  proxy, ``instance_root`` set) on a stage opened with every payload loaded.
  Implicit gprims (Sphere, Cube, …), ``UsdGeomPointInstancer`` (and its
  prototypes), and UsdLux lights other than DomeLight are warned about once
  each and ignored.
- All geometry is in **world space** at the scene's time code, float64.
  ``time=None`` reads ``Usd.TimeCode.Default()`` and records
  ``Scene.time = None``.
- Matrices are numpy **column-vector** matrices: ``p_world = M @ [p, 1]``
  (``Mesh.local_to_world``, ``Camera.camera_to_world``). USD's
  ``GfMatrix4d`` is row-vector, i.e. the transpose.
- A mesh keeps USD's face-vertex *corners*: ``face_vertex_indices[c]`` is the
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
  deduplicated by prim path (displayColor ones by colour).
- Warnings go to ``report.warn`` and into ``Scene.warnings``; the module
  never prints. Bad input raises :class:`~prtusd.errors.PrtError` with one
  sentence naming the path.

Latlong convention (UsdLux DomeLight = OpenEXR latitude-longitude map, see
:class:`DomeLight`): in the light frame, pixel column ``u ∈ [0, 1)`` has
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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PrtError
from .progress import Reporter, ensure

#: Faces with area below ``ZERO_AREA_REL · size²`` are zero-area.
ZERO_AREA_REL = 1e-12

#: Albedo of meshes with neither a bound material nor displayColor.
DEFAULT_GREY = 0.18

#: ``texture:format`` tokens read as latlong maps.
LATLONG_FORMATS = ("automatic", "latlong")

_UV_TYPES = {"texCoord2f[]", "float2[]", "texCoord2d[]", "double2[]", "texCoord2h[]", "half2[]"}


@dataclass
class UVTexture:
    """A ``UsdUVTexture`` connected to a material input."""

    file: str                      # resolved absolute path
    st_primvar: str = "st"         # primvar read by the UsdPrimvarReader feeding st
    wrap_s: str = "useMetadata"
    wrap_t: str = "useMetadata"
    scale: np.ndarray = field(default_factory=lambda: np.ones(4))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(4))
    source_color_space: str = "auto"  # auto | raw | sRGB
    output: str = "rgb"            # rgb | r | g | b | a
    fallback: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))


@dataclass
class Material:
    """The parts of ``UsdPreviewSurface`` prtusd shades with.

    Inputs are the authored constants (or the UsdPreviewSurface defaults).
    When ``diffuseColor`` is connected to a ``UsdUVTexture`` whose file
    resolves, ``diffuse_texture`` records it and ``diffuse_color`` holds the
    constant to use where the texture is unavailable: the texture's authored
    ``fallback`` rgb, else the value authored on ``diffuseColor`` itself,
    else 0.18. A missing file gives ``diffuse_texture=None``, that constant
    and a warning. Textures on other inputs are warned about and ignored.
    """

    path: str | None               # material prim path; None for fallbacks
    diffuse_color: np.ndarray = field(default_factory=lambda: np.full(3, 0.18))
    diffuse_texture: UVTexture | None = None
    roughness: float = 0.5
    metallic: float = 0.0
    ior: float = 1.5
    use_specular_workflow: bool = False
    specular_color: np.ndarray = field(default_factory=lambda: np.zeros(3))
    opacity: float = 1.0
    source: str = "UsdPreviewSurface"  # UsdPreviewSurface | displayColor | default


@dataclass
class Mesh:
    """One renderable mesh (or one placement of an instanced mesh)."""

    path: str                      # composed prim path (instance proxies included)
    points: np.ndarray             # (P, 3) float64 world-space points
    face_vertex_counts: np.ndarray  # (F,) int32
    face_vertex_indices: np.ndarray  # (C,) int32 point of each corner
    triangles: np.ndarray          # (T, 3) int32 corner indices, front-facing winding
    tri_face: np.ndarray           # (T,) int32 source face of each triangle
    normals: np.ndarray            # (C, 3) float32 unit world-space corner normals
    face_material: np.ndarray      # (F,) int32 index into Scene.materials
    primvars: dict[str, np.ndarray] = field(default_factory=dict)  # name → (C, d) per corner
    double_sided: bool = False
    subdivision_scheme: str = "catmullClark"
    local_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))  # column-vector
    instance_root: str | None = None  # nearest instanceable ancestor of an instance proxy
    skipped_faces: int = 0         # zero-area faces left out of ``triangles``
    #: every instance above an instance proxy, outermost first (nested instancing);
    #: an overlay must turn ``instanceable`` off on all of them to author on the mesh
    instance_roots: tuple[str, ...] = ()
    normals_source: str = "computed"  # authored | computed

    @property
    def corner_points(self) -> np.ndarray:
        """(C, 3) float64 world position of every corner."""
        return self.points[self.face_vertex_indices]

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    def triangle_positions(self) -> np.ndarray:
        """(T, 3, 3) float64 world positions of each triangle's corners."""
        return self.corner_points[self.triangles]


def latlong_directions(height: int, width: int) -> np.ndarray:
    """Light-frame directions of latlong texel centres.

    Returns
    -------
    (height, width, 3) float64 unit vectors; ``[0, width // 2]`` is near
    +Y (top row), ``[height // 2, width // 2]`` near +Z, column ``width/4``
    toward +X (module docstring: the UsdLux / OpenEXR convention).
    """
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    lon = np.pi * (1.0 - 2.0 * u)[None, :]
    lat = np.pi * (0.5 - v)[:, None]
    cl = np.cos(lat)
    return np.stack(np.broadcast_arrays(cl * np.sin(lon), np.sin(lat), cl * np.cos(lon)), -1)


def latlong_solid_angles(height: int, width: int) -> np.ndarray:
    """(height, 1) float64 exact solid angle of one texel in each row (sum 4π)."""
    edges = np.pi * (0.5 - np.arange(height + 1) / height)
    return (2.0 * np.pi / width) * (np.sin(edges[:-1]) - np.sin(edges[1:]))[:, None]


def latlong_uv(dirs: np.ndarray) -> np.ndarray:
    """(N, 3) light-frame directions → (N, 2) ``(u, v)`` in [0, 1], v = 0 at the top."""
    d = np.asarray(dirs, np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    lon = np.arctan2(d[..., 0], d[..., 2])
    lat = np.arcsin(np.clip(d[..., 1], -1.0, 1.0))
    return np.stack([(np.pi - lon) / (2 * np.pi), 0.5 - lat / np.pi], -1)


@dataclass
class DomeLight:
    """A ``UsdLux.DomeLight`` (or the default environment).

    ``image`` is linear radiance in the light's latlong convention (row 0 is
    the top, +Y of the light frame; column centre looks toward +Z; u = 0.25
    toward +X; :func:`latlong_directions`), *without* ``scale``.
    ``to_world`` (3, 3) maps light-frame directions to world directions
    (``d_world = to_world @ d_light``): the light prim's world rotation
    (scale and shear removed by polar decomposition; a mirroring transform
    stays a reflection) times the ``DomeLight_1.poleAxis`` rotation:

    - plain ``DomeLight``: none; its top pole is the light frame's +Y, and a
      Z-up stage is expected to author ``xformOp:rotateX = 90``
      (``OrientToStageUpAxis``), which the light's transform carries;
    - ``DomeLight_1`` ``poleAxis = "Y"``: none; ``"Z"``: ``Rx(+90°)``, i.e.
      light +Y (top row) → world +Z and light +Z (image centre) → world −Y,
      light +X stays +X (the rotation ``OrientToStageUpAxis`` authors);
      ``"scene"``: as ``"Y"`` or ``"Z"`` after the stage's ``upAxis``.
      The pole rotation applies to the dome only (before its xform).

    ``image=None`` means constant radiance ``scale``. ``scale`` is
    ``intensity · 2^exposure · color`` times ``UsdLuxBlackbodyTemperatureAsRgb
    (colorTemperature)`` when ``enableColorTemperature`` is on.

    The **default environment** (a stage without a visible DomeLight) is a
    constant white dome of radiance 1 (``path=None``, ``image=None``,
    ``scale=(1, 1, 1)``, ``is_default=True``): an unoccluded surface of
    albedo ρ then renders ρ, the easiest image to reason about.
    """

    path: str | None
    image: np.ndarray | None       # (H, W, 3) float32 linear, unscaled
    scale: np.ndarray              # (3,) intensity · 2^exposure · color · blackbody
    to_world: np.ndarray = field(default_factory=lambda: np.eye(3))
    texture_file: str | None = None
    is_default: bool = False
    pole_axis: str | None = None   # DomeLight_1's token as authored; None for DomeLight

    def directions_to_light(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) world directions → (N, 3) light-frame directions."""
        return np.asarray(dirs_world, dtype=np.float64) @ self.to_world

    def radiance(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) world directions → (N, 3) scaled radiance, nearest texel."""
        dirs_world = np.asarray(dirs_world, np.float64)
        if self.image is None:
            return np.broadcast_to(self.scale, dirs_world.shape).astype(np.float64)
        h, w = self.image.shape[:2]
        uv = latlong_uv(self.directions_to_light(dirs_world))
        col = np.floor(uv[..., 0] * w).astype(np.int64) % w
        row = np.clip(np.floor(uv[..., 1] * h).astype(np.int64), 0, h - 1)
        return self.image[row, col].astype(np.float64) * self.scale


@dataclass
class Camera:
    """A ``UsdGeomCamera``: lengths as authored (tenths of a scene unit, "mm")."""

    path: str
    camera_to_world: np.ndarray    # (4, 4) float64 column-vector, camera looks down its −Z, +Y up
    projection: str = "perspective"  # perspective | orthographic
    focal_length: float = 50.0
    horizontal_aperture: float = 20.955
    vertical_aperture: float = 15.2908
    horizontal_aperture_offset: float = 0.0
    vertical_aperture_offset: float = 0.0
    clipping_range: tuple[float, float] = (1.0, 1.0e6)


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
    """Open a stage (payloads loaded); PrtError for a missing or unparsable file."""
    from pxr import Tf, Usd

    p = Path(path)
    if not p.exists():
        raise PrtError(f"stage file {p} does not exist.")
    if p.is_dir():
        raise PrtError(f"stage file {p} is a folder, not a USD layer.")
    try:
        stage = Usd.Stage.Open(str(p), Usd.Stage.LoadAll)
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


def _to_np_matrix(gf) -> np.ndarray:
    """GfMatrix4d (row-vector) → (4, 4) column-vector numpy matrix."""
    return np.array(gf, dtype=np.float64).T


def read_scene(stage_or_path, time: float | None = None,
               report: Reporter | None = None) -> Scene:
    """Read a stage into a :class:`Scene` (see the module docstring).

    Parameters
    ----------
    stage_or_path : Usd.Stage or path-like
        A path is opened with :func:`open_stage`.
    time : float or None
        Time code; None reads the default time.
    report : Reporter or None
        Receives the warnings (also in ``Scene.warnings``).

    Raises
    ------
    PrtError
        A missing or unparsable file; a mesh with NaN/Inf points, indices out
        of range or bad face counts; a DomeLight texture that is missing,
        unreadable or not latlong; a stage with no renderable mesh.
    """
    from pxr import Usd, UsdGeom

    report = ensure(report)
    warn = _Warnings(report)
    stage = stage_or_path if isinstance(stage_or_path, Usd.Stage) else open_stage(stage_or_path)
    root = stage.GetRootLayer()
    stage_path = root.realPath or root.identifier
    tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
    xcache = UsdGeom.XformCache(tc)

    raws: list[_RawMesh] = []
    domes = []
    cameras: list[Camera] = []
    it = iter(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    for prim in it:
        kind = _classify(prim)
        if kind is None:
            continue
        if kind == "meshlight":
            warn(f"the light emission of mesh {prim.GetPath()} is not supported yet; ignored "
                 "(its geometry is read).")
        if kind in ("mesh", "meshlight"):
            raw = _read_raw_mesh(prim, tc, xcache, warn)
            if raw is not None:
                raws.append(raw)
        elif kind == "dome":
            if UsdGeom.Imageable(prim).ComputeVisibility(tc) != UsdGeom.Tokens.invisible:
                domes.append(prim)
        elif kind == "camera":
            cameras.append(_read_camera(prim, tc, xcache))
        elif kind == "instancer":
            warn(f"UsdGeomPointInstancer {prim.GetPath()} is not supported yet; ignored.")
            it.PruneChildren()
        elif kind == "light":
            warn(f"{prim.GetTypeName() or 'light'} {prim.GetPath()} is not supported yet "
                 "(only DomeLight is); ignored.")
        elif kind == "gprim":
            warn(f"UsdGeom{prim.GetTypeName()} {prim.GetPath()} is not a mesh and is not "
                 "supported yet; ignored.")

    if not raws:
        raise PrtError(f"stage {stage_path} has no renderable mesh (visible UsdGeomMesh "
                       "with purpose default or render).")
    all_pts = np.concatenate([r.points for r in raws])
    size = float(np.linalg.norm(all_pts.max(0) - all_pts.min(0))) or 1.0
    area_tol = ZERO_AREA_REL * size * size

    materials = _MaterialTable(tc, warn)
    meshes = []
    for raw in raws:
        mesh = _finish_mesh(raw, area_tol, materials, tc, warn)
        if mesh is not None:
            meshes.append(mesh)
    if not meshes:
        raise PrtError(f"stage {stage_path} has no renderable mesh left after skipping "
                       "zero-area faces.")

    up_axis = str(UsdGeom.GetStageUpAxis(stage))
    if len(domes) > 1:
        warn(f"stage {stage_path} has {len(domes)} DomeLights; using the first, "
             f"{domes[0].GetPath()}.")
    if domes:
        dome = _read_dome(domes[0], tc, xcache, up_axis)
        world_up = np.eye(3)[1 if up_axis == "Y" else 2]
        if dome.pole_axis is None and float(dome.to_world[:, 1] @ world_up) < 0.5:
            warn(f"DomeLight {dome.path}'s top pole (+Y of its frame, as UsdLux specifies) is "
                 f"not near the stage's up axis {up_axis}; author xformOp:rotateX = 90 "
                 "(UsdLuxDomeLight.OrientToStageUpAxis) or use DomeLight_1 poleAxis if the sky "
                 "should be up.")
    else:
        warn(f"stage {stage_path} has no DomeLight; using the default environment, "
             "a constant white dome of radiance 1.")
        dome = DomeLight(path=None, image=None, scale=np.ones(3), is_default=True)

    primary = root.customLayerData.get("primaryCamera")
    if primary is not None and str(primary) not in {c.path for c in cameras}:
        warn(f"primaryCamera {primary} in {stage_path} is not a camera on the stage; ignored.")
        primary = None

    return Scene(
        stage_path=stage_path, meshes=meshes, materials=materials.list, dome=dome,
        cameras=cameras, up_axis=up_axis,
        meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
        time=None if time is None else float(time), warnings=warn.messages,
        primary_camera=None if primary is None else str(primary))


def _classify(prim) -> str | None:
    from pxr import UsdGeom, UsdLux

    if prim.IsA(UsdGeom.Mesh):
        return "meshlight" if prim.HasAPI(UsdLux.LightAPI) else "mesh"
    if prim.IsA(UsdLux.DomeLight) or prim.IsA(UsdLux.DomeLight_1):
        return "dome"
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


# -- meshes ------------------------------------------------------------------


@dataclass
class _RawMesh:
    prim: object
    path: str
    points: np.ndarray           # (P, 3) world
    counts: np.ndarray
    indices: np.ndarray
    linear: np.ndarray           # (3, 3) column-vector linear part of local_to_world
    local_to_world: np.ndarray
    flip: bool
    scheme: str
    double_sided: bool
    instance_roots: tuple[str, ...]


def _instance_roots(prim) -> tuple[str, ...]:
    roots = []
    p = prim.GetParent()
    while p and not p.IsPseudoRoot():
        if p.IsInstance():
            roots.append(str(p.GetPath()))
        p = p.GetParent()
    return tuple(reversed(roots))


def _read_raw_mesh(prim, tc, xcache, warn) -> _RawMesh | None:
    """Topology, validation and world points of a visible render mesh, or None."""
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh(prim)
    if mesh.ComputeVisibility(tc) == UsdGeom.Tokens.invisible:
        return None
    if mesh.ComputePurpose() not in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render):
        return None
    path = str(prim.GetPath())
    pts = mesh.GetPointsAttr().Get(tc)
    counts = mesh.GetFaceVertexCountsAttr().Get(tc)
    indices = mesh.GetFaceVertexIndicesAttr().Get(tc)
    if pts is None or len(pts) == 0 or counts is None or len(counts) == 0:
        warn(f"mesh {path} has no points or no faces; skipped.")
        return None
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices if indices is not None else [], dtype=np.int64)
    if not np.isfinite(pts).all():
        bad = int(np.flatnonzero(~np.isfinite(pts).all(1))[0])
        raise PrtError(f"mesh {path} has a NaN or infinite point (index {bad}).")
    if (counts < 3).any():
        f = int(np.flatnonzero(counts < 3)[0])
        raise PrtError(f"mesh {path} has a face with {int(counts[f])} vertices (face {f}); "
                       "every face needs at least 3.")
    if int(counts.sum()) != len(indices):
        raise PrtError(f"mesh {path} has faceVertexCounts summing to {int(counts.sum())} but "
                       f"{len(indices)} faceVertexIndices.")
    if len(indices) and (indices.min() < 0 or indices.max() >= len(pts)):
        bad = int(indices.max()) if indices.max() >= len(pts) else int(indices.min())
        raise PrtError(f"mesh {path} has faceVertexIndices out of range (index {bad}, "
                       f"{len(pts)} points).")
    m = _to_np_matrix(xcache.GetLocalToWorldTransform(prim))
    lin = m[:3, :3]
    world = pts @ lin.T + m[:3, 3]
    if not np.isfinite(world).all():
        raise PrtError(f"mesh {path} has a non-finite world transform.")
    left = mesh.GetOrientationAttr().Get(tc) == UsdGeom.Tokens.leftHanded
    flip = left != (np.linalg.det(lin) < 0)
    return _RawMesh(
        prim=prim, path=path, points=world, counts=counts, indices=indices, linear=lin,
        local_to_world=m, flip=bool(flip),
        scheme=str(mesh.GetSubdivisionSchemeAttr().Get(tc)),
        double_sided=bool(mesh.GetDoubleSidedAttr().Get(tc)),
        instance_roots=_instance_roots(prim) if prim.IsInstanceProxy() else ())


def _fan(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan triangulation over corners: ((T, 3) corner indices, (T,) face)."""
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = counts - 2
    tri_face = np.repeat(np.arange(len(counts)), ntri)
    first = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    k = np.arange(int(ntri.sum())) - np.repeat(first, ntri)
    c0 = starts[tri_face]
    return np.stack([c0, c0 + k + 1, c0 + k + 2], 1), tri_face


def _normal_matrix(linear: np.ndarray) -> np.ndarray:
    """(3, 3) inverse-transpose of ``linear`` up to a positive factor.

    The cofactor matrix times sign(det): defined for singular transforms too.
    """
    a, b, c = linear[:, 0], linear[:, 1], linear[:, 2]
    cof = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], 1)
    return cof if np.linalg.det(linear) >= 0 else -cof


def _unit(v: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = n[..., 0] > 0
    out = np.where(ok[..., None], v / np.where(n > 0, n, 1.0), 0.0)
    if fallback is not None:
        out[~ok] = fallback[~ok] if np.ndim(fallback) == out.ndim else fallback
    return out


def _expand(values: np.ndarray, interp: str, raw: _RawMesh, corner_face: np.ndarray,
            what: str, warn) -> np.ndarray | None:
    """Per-element primvar values → (C, d) per corner, or None (warned) on a size mismatch."""
    n_faces, n_corners, n_points = len(raw.counts), len(raw.indices), len(raw.points)
    need = {"constant": 1, "uniform": n_faces, "vertex": n_points, "varying": n_points,
            "faceVarying": n_corners}.get(interp)
    if need is None:
        warn(f"{what} of mesh {raw.path} has interpolation {interp!r}; ignored.")
        return None
    if len(values) < need or (interp != "constant" and len(values) != need):
        warn(f"{what} of mesh {raw.path} has {len(values)} values where {interp} "
             f"interpolation needs {need}; ignored.")
        return None
    if interp == "constant":
        return np.repeat(values[:1], n_corners, 0)
    if interp == "uniform":
        return values[corner_face]
    if interp in ("vertex", "varying"):
        return values[raw.indices]
    return values


def _primvar_values(pv, tc) -> np.ndarray | None:
    vals = pv.ComputeFlattened(tc)
    if vals is None:
        return None
    return np.asarray(vals, dtype=np.float64)


def _authored_normals(raw: _RawMesh, corner_face, tc, warn) -> np.ndarray | None:
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh(raw.prim)
    pv = UsdGeom.PrimvarsAPI(raw.prim).GetPrimvar("normals")
    if pv and pv.HasAuthoredValue():
        vals, interp, what = _primvar_values(pv, tc), pv.GetInterpolation(), "primvars:normals"
    else:
        attr = mesh.GetNormalsAttr()
        if not attr.HasAuthoredValue():
            return None
        vals, interp, what = attr.Get(tc), mesh.GetNormalsInterpolation(), "normals"
        vals = None if vals is None else np.asarray(vals, dtype=np.float64)
    if vals is None or len(vals) == 0:
        return None
    vals = vals.reshape(-1, 3)
    if not np.isfinite(vals).all():
        warn(f"{what} of mesh {raw.path} has NaN or infinite values; normals computed instead.")
        return None
    return _expand(vals, str(interp), raw, corner_face, what, warn)


def _finish_mesh(raw: _RawMesh, area_tol: float, materials: "_MaterialTable", tc,
                 warn) -> Mesh | None:
    from pxr import UsdGeom

    tri, tri_face = _fan(raw.counts)
    if raw.flip:
        tri = tri[:, [0, 2, 1]]
    corner_pts = raw.points[raw.indices]
    p0, p1, p2 = (corner_pts[tri[:, i]] for i in range(3))
    cross = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    n_faces = len(raw.counts)
    face_area = np.bincount(tri_face, weights=area, minlength=n_faces)
    keep = (area >= area_tol) & (face_area[tri_face] >= area_tol)
    skipped = int((face_area < area_tol).sum())
    if skipped:
        if skipped == n_faces:
            warn(f"mesh {raw.path} has only zero-area faces; skipped.")
            return None
        warn(f"{skipped} zero-area face(s) of mesh {raw.path} skipped.")
    tri, tri_face, cross = tri[keep], tri_face[keep], cross[keep]
    corner_face = np.repeat(np.arange(n_faces), raw.counts)

    # face area vectors (sum of the fan's cross products = 2·area·n), world space
    face_vec = np.stack([np.bincount(tri_face, weights=cross[:, i], minlength=n_faces)
                         for i in range(3)], 1)
    up = np.zeros(3)
    up[1] = 1.0
    face_n = _unit(face_vec, np.broadcast_to(up, face_vec.shape))
    corner_face_n = face_n[corner_face]

    normals = _authored_normals(raw, corner_face, tc, warn)
    source = "authored"
    if normals is not None:
        normals = _unit(normals @ _normal_matrix(raw.linear).T, corner_face_n)
    else:
        source = "computed"
        if raw.scheme == "none":
            normals = corner_face_n
        else:
            # smooth: each face's area vector added to each of its points
            corner_vec = face_vec[corner_face]
            point_n = np.stack([np.bincount(raw.indices, weights=corner_vec[:, a],
                                            minlength=len(raw.points)) for a in range(3)], 1)
            normals = _unit(point_n[raw.indices], corner_face_n)
    if raw.scheme != "none":
        warn(f"mesh {raw.path} has subdivisionScheme {raw.scheme!r}; it is baked on the cage "
             "(not refined) with smooth normals.")

    primvars = {}
    for pv in UsdGeom.PrimvarsAPI(raw.prim).GetPrimvarsWithValues():
        if str(pv.GetTypeName()) not in _UV_TYPES:
            continue
        name = str(pv.GetPrimvarName())
        vals = _primvar_values(pv, tc)
        if vals is None:
            continue
        exp = _expand(vals.reshape(-1, 2), str(pv.GetInterpolation()), raw, corner_face,
                      f"primvars:{name}", warn)
        if exp is not None:
            primvars[name] = exp.astype(np.float32)

    face_material = materials.for_mesh(raw, corner_face)
    return Mesh(
        path=raw.path, points=raw.points,
        face_vertex_counts=raw.counts.astype(np.int32),
        face_vertex_indices=raw.indices.astype(np.int32),
        triangles=tri.astype(np.int32), tri_face=tri_face.astype(np.int32),
        normals=normals.astype(np.float32), face_material=face_material,
        primvars=primvars, double_sided=raw.double_sided, subdivision_scheme=raw.scheme,
        local_to_world=raw.local_to_world,
        instance_root=raw.instance_roots[-1] if raw.instance_roots else None,
        instance_roots=raw.instance_roots, skipped_faces=skipped, normals_source=source)


# -- materials ---------------------------------------------------------------


class _MaterialTable:
    """Scene.materials, deduplicated, plus the per-face lookup."""

    def __init__(self, tc, warn) -> None:
        self.tc, self.warn = tc, warn
        self.list: list[Material] = []
        self._index: dict[object, int] = {}

    def _add(self, key, make) -> int:
        if key not in self._index:
            self._index[key] = len(self.list)
            self.list.append(make())
        return self._index[key]

    def _bound(self, prim) -> int | None:
        from pxr import UsdShade

        mat, _rel = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial(
            UsdShade.Tokens.full)
        if not mat:
            return None
        path = str(mat.GetPath())
        return self._add(path, lambda: _read_material(mat, self.tc, self.warn))

    def _fallback(self, raw: _RawMesh, corner_face) -> int:
        from pxr import UsdGeom

        pv = UsdGeom.PrimvarsAPI(raw.prim).FindPrimvarWithInheritance("displayColor")
        if pv and pv.HasValue():
            vals = _primvar_values(pv, self.tc)
            if vals is not None and len(vals):
                exp = _expand(vals.reshape(-1, 3), str(pv.GetInterpolation()), raw, corner_face,
                              "primvars:displayColor", self.warn)
                if exp is not None:
                    color = exp.mean(0)
                    key = ("displayColor", tuple(np.round(color, 6)))
                    return self._add(key, lambda: Material(
                        path=None, diffuse_color=color, source="displayColor"))
        return self._add(("default",), lambda: Material(
            path=None, diffuse_color=np.full(3, DEFAULT_GREY), source="default"))

    def for_mesh(self, raw: _RawMesh, corner_face) -> np.ndarray:
        """(F,) int32 material index per face: mesh binding, then subsets."""
        from pxr import UsdGeom, UsdShade

        n_faces = len(raw.counts)
        mesh_mat = self._bound(raw.prim)
        if mesh_mat is None:
            mesh_mat = self._fallback(raw, corner_face)
        out = np.full(n_faces, mesh_mat, dtype=np.int32)
        api = UsdShade.MaterialBindingAPI(raw.prim)
        for sub in api.GetMaterialBindSubsets():
            if sub.GetElementTypeAttr().Get() != UsdGeom.Tokens.face:
                continue
            idx = self._bound(sub.GetPrim())
            if idx is None:
                continue
            faces = np.asarray(sub.GetIndicesAttr().Get(self.tc) or [], dtype=np.int64)
            bad = (faces < 0) | (faces >= n_faces)
            if bad.any():
                self.warn(f"GeomSubset {sub.GetPath()} has face indices out of range; "
                          "those are ignored.")
                faces = faces[~bad]
            out[faces] = idx
        return out


def _value_source(inp):
    """(value, None) or (None, (shader, output name)) for a shader input."""
    from pxr import UsdShade

    attrs = inp.GetValueProducingAttributes()
    if not attrs:
        return inp.Get(), None
    a = attrs[0]
    if UsdShade.Output.IsOutput(a):
        return None, (UsdShade.Shader(a.GetPrim()), UsdShade.Output(a).GetBaseName())
    return a.Get(), None


def _read_material(mat, tc, warn) -> Material:
    """A UsdShadeMaterial's UsdPreviewSurface inputs."""
    from pxr import UsdShade

    path = str(mat.GetPath())
    out = Material(path=path)
    shader = mat.ComputeSurfaceSource()[0]
    if not shader or shader.GetShaderId() != "UsdPreviewSurface":
        warn(f"material {path} has no UsdPreviewSurface surface; shaded as 0.18 grey.")
        out.source = "default"
        return out

    def constant(name, default):
        inp = shader.GetInput(name)
        if not inp:
            return default
        value, src = _value_source(inp)
        if src is not None:
            warn(f"input {name} of material {path} is connected to {src[0].GetPath()}; "
                 "only constant values are supported there yet, using the fallback.")
            return default
        return default if value is None else value

    out.roughness = float(constant("roughness", 0.5))
    out.metallic = float(constant("metallic", 0.0))
    out.ior = float(constant("ior", 1.5))
    out.opacity = float(constant("opacity", 1.0))
    out.use_specular_workflow = bool(int(constant("useSpecularWorkflow", 0)))
    out.specular_color = np.array(constant("specularColor", (0.0, 0.0, 0.0)), dtype=np.float64)

    inp = shader.GetInput("diffuseColor")
    if not inp:
        return out
    value, src = _value_source(inp)
    if src is None:
        if value is not None:
            out.diffuse_color = np.array(value, dtype=np.float64)
        return out
    tex_shader, output = src
    own = inp.GetAttr().Get(tc)
    if tex_shader.GetShaderId() != "UsdUVTexture":
        warn(f"diffuseColor of material {path} is connected to a "
             f"{tex_shader.GetShaderId() or 'non-UsdUVTexture'} shader, not supported yet; "
             "using the constant.")
        if own is not None:
            out.diffuse_color = np.array(own, dtype=np.float64)
        return out
    tex = _read_uv_texture(tex_shader, output, tc)
    base = tex.fallback[:3] if tex_shader.GetInput("fallback") and \
        tex_shader.GetInput("fallback").GetAttr().HasAuthoredValue() else \
        (np.array(own, dtype=np.float64) if own is not None else np.full(3, DEFAULT_GREY))
    out.diffuse_color = np.array(base, dtype=np.float64)
    if tex.file:
        out.diffuse_texture = tex
    else:
        file_inp = tex_shader.GetInput("file")
        asset = file_inp.Get(tc) if file_inp else None
        shown = asset.path if asset is not None else ""
        warn(f"texture {shown or '(none)'} of material {path} ({tex_shader.GetPath()}) was not "
             f"found; using the constant diffuseColor {tuple(np.round(out.diffuse_color, 4))}.")
    return out


def _read_uv_texture(shader, output: str, tc) -> UVTexture:
    """A UsdUVTexture's inputs; ``file`` is '' when it does not resolve."""
    def get(name, default):
        inp = shader.GetInput(name)
        if not inp:
            return default
        value, src = _value_source(inp)
        return default if (src is not None or value is None) else value

    asset = get("file", None)
    resolved = ""
    if asset is not None and asset.resolvedPath and os.path.isfile(asset.resolvedPath):
        resolved = os.path.abspath(asset.resolvedPath)
    st_name = "st"
    st = shader.GetInput("st")
    if st:
        _v, src = _value_source(st)
        if src is not None and src[0].GetShaderId() and \
                src[0].GetShaderId().startswith("UsdPrimvarReader"):
            vn = src[0].GetInput("varname")
            if vn:
                v, _s = _value_source(vn)
                if v:
                    st_name = str(v)
    return UVTexture(
        file=resolved, st_primvar=st_name,
        wrap_s=str(get("wrapS", "useMetadata")), wrap_t=str(get("wrapT", "useMetadata")),
        scale=np.array(get("scale", (1.0, 1.0, 1.0, 1.0)), dtype=np.float64),
        bias=np.array(get("bias", (0.0, 0.0, 0.0, 0.0)), dtype=np.float64),
        source_color_space=str(get("sourceColorSpace", "auto")), output=str(output),
        fallback=np.array(get("fallback", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64))


# -- lights and cameras ------------------------------------------------------


def _rotation_part(linear: np.ndarray) -> np.ndarray:
    """Orthonormal factor of a (3, 3) matrix (polar decomposition by SVD)."""
    u, _s, vt = np.linalg.svd(linear)
    return u @ vt


#: DomeLight_1 poleAxis "Z": Rx(+90°) — light +Y → +Z, light +Z → −Y.
POLE_Z_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _read_dome(prim, tc, xcache, up_axis: str) -> DomeLight:
    from pxr import UsdLux

    path = str(prim.GetPath())
    light = UsdLux.LightAPI(prim)
    intensity = float(light.GetIntensityAttr().Get(tc))
    exposure = float(light.GetExposureAttr().Get(tc))
    color = np.array(light.GetColorAttr().Get(tc), dtype=np.float64)
    scale = intensity * 2.0 ** exposure * color
    if light.GetEnableColorTemperatureAttr().Get(tc):
        kelvin = float(light.GetColorTemperatureAttr().Get(tc))
        scale = scale * np.array(UsdLux.BlackbodyTemperatureAsRgb(kelvin), dtype=np.float64)

    pole = None
    R = _rotation_part(_to_np_matrix(xcache.GetLocalToWorldTransform(prim))[:3, :3])
    if prim.IsA(UsdLux.DomeLight_1):
        dl = UsdLux.DomeLight_1(prim)
        pole = str(dl.GetPoleAxisAttr().Get(tc))
        effective = up_axis if pole == "scene" else pole
        if effective == "Z":
            R = R @ POLE_Z_ROTATION
    else:
        dl = UsdLux.DomeLight(prim)

    fmt = str(dl.GetTextureFormatAttr().Get(tc))
    asset = dl.GetTextureFileAttr().Get(tc)
    image, file = None, None
    if asset is not None and asset.path:
        if fmt not in LATLONG_FORMATS:
            raise PrtError(f"DomeLight {path}: texture:format {fmt!r} is not supported yet "
                           "(only latlong).")
        resolved = asset.resolvedPath
        if not resolved or not os.path.isfile(resolved):
            raise PrtError(f"DomeLight {path}: texture {asset.path} was not found.")
        file = os.path.abspath(resolved)
        image = _read_latlong(file, path)
    return DomeLight(path=path, image=image, scale=scale, to_world=R, texture_file=file,
                     pole_axis=pole)


def _read_latlong(file: str, light_path: str) -> np.ndarray:
    """(H, W, 3) float32 linear radiance, row 0 = top; PrtError when unreadable."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(file)
    if inp is None:
        raise PrtError(f"DomeLight {light_path}: texture {file} could not be read "
                       f"({oiio.geterror().strip() or 'unknown format'}).")
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
    finally:
        inp.close()
    if pixels is None or spec.width < 2 or spec.height < 1:
        raise PrtError(f"DomeLight {light_path}: texture {file} could not be read.")
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    names = list(spec.channelnames)
    if all(c in names for c in "RGB"):
        rgb = pixels[..., [names.index(c) for c in "RGB"]]
    elif spec.nchannels >= 3:
        rgb = pixels[..., :3]
    else:
        rgb = np.repeat(pixels[..., :1], 3, axis=2)
    space = spec.get_string_attribute("oiio:ColorSpace", "").lower()
    if "srgb" in space and "lin" not in space:
        rgb = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    if not np.isfinite(rgb).all():
        raise PrtError(f"DomeLight {light_path}: texture {file} has NaN or infinite texels.")
    return np.ascontiguousarray(rgb, dtype=np.float32)


def _read_camera(prim, tc, xcache) -> Camera:
    from pxr import UsdGeom

    cam = UsdGeom.Camera(prim)
    near, far = cam.GetClippingRangeAttr().Get(tc)
    return Camera(
        path=str(prim.GetPath()),
        camera_to_world=_to_np_matrix(xcache.GetLocalToWorldTransform(prim)),
        projection=str(cam.GetProjectionAttr().Get(tc)),
        focal_length=float(cam.GetFocalLengthAttr().Get(tc)),
        horizontal_aperture=float(cam.GetHorizontalApertureAttr().Get(tc)),
        vertical_aperture=float(cam.GetVerticalApertureAttr().Get(tc)),
        horizontal_aperture_offset=float(cam.GetHorizontalApertureOffsetAttr().Get(tc)),
        vertical_aperture_offset=float(cam.GetVerticalApertureOffsetAttr().Get(tc)),
        clipping_range=(float(near), float(far)))


__all__ = [
    "Camera", "DomeLight", "Material", "Mesh", "Scene", "UVTexture",
    "DEFAULT_GREY", "ZERO_AREA_REL", "POLE_Z_ROTATION",
    "latlong_directions", "latlong_solid_angles", "latlong_uv",
    "open_stage", "read_scene",
]
