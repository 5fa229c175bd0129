"""USD stage → plain scene data: meshes, materials, lights, cameras.

This module is the one door from USD into the pipeline (schema.py and
layer.py write; everything else reads plain arrays from here).

Contract (the dataclasses below are what every later stage consumes):

- All geometry is in **world space** at the scene's time code, float64.
- A mesh keeps USD's face-vertex *corners*: ``face_vertex_indices[c]`` is the
  point of corner ``c``. Triangles index corners, not points (n-gons are
  fan-triangulated over their corners), so faceVarying data stays
  addressable and every corner has exactly one UV.
- ``triangles`` are wound so that ``cross(p1 - p0, p2 - p0)`` points to the
  front side in world space (``orientation = leftHanded`` and mirroring
  transforms already accounted for).
- ``normals`` are unit, per corner, world space, on the front side.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
    """The parts of ``UsdPreviewSurface`` prtusd shades with."""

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
    local_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    instance_root: str | None = None  # instanceable prim above an instance proxy
    skipped_faces: int = 0         # zero-area faces left out of ``triangles``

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


@dataclass
class DomeLight:
    """A ``UsdLux.DomeLight`` (or the default environment).

    ``image`` is linear radiance in the light's latlong convention (row 0 is
    the top, +Y of the light frame; column centre looks toward +Z; u = 0.25
    toward +X), *without* ``scale``. ``to_world`` maps light-frame directions
    to world directions (the light's rotation, poleAxis and the stage's up
    axis folded in). ``None`` image means constant radiance ``scale``.
    """

    path: str | None
    image: np.ndarray | None       # (H, W, 3) float32 linear, unscaled
    scale: np.ndarray              # (3,) intensity · 2^exposure · color · blackbody
    to_world: np.ndarray = field(default_factory=lambda: np.eye(3))
    texture_file: str | None = None
    is_default: bool = False

    def directions_to_light(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) world directions → (N, 3) light-frame directions."""
        return np.asarray(dirs_world, dtype=np.float64) @ self.to_world


@dataclass
class Camera:
    path: str
    camera_to_world: np.ndarray    # (4, 4) float64, camera looks down its −Z, +Y up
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

    def bounds(self) -> np.ndarray:
        """(2, 3) world-space box of every mesh point."""
        pts = np.concatenate([m.points for m in self.meshes]) if self.meshes else np.zeros((1, 3))
        return np.stack([pts.min(0), pts.max(0)])

    def size(self) -> float:
        """Diagonal of :meth:`bounds`, the length every epsilon is relative to."""
        lo, hi = self.bounds()
        d = float(np.linalg.norm(hi - lo))
        return d if d > 0 else 1.0
