r"""Area lights: SphereLight, DiskLight, RectLight, CylinderLight and MeshLightAPI meshes, read once.

:func:`read_area` reads a visible Sphere/Disk/Rect/CylinderLight,
:func:`read_mesh_light` a mesh with ``MeshLightAPI`` (its triangles from the
scene's :class:`prtusd.usd.mesh.Mesh`), each into an :class:`AreaLight`
whose surface and SH live in :mod:`prtusd.shmath.arealight`. The inputs
every light has come from :mod:`prtusd.usd.luxinputs`.

- Sizes: ``radius`` (Sphere, Disk, Cylinder), ``width``/``height`` (Rect),
  ``length`` (Cylinder, along X), all in the light's frame; the light's
  transform (scale included) carries them into the world.
- Radiance: ``scale`` (``intensity·2^exposure·color·blackbody·diffuse``),
  divided by the world emitting area when ``normalize`` is on (UsdLux:
  normalize by the surface area, so the power does not change with the size).
- Rect and Disk emit along −Z only; a Sphere and a Cylinder's side outward;
  a mesh along its triangles' normals, both ways when ``doubleSided``.
- A RectLight's ``texture:file`` is warned about (the light is its constant
  colour); ``treatAsPoint``/``treatAsLine`` are warned about (the authored
  radius is kept).
- Shaping and IES (``UsdLuxShapingAPI``) are ignored, with a warning only
  where they change something (:func:`shaping_changes`): a cone narrower
  than the light's own emission (90° for one-sided Rect and Disk lights,
  180° for Sphere, Cylinder and mesh lights: the cone's fallback 90° halves
  those), a ``shaping:focus`` other than 0, an IES file.
- Mesh lights (:func:`is_mesh_light`) are counted once, as a light:
  ``light:materialSyncMode`` ``materialGlowTintsLight`` (MeshLightAPI's
  fallback) multiplies the colour by the bound UsdPreviewSurface's authored
  ``emissiveColor`` (a constant; none authored: no tint), ``independent``
  and ``noMaterialResponse`` use ``inputs:color`` alone. The materials never
  add such a mesh's ``emissiveColor`` again.

The per-prim approximation (docs/lights.md): a prim sees the light as its SH
at the prim's bounding-box centre. :func:`close_prims` finds where that
breaks: the prim's half-diagonal above :data:`CLOSE_RATIO` of the gap between
the light's bounding sphere and the prim's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pxr import Gf, UsdGeom, UsdLux, UsdShade

from prtusd.core.errors import PrtError
from prtusd.shmath.arealight import emitter_area, emitter_quadrature
from prtusd.usd.luxinputs import LightInputs, light_input_warnings, read_light_inputs
from prtusd.usd.xform import to_matrix

#: A prim is close to a light when its half-diagonal exceeds this fraction of the gap between them.
CLOSE_RATIO = 0.5

#: The light types :func:`read_area` reads, by shape.
SHAPES = {"SphereLight": "sphere", "DiskLight": "disk", "RectLight": "rect", "CylinderLight": "cylinder"}

#: The half-angle (degrees) a shape emits into about its −Z axis without shaping: what a cone must reach.
_OWN_CONE = {"sphere": 180.0, "cylinder": 180.0, "mesh": 180.0, "disk": 90.0, "rect": 90.0}


@dataclass
class AreaLight:
    """An area light (module docs); its geometry as :mod:`prtusd.shmath.arealight` reads it."""

    path: str
    shape: str
    to_world: np.ndarray                 # (4, 4) column-vector light → world
    scale: np.ndarray                    # (3,) intensity · 2^exposure · color · blackbody · diffuse
    normalize: bool = False
    radius: float = 0.5
    width: float = 1.0
    height: float = 1.0
    length: float = 1.0
    triangles: np.ndarray | None = None  # mesh lights: (T, 3, 3) world corners
    two_sided: bool = False
    inputs: LightInputs | None = field(default=None, repr=False)
    close_prims: list = field(default_factory=list)   # [(prim path, ratio)] where the approximation breaks
    kind = "area"

    @property
    def area(self) -> float:
        """The world emitting area."""
        return emitter_area(self)

    def radiance(self) -> np.ndarray:
        """(3,) the surface's radiance: ``scale``, or ``scale / area`` with ``normalize``."""
        s = np.broadcast_to(np.asarray(self.scale, dtype=np.float64), (3,))
        return s / max(self.area, 1e-300) if self.normalize else s.copy()

    def bounds(self) -> tuple[np.ndarray, float]:
        """(centre, radius) of a sphere around the emitting surface (world)."""
        pts = emitter_quadrature(self, side=16)[0]
        centre = 0.5 * (pts.min(0) + pts.max(0))
        return centre, float(np.linalg.norm(pts - centre, axis=1).max())


def is_mesh_light(prim) -> bool:
    """True for a mesh prtusd reads as a light (``MeshLightAPI`` or ``LightAPI`` on a ``UsdGeom.Mesh``).

    Its emission is counted once, as the light (module docs): the materials
    leave its ``emissiveColor`` out.
    """
    return bool(prim.IsA(UsdGeom.Mesh) and (prim.HasAPI(UsdLux.MeshLightAPI) or prim.HasAPI(UsdLux.LightAPI)))


def shaping_changes(prim, shape: str, tc) -> list[str]:
    """What the light's shaping and IES inputs would change, one phrase each (empty: nothing)."""
    out = []
    shaping = UsdLux.ShapingAPI(prim)
    cone = shaping.GetShapingConeAngleAttr()
    if prim.HasAPI(UsdLux.ShapingAPI) or (cone and cone.HasAuthoredValue()):
        angle = float(cone.Get(tc)) if cone else 90.0
        if angle < _OWN_CONE[shape]:
            out.append(f"shaping:cone:angle {angle:g}")
    focus = shaping.GetShapingFocusAttr()
    if focus and focus.HasAuthoredValue() and float(focus.Get(tc)) != 0.0:
        out.append(f"shaping:focus {float(focus.Get(tc)):g}")
    ies = shaping.GetShapingIesFileAttr()
    value = ies.Get(tc) if ies and ies.HasAuthoredValue() else None
    if value is not None and value.path:
        out.append(f"shaping:ies:file {value.path}")
    return out


def _common(prim, shape: str, tc, warn) -> LightInputs:
    inputs = read_light_inputs(prim, tc)
    for message in light_input_warnings(inputs):
        warn(message)
    changes = shaping_changes(prim, shape, tc)
    if changes:
        warn(f"{inputs.kind} {inputs.path}: {', '.join(changes)} not supported; ignored (the light emits "
             "as if unshaped).")
    return inputs


def _size(value, name: str, inputs: LightInputs) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0.0:
        raise PrtError(f"{inputs.kind} {inputs.path}: inputs:{name} {v:g} must be a finite size >= 0.")
    return v


def read_area(prim, tc, xcache, warn) -> AreaLight:
    """A visible Sphere, Disk, Rect or CylinderLight at ``tc`` (module docs)."""
    shape = SHAPES[str(prim.GetTypeName())]
    inputs = _common(prim, shape, tc, warn)
    m = to_matrix(xcache.GetLocalToWorldTransform(prim))
    light = AreaLight(path=inputs.path, shape=shape, to_world=m, scale=inputs.scale,
                      normalize=inputs.normalize, inputs=inputs)
    if shape == "rect":
        rect = UsdLux.RectLight(prim)
        light.width = _size(rect.GetWidthAttr().Get(tc), "width", inputs)
        light.height = _size(rect.GetHeightAttr().Get(tc), "height", inputs)
        tex = rect.GetTextureFileAttr().Get(tc)
        if tex is not None and tex.path:
            warn(f"RectLight {inputs.path}: texture:file {tex.path} is not supported; the light is its "
                 "constant colour.")
    else:
        schema = {"sphere": UsdLux.SphereLight, "disk": UsdLux.DiskLight, "cylinder": UsdLux.CylinderLight}[shape]
        light.radius = _size(schema(prim).GetRadiusAttr().Get(tc), "radius", inputs)
        if shape == "cylinder":
            light.length = _size(UsdLux.CylinderLight(prim).GetLengthAttr().Get(tc), "length", inputs)
        flag = {"sphere": "treatAsPoint", "cylinder": "treatAsLine"}.get(shape)
        attr = prim.GetAttribute(flag) if flag else None
        if attr and attr.Get(tc):
            warn(f"{inputs.kind} {inputs.path}: {flag} is not supported; the light keeps its radius "
                 f"{light.radius:g}.")
    if light.area <= 0.0:
        warn(f"{inputs.kind} {inputs.path} has no emitting area; ignored.")
        light.scale = np.zeros(3)
    return light


def _emissive_tint(prim, tc, warn) -> np.ndarray | None:
    """The bound UsdPreviewSurface's authored constant ``emissiveColor`` (None when none is authored)."""
    mat = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
    if not mat:
        return None
    source = mat.ComputeSurfaceSource()[0]
    if not source or source.GetIdAttr().Get() != "UsdPreviewSurface":
        return None
    inp = source.GetInput("emissiveColor")
    if not inp:
        return None
    if inp.HasConnectedSource():
        warn(f"mesh light {prim.GetPath()}: a textured emissiveColor does not tint the light (not supported).")
        return None
    value = inp.Get(tc)
    if value is None or not inp.GetAttr().HasAuthoredValue():
        return None
    return np.array(Gf.Vec3f(value), dtype=np.float64)


def read_mesh_light(prim, mesh, tc, warn) -> AreaLight:
    """A mesh light: ``mesh`` (:class:`prtusd.usd.mesh.Mesh`) is the prim's world geometry (module docs)."""
    inputs = _common(prim, "mesh", tc, warn)
    scale = inputs.scale
    mode = UsdLux.LightAPI(prim).GetMaterialSyncModeAttr().Get(tc)
    if str(mode or "materialGlowTintsLight") == "materialGlowTintsLight":
        tint = _emissive_tint(prim, tc, warn)
        if tint is not None:
            scale = scale * tint
            inputs.base_scale = inputs.base_scale * tint
    return AreaLight(path=inputs.path, shape="mesh", to_world=np.asarray(mesh.local_to_world, np.float64),
                     scale=scale, normalize=inputs.normalize, triangles=mesh.triangle_positions(),
                     two_sided=bool(mesh.double_sided), inputs=inputs)


def close_prims(light: AreaLight, meshes) -> list[tuple[str, float]]:
    """[(prim path, ratio)] of the meshes too close to ``light`` for the per-prim approximation (module docs)."""
    centre, radius = light.bounds()
    out = []
    for mesh in meshes:
        if mesh.path == light.path:
            continue
        pts = np.asarray(mesh.points, dtype=np.float64)
        lo, hi = pts.min(0), pts.max(0)
        half = 0.5 * float(np.linalg.norm(hi - lo))
        gap = float(np.linalg.norm(0.5 * (lo + hi) - centre)) - radius
        ratio = math.inf if gap <= 0.0 else half / gap
        if ratio > CLOSE_RATIO:
            out.append((mesh.path, ratio))
    return out
