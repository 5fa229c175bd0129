"""``prtusd view``: a baked stage looked at interactively, or the same loop driven headless by a script.

A :class:`Viewer` owns one :class:`~prtusd.render.engine.Renderer` and an
:class:`Orbit` camera: the stage camera's lens (focal length, aperture,
clipping) moved by orbit, pan and dolly about a target point. Every frame is
:meth:`Renderer.render <prtusd.render.engine.Renderer.render>` through that
camera, so with no motion a viewer frame is a ``prtusd render`` frame, pixel
for pixel. Commands (:meth:`Viewer.command`, one per line of a script, and
what the window's keys and mouse send):

``orbit YAW PITCH``
    Degrees about the stage's up axis through the target, then about the
    camera's right axis (pitch stops 1° short of the poles).
``pan DX DY``
    Moves eye and target along the camera's right and up axes by fractions
    of the eye–target distance.
``dolly FACTOR``
    Scales the eye–target distance.
``camera PATH`` / ``camera next``
    Looks through a stage camera (its lens and placement) and orbits from there.
``dome DEGREES``
    Turns every DomeLight and DistantLight by that much more about its
    parent's up axis (the stage's up axis for lights under unrotated
    parents), on the stage's session layer (the inputs are never written). T1 is
    baked for the lights as they were: the renderer reports it stale once.
    With ``method tpfl-texture`` the frame after a turn is per-fragment TPFL
    (only the TPFL matrices are rebuilt, :mod:`prtusd.render.texspace`'s u
    textures wait); the first frame with no turn before it recomputes u and
    switches to texture-space TPFL: a turn held for several frames costs one
    u pass, when it stops.
``method NAME`` / ``shading fragment|vertex`` / ``bounces 0|1`` / ``aov color|ao|bands|stale|charts|density``
    A new renderer with that setting (the stage, its session edits and the
    camera are kept); ``aov`` switches to a debug view of the bake
    (:mod:`prtusd.render.debugviews`) and back.
``reset``
    The camera back to where the view started; the lights unturned.

The frame time of each frame (:attr:`Viewer.frame_ms`) is what the window
shows in its title. The window itself (:mod:`prtusd.render.window`) needs a
display and the ``glfw`` package; headless runs need neither.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from pxr import Usd, UsdGeom, UsdLux

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.render.context import GLContext
from prtusd.render.engine import Frame, Renderer, RenderSettings
from prtusd.shmath.vec import unit
from prtusd.usd.camera import Camera, look_at
from prtusd.usd.stage import open_stage

#: The xformOp a ``dome`` command authors on the session layer (first in each light's op order).
TURN_OP = "xformOp:rotate{axis}:prtView"
#: How close to the up axis the orbit's pitch may go, in degrees.
POLE_MARGIN = 1.0


def _rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """``v`` turned about the unit ``axis`` by ``degrees`` (Rodrigues)."""
    a = math.radians(degrees)
    axis = unit(np.asarray(axis, np.float64))
    return v * math.cos(a) + np.cross(axis, v) * math.sin(a) + axis * (axis @ v) * (1.0 - math.cos(a))


@dataclass
class Orbit:
    """The viewer's camera: ``lens`` (a stage camera's projection) at ``eye`` looking at ``target``."""

    lens: Camera
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray

    @classmethod
    def from_camera(cls, camera: Camera, bounds: np.ndarray, up: np.ndarray) -> "Orbit":
        """Start where ``camera`` stands, the target on its view axis at the depth of the scene's centre."""
        c2w = np.asarray(camera.camera_to_world, np.float64)
        eye, forward = c2w[:3, 3].copy(), unit(-c2w[:3, 2])
        centre = np.asarray(bounds, np.float64).mean(axis=0)
        size = float(np.linalg.norm(np.ptp(np.asarray(bounds, np.float64), axis=0))) or 1.0
        depth = max(float((centre - eye) @ forward), 0.05 * size)
        return cls(lens=camera, eye=eye, target=eye + forward * depth, up=unit(np.asarray(up, np.float64)))

    def camera(self) -> Camera:
        """The :class:`~prtusd.usd.camera.Camera` to render through (path ``<view>``)."""
        if self._is_lens_pose():
            m = self.lens.camera_to_world
        else:
            back = unit(self.eye - self.target)
            # looking along the up axis (a top-down camera): the lens's own up gives the roll instead
            up = self.up if abs(float(back @ self.up)) < 1.0 - 1e-9 else \
                np.asarray(self.lens.camera_to_world, np.float64)[:3, 1]
            m = look_at(self.eye, self.target, up)
        return dataclasses.replace(self.lens, camera_to_world=np.asarray(m, np.float64), path="<view>")

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(back, right, up) of the current view; the lens's axes where the view runs along the up axis."""
        c2w = np.asarray(self.camera().camera_to_world, np.float64)
        return c2w[:3, 2], c2w[:3, 0], c2w[:3, 1]

    def _is_lens_pose(self) -> bool:
        """Still where the stage camera stands (its roll kept: no look-at re-derivation)."""
        c2w = np.asarray(self.lens.camera_to_world, np.float64)
        forward = unit(-c2w[:3, 2])
        return bool(np.allclose(self.eye, c2w[:3, 3], atol=0, rtol=0)
                    and np.allclose(unit(self.target - self.eye), forward, atol=1e-12))

    def orbit(self, yaw: float, pitch: float) -> None:
        _back, right, _up = self._axes()
        offset = _rotate(self.eye - self.target, self.up, yaw)
        right = _rotate(right, self.up, yaw)
        elevation = 90.0 - math.degrees(math.acos(float(np.clip(unit(offset) @ self.up, -1.0, 1.0))))
        pitch = float(np.clip(pitch, -90.0 + POLE_MARGIN - elevation, 90.0 - POLE_MARGIN - elevation))
        self.eye = self.target + _rotate(offset, unit(right), -pitch)

    def pan(self, dx: float, dy: float) -> None:
        _back, right, up = self._axes()
        shift = (right * dx + up * dy) * float(np.linalg.norm(self.eye - self.target))
        self.eye, self.target = self.eye + shift, self.target + shift

    def dolly(self, factor: float) -> None:
        if factor <= 0:
            raise PrtError(f"dolly takes a positive factor, got {factor}")
        self.eye = self.target + (self.eye - self.target) * float(factor)


class Viewer:
    """The view loop's state (module docs): a renderer, its orbit camera, the lights' turn."""

    def __init__(self, stage_path: str, settings: RenderSettings, report: Reporter | None = None, gl=None) -> None:
        self.report = ensure(report)
        self.stage = open_stage(stage_path)
        self.settings = settings
        self._owns_gl = gl is None
        self.gl = gl or GLContext()                    # shared by every renderer the view restarts
        self.renderer = Renderer(self.stage, settings, self.report, self.gl)
        scene = self.renderer.sync(settings.time)
        self.up = np.eye(3)[2 if scene.up_axis == "Z" else 1]
        self.bounds = scene.bounds
        self.cameras = [str(p.GetPath()) for p in self.stage.Traverse() if p.IsA(UsdGeom.Camera)]
        self.start = Orbit.from_camera(scene.camera, self.bounds, self.up)
        self.orbit = dataclasses.replace(self.start)
        self.turn = 0.0
        self._turning = False                          # the lights turned since the last frame
        self.frame_ms: list[float] = []

    # -- commands
    def command(self, line: str) -> None:
        """Apply one command (module docs); PrtError on one it does not know."""
        words = line.split("#", 1)[0].split()
        if not words:
            return
        name, args = words[0], words[1:]
        try:
            if name == "orbit":
                self.orbit.orbit(float(args[0]), float(args[1]) if len(args) > 1 else 0.0)
            elif name == "pan":
                self.orbit.pan(float(args[0]), float(args[1]) if len(args) > 1 else 0.0)
            elif name == "dolly":
                self.orbit.dolly(float(args[0]))
            elif name == "camera":
                self._look_through(args[0])
            elif name == "dome":
                self._turn_lights(self.turn + float(args[0]))
            elif name in ("method", "shading", "bounces", "aov"):
                value = int(args[0]) if name == "bounces" else args[0]
                self._restart(dataclasses.replace(self.settings, **{name: value}))
            elif name == "reset":
                self.orbit = dataclasses.replace(self.start)
                self._turn_lights(0.0)
            else:
                raise PrtError(f"unknown view command {name!r} (orbit, pan, dolly, camera, dome, method, "
                               "shading, bounces, aov, reset)")
        except (IndexError, ValueError) as exc:
            raise PrtError(f"bad view command {line.strip()!r}: {exc}") from exc

    def _look_through(self, which: str) -> None:
        if which == "next":
            if not self.cameras:
                raise PrtError("the stage has no camera to look through")
            current = self.orbit.lens.path
            which = self.cameras[(self.cameras.index(current) + 1) % len(self.cameras)] \
                if current in self.cameras else self.cameras[0]
        settings = dataclasses.replace(self.settings, camera=which)
        self._restart(settings)
        scene = self.renderer.sync(settings.time)
        self.orbit = Orbit.from_camera(scene.camera, self.bounds, self.up)

    def _restart(self, settings: RenderSettings) -> None:
        """A renderer with ``settings``; built before the old one goes, so a bad setting changes nothing."""
        settings.validate()
        fresh = Renderer(self.stage, settings, self.report, self.gl)
        try:
            fresh.sync(settings.time)
        except PrtError:
            fresh.close()
            raise
        self.renderer.close()
        self.renderer, self.settings = fresh, settings

    def _turn_lights(self, degrees: float) -> None:
        """Every DomeLight and DistantLight turned by ``degrees`` about the up axis (session layer)."""
        axis = "Z" if self.up[2] == 1.0 else "Y"
        op_name = TURN_OP.format(axis=axis)
        with Usd.EditContext(self.stage, self.stage.GetSessionLayer()):
            for prim in self.stage.Traverse():
                if not (prim.IsA(UsdLux.DomeLight) or prim.IsA(UsdLux.DistantLight)
                        or prim.GetTypeName() == "DomeLight_1"):
                    continue
                xf = UsdGeom.Xformable(prim)
                attr = prim.GetAttribute(op_name)
                if not attr:
                    op = xf.AddRotateYOp(opSuffix="prtView") if axis == "Y" else xf.AddRotateZOp(opSuffix="prtView")
                    order = [o.GetOpName() for o in xf.GetOrderedXformOps()]
                    xf.GetXformOpOrderAttr().Set([op.GetOpName()] + [o for o in order if o != op.GetOpName()])
                    attr = op.GetAttr()
                attr.Set(float(degrees))
        self._turning = self._turning or degrees != self.turn
        self.turn = degrees

    # -- frames
    def frame(self) -> Frame:
        """One frame through the orbit camera; its wall time goes to :attr:`frame_ms`."""
        t0 = time.perf_counter()
        if self.renderer.delegate is not None:   # tpfl-texture: per-fragment while the lights turn (module docs)
            self.renderer.delegate.defer_texture_space = self._turning
        self._turning = False
        got = self.renderer.render(self.settings.time, aovs=("color", "depth", "normal", "primId"),
                                   camera=self.orbit.camera())
        self.frame_ms.append(1e3 * (time.perf_counter() - t0))
        return got

    @property
    def settling(self) -> bool:
        """The last frame was per-fragment TPFL while the lights turned: the next one switches to texture space."""
        d = self.renderer.delegate
        return bool(d is not None and d.texture_space is not None and d.defer_texture_space and not self._turning)

    def close(self) -> None:
        self.renderer.close()
        if self._owns_gl:
            self.gl.release()

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_headless(viewer: Viewer, frames: int, script: list[str]) -> Frame:
    """``view --headless N``: frame i applies script line i (if any) then renders; the last frame."""
    last = None
    lines = list(script)
    for i in range(int(frames)):
        if i < len(lines):
            viewer.command(lines[i])
        last = viewer.frame()
    return last


