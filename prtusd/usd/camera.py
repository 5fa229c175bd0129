"""Cameras: reading them, which one renders, the image size, and the GL matrices.

:func:`read_camera` reads a ``UsdGeomCamera`` into a :class:`Camera` (for
:func:`prtusd.usd.stage.read_scene`); :func:`choose_camera` picks the camera
of a render; :func:`image_size`, :func:`screen_window`,
:func:`projection_matrix` and :func:`view_setup` (a :class:`ViewSetup`) give
what the rasterizer and :mod:`prtusd.reference` both draw with;
:func:`framing_camera` frames a stage without a camera.

Conventions
-----------
- Matrices are numpy column-vector matrices, ``p' = M @ [p, 1]``
  (:mod:`prtusd.usd.xform`), float64; they are uploaded transposed to GL's
  column-major layout by the delegate (:func:`prtusd.render.gpu.mat_bytes`).
- Choice (:func:`choose_camera`): ``camera_path`` when given (a PrtError
  when it names no camera; the renderers pass ``--camera``, else the
  camera of the stage's ``UsdRender.Settings``,
  :mod:`prtusd.usd.rendersettings`), else the stage's primary camera
  (:func:`primary_camera_path`: ``customLayerData["primaryCamera"]`` of the
  root layer, or of the first layer of the layer stack that names a camera,
  so a baked overlay keeps its stage's camera), else the first camera in
  traversal order, else :func:`framing_camera`.
- A USD camera looks down its −Z with +Y up. Its *screen window* is
  ``[(-h/2 + ho)/f, (h/2 + ho)/f] × [(-v/2 + vo)/f, (v/2 + vo)/f]`` at unit
  distance (``h``, ``v`` apertures, ``ho``, ``vo`` offsets, ``f`` focal
  length, all in the same units, so only ratios count); orthographic
  cameras use ``[-h/2 + ho, h/2 + ho] · 0.1`` scene units (apertures are in
  tenths of a scene unit, GfCamera's convention).
- Aspect: when only one of width and height is given, the other follows the
  aperture's aspect (rounded, at least 1). When both are given and the image
  aspect differs from the aperture's, the window is widened along one axis so
  the whole aperture stays visible (Hydra's ``CameraUtilFit`` policy, the
  ``expandAperture`` conform policy of ``UsdRender.Settings``). The image
  aspect is ``width · pixel_aspect / height``; pixels are square (1) unless
  the render settings give a ``pixelAspectRatio``.
- Clip space is OpenGL's (z in [−1, 1]); the camera's clipping range is
  honoured as is.
- Without a camera the renderer *frames* every mesh: a 50 mm lens on a
  36 mm-wide back, looking at the bounds' centre from the stage's front
  (+Z for Y-up, −Y for Z-up, the same view of a Z-up twin rotated by
  ``Rx(+90°)``), raised by :data:`FRAMING_ELEVATION_DEG`, the up axis up,
  from the distance at which the bounding sphere fits the narrower field of
  view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pxr import UsdGeom

from prtusd.core.errors import PrtError
from prtusd.shmath.vec import unit
from prtusd.usd.xform import to_matrix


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


def read_camera(prim, tc, xcache) -> Camera:
    cam = UsdGeom.Camera(prim)
    near, far = cam.GetClippingRangeAttr().Get(tc)
    return Camera(
        path=str(prim.GetPath()),
        camera_to_world=to_matrix(xcache.GetLocalToWorldTransform(prim)),
        projection=str(cam.GetProjectionAttr().Get(tc)),
        focal_length=float(cam.GetFocalLengthAttr().Get(tc)),
        horizontal_aperture=float(cam.GetHorizontalApertureAttr().Get(tc)),
        vertical_aperture=float(cam.GetVerticalApertureAttr().Get(tc)),
        horizontal_aperture_offset=float(cam.GetHorizontalApertureOffsetAttr().Get(tc)),
        vertical_aperture_offset=float(cam.GetVerticalApertureOffsetAttr().Get(tc)),
        clipping_range=(float(near), float(far)))

DEFAULT_WIDTH = 960
"""Image width when neither width nor height is given (usdrecord's default)."""

FRAMING_FOCAL_LENGTH = 50.0
FRAMING_APERTURE = 36.0
"""Framing camera: 50 mm lens, 36 mm horizontal aperture."""

FRAMING_ASPECT = 16.0 / 9.0
"""Framing camera's aperture aspect when the image size does not give one."""

FRAMING_ELEVATION_DEG = 15.0
"""How far above the horizon the framing camera looks down at the scene."""


@dataclass
class ViewSetup:
    """A camera resolved for one image: matrices and what the shaders need.

    Attributes
    ----------
    view : (4, 4) float64
        World → eye.
    proj : (4, 4) float64
        Eye → clip (OpenGL).
    eye : (3,) float64
        Camera position (world).
    forward : (3,) float64
        Camera −Z in world space, unit.
    orthographic : bool
    width, height : int
        Image size in pixels.
    path : str
        Camera prim path, or ``"<framing>"``.
    """

    view: np.ndarray
    proj: np.ndarray
    eye: np.ndarray
    forward: np.ndarray
    orthographic: bool
    width: int
    height: int
    path: str

    @property
    def view_proj(self) -> np.ndarray:
        """(4, 4) world → clip."""
        return self.proj @ self.view

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points → (N, 2) pixel coordinates (x right, y down from the top-left corner)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        clip = np.c_[p, np.ones(len(p))] @ self.view_proj.T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.column_stack([(ndc[:, 0] + 1) * 0.5 * self.width, (1 - ndc[:, 1]) * 0.5 * self.height])


def image_size(camera: Camera, width: int | None, height: int | None) -> tuple[int, int]:
    """Image size from the requested ``width``/``height`` and the camera's aperture aspect."""
    aspect = camera.horizontal_aperture / camera.vertical_aperture
    for name, value in (("width", width), ("height", height)):
        if value is not None and value < 1:
            raise PrtError(f"image {name} must be at least 1 pixel, got {value}")
    if width is None and height is None:
        width = DEFAULT_WIDTH
    if height is None:
        height = max(1, int(round(width / aspect)))
    if width is None:
        width = max(1, int(round(height * aspect)))
    return int(width), int(height)


def screen_window(camera: Camera, width: int, height: int,
                  pixel_aspect: float = 1.0) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) at unit distance (perspective) or in scene units (ortho).

    The aperture, fitted to the image aspect ``width · pixel_aspect / height``
    (``CameraUtilFit``; ``pixel_aspect`` is a pixel's width / height).
    """
    h, v = camera.horizontal_aperture, camera.vertical_aperture
    ho, vo = camera.horizontal_aperture_offset, camera.vertical_aperture_offset
    if h <= 0 or v <= 0:
        raise PrtError(f"camera {camera.path} has a non-positive aperture ({h} x {v})")
    image_aspect = width * pixel_aspect / height
    if image_aspect > h / v:
        h = v * image_aspect
    else:
        v = h / image_aspect
    if camera.projection == "orthographic":
        scale = 0.1  # tenths of a scene unit
    else:
        if camera.focal_length <= 0:
            raise PrtError(f"camera {camera.path} has a non-positive focal length {camera.focal_length}")
        scale = 1.0 / camera.focal_length
    return ((-h / 2 + ho) * scale, (h / 2 + ho) * scale, (-v / 2 + vo) * scale, (v / 2 + vo) * scale)


def projection_matrix(camera: Camera, width: int, height: int, pixel_aspect: float = 1.0) -> np.ndarray:
    """(4, 4) eye → clip for ``camera`` at ``width`` × ``height`` pixels of aspect ``pixel_aspect``."""
    near, far = (float(x) for x in camera.clipping_range)
    if not (0 < near < far) and camera.projection != "orthographic":
        raise PrtError(f"camera {camera.path} has an invalid clipping range {camera.clipping_range}")
    if not near < far:
        raise PrtError(f"camera {camera.path} has an invalid clipping range {camera.clipping_range}")
    l, r, b, t = screen_window(camera, width, height, pixel_aspect)
    m = np.zeros((4, 4))
    if camera.projection == "orthographic":
        m[0, 0], m[0, 3] = 2 / (r - l), -(r + l) / (r - l)
        m[1, 1], m[1, 3] = 2 / (t - b), -(t + b) / (t - b)
        m[2, 2], m[2, 3] = -2 / (far - near), -(far + near) / (far - near)
        m[3, 3] = 1.0
    else:
        # glFrustum with the window scaled to the near plane.
        m[0, 0], m[0, 2] = 2 / (r - l), (r + l) / (r - l)
        m[1, 1], m[1, 2] = 2 / (t - b), (t + b) / (t - b)
        m[2, 2], m[2, 3] = -(far + near) / (far - near), -2 * far * near / (far - near)
        m[3, 2] = -1.0
    return m


def view_setup(camera: Camera, width: int, height: int, pixel_aspect: float = 1.0) -> ViewSetup:
    """Resolve ``camera`` for an image of ``width`` × ``height`` pixels (``pixel_aspect``: width / height)."""
    c2w = np.asarray(camera.camera_to_world, dtype=np.float64)
    view = np.linalg.inv(c2w)
    forward = unit(-c2w[:3, 2])
    return ViewSetup(view=view, proj=projection_matrix(camera, width, height, pixel_aspect), eye=c2w[:3, 3].copy(),
                     forward=forward, orthographic=camera.projection == "orthographic",
                     width=width, height=height, path=camera.path)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(4, 4) camera → world for a camera at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    back = unit(eye - target)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-12:
        raise PrtError("framing camera: the view direction is parallel to the up axis")
    right = unit(right)
    true_up = np.cross(back, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, true_up, back, eye
    return m


def framing_camera(bounds: np.ndarray, up_axis: str, aspect: float = FRAMING_ASPECT) -> Camera:
    """A camera that sees every mesh (see the module conventions).

    Parameters
    ----------
    bounds : (2, 3) float64
        World box of the scene (``Scene.bounds()``).
    up_axis : {"Y", "Z"}
    aspect : float
        Aperture aspect width / height (the image's, when it is known).
    """
    lo, hi = np.asarray(bounds, dtype=np.float64)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    h_ap = FRAMING_APERTURE
    v_ap = h_ap / aspect
    half_fov = math.atan(0.5 * min(h_ap, v_ap) / FRAMING_FOCAL_LENGTH)
    distance = radius / math.sin(half_fov)
    e = math.radians(FRAMING_ELEVATION_DEG)
    if up_axis == "Z":
        offset, up = np.array([0.0, -math.cos(e), math.sin(e)]), np.array([0.0, 0.0, 1.0])
    else:
        offset, up = np.array([0.0, math.sin(e), math.cos(e)]), np.array([0.0, 1.0, 0.0])
    eye = centre + distance * offset
    near = max(distance - radius, 0.0) * 0.5 or radius * 1e-3
    far = (distance + radius) * 1.5
    return Camera(path="<framing>", camera_to_world=look_at(eye, centre, up), projection="perspective",
                  focal_length=FRAMING_FOCAL_LENGTH, horizontal_aperture=h_ap, vertical_aperture=v_ap,
                  clipping_range=(near, far))


def primary_camera_path(stage, scene) -> str | None:
    """The stage's primary camera: ``scene.primary_camera``, else the layer stack's.

    ``scene`` is the stage's :class:`prtusd.usd.stage.Scene` (its cameras and ``primary_camera``).
    """
    if scene.primary_camera:
        return scene.primary_camera
    paths = {c.path for c in scene.cameras}
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        value = layer.customLayerData.get("primaryCamera")
        if value is not None and str(value) in paths:
            return str(value)
    return None


def choose_camera(stage, scene, camera_path: str | None, aspect: float | None) -> Camera:
    """The camera a render uses (see the module docs).

    ``scene`` is the stage's :class:`prtusd.usd.stage.Scene` (read for its cameras, bounds and up axis).
    """
    by_path = {c.path: c for c in scene.cameras}
    if camera_path:
        if camera_path not in by_path:
            known = ", ".join(sorted(by_path)) or "none"
            raise PrtError(f"camera {camera_path} is not a camera on stage {scene.stage_path} "
                           f"(cameras: {known})")
        return by_path[camera_path]
    primary = primary_camera_path(stage, scene)
    if primary is not None:
        return by_path[primary]
    if scene.cameras:
        return scene.cameras[0]
    return framing_camera(scene.bounds(), scene.up_axis, aspect or FRAMING_ASPECT)
