"""The renderer's front door: settings, the per-frame loop, frames to files.

:class:`Renderer` wires the three Hydra-shaped parts together — the scene
index (stage → render prims, dirty tracking), the render delegate (GPU
resources) and the passes — for one stage in one headless GL context, and
renders a frame per time code. :func:`render_frames` and
:func:`render_to_files` are the library calls behind ``prtusd render``;
the latter says which camera each file looked through
(:class:`WrittenFrames`, for ``render --json``).

Conventions
-----------
- Colour is linear radiance (RGB) with alpha = geometry coverage (the share
  of a pixel's samples that hit a mesh) in memory (:class:`Frame`); the dome
  is drawn behind the geometry with ``background="dome"``, black with
  ``"black"`` and ``"transparent"``. Files carry the compositing alpha
  (:func:`prtusd.store.images.file_color`): 1 where the dome or black is
  drawn, coverage with ``"transparent"`` (colour then premultiplied, nothing
  behind the geometry).
- Camera and size: ``camera``/``width``/``height`` when given, else the
  stage's ``UsdRender.Settings`` (:mod:`prtusd.usd.rendersettings`: its
  camera, resolution and pixel aspect), else the usual defaults.
- Frames are deterministic: the same stage, settings and time give the same
  pixels (no random numbers, no accumulation, fixed draw order).
- SH bands: ``bands`` when given, else the largest band count among the
  transfer textures, else :data:`DEFAULT_BANDS`; textures with fewer bands
  are zero-padded, more are truncated.
- ``bounces=1`` adds each mesh's inter-reflection texture T1 (stored per
  unit light scale, multiplied by the dome's current scale per channel;
  glsl/prt.glsl); ``bounces=0`` never reads it.
- ``sun``: each DistantLight's direct term by shadow map (``"sharp"``), by
  PRT (``"prt"``), or by the rule of ``"auto"`` (the default; sharp for a
  disk of at most :data:`prtusd.render.shadow.AUTO_MAX_ANGLE_DEG`):
  :mod:`prtusd.render.shadow`. :attr:`Frame.suns` says which.
- Reported through ``report.warn`` once per renderer: meshes shaded with
  the unshadowed fallback (no transfer texture), stale bakes, with
  ``bounces=1`` meshes without T1 (they get no indirect light), and with
  ``method="tpfl-texture"`` meshes whose texture is drawn under several
  rotations (per-fragment TPFL there: :mod:`prtusd.render.texspace`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.render.context import GLContext
from prtusd.render.delegate import RenderDelegate
from prtusd.render.glossy import LOBE_WINDOWS, TP_VARIANTS
from prtusd.render.methods import LOBES, SHADINGS, TEXTURE_PRECISIONS, by_name
from prtusd.render.debugviews import (DEBUG_VIEWS, MAP_VIEWS, DebugMaps, debug_image, debug_values, decided_densities,
                                      error_image)
from prtusd.render.passes import AOVS, PassTimings, Targets, draw_frame, read_aovs
from prtusd.render.sceneindex import RenderScene, SceneIndex
from prtusd.render.shadow import SunShadows, check_sun_path, sky_lights
from prtusd.store.images import (BACKGROUNDS, TONE_CURVES, check_output, file_color, frame_path, ramp_legend,
                                 write_image)
from prtusd.usd.camera import ViewSetup, image_size, view_setup
from prtusd.usd.rendersettings import view_request
from prtusd.usd.stage import open_stage

DEFAULT_BANDS = 5
"""Bands when no mesh has a transfer texture (the fallback then needs only 3)."""

DEFAULT_MSAA = 4


@dataclass
class RenderSettings:
    """What ``prtusd render`` asks for (defaults are the command's).

    Attributes
    ----------
    width, height : int or None
        Image size; one alone gives the other from the camera's aspect;
        neither gives the render settings' resolution, else width 960.
    camera : str or None
        Camera prim path; None: the render settings' camera, else the
        primary camera, else the first, else a framing camera.
    method : {"diffuse", "tp", "tpfl", "tpfl-texture"}
    shading : {"fragment", "vertex"}
    bounces : {0, 1}
        1 adds the one-bounce inter-reflection textures (T1).
    frames : (start, end, step) or None
        Inclusive frame range; overrides ``time``.
    time : float or None
        Single time code; None is the stage's default time.
    msaa : int
        Samples per pixel (1 turns multisampling off).
    aov : {"color", "depth", "normal", "primId"}
        What :func:`render_frames` returns and files hold.
    exposure : float
        Stops applied to PNG output.
    tone : {"none", "reinhard"}
        Tone curve of PNG output.
    bands : int or None
        SH bands of the shaders (see module docs).
    background : {"dome", "black", "transparent"}
        What files show behind the geometry (module docs).
    texture_precision : {"float", "half"}
        Transfer textures on the GPU as RGBA32F or RGBA16F.
    tp_variant : {"sparse", "dense"}
        ``method="tp"``: loop over the unique sparse tripling entries, or the
        dense k³ loop (the benchmark's baseline; same result, slower).
    lobe : {"ggx", "phong"}
        The glossy lobe of ``tp``/``tpfl``: UsdPreviewSurface's GGX from its SH
        table (default), or the normalized cosⁿ lobe about r, for comparison
        (:mod:`prtusd.render.glossy`).
    lobe_window : {"none", "hann", "lanczos"}
        Window on the Phong lobe's zonal coefficients (tames ringing of
        sharp lobes; :func:`prtusd.shmath.zonal.window`). ``tp``/``tpfl`` only.
    light_window : {"none", "hann", "lanczos"}
        Window on the DistantLights' SH caps (rings less, a softer and weaker sun; docs/lights.md).
    sun : {"auto", "prt", "sharp"}
        The DistantLights' direct term: by shadow map, by PRT, or ``auto``
        (:mod:`prtusd.render.shadow`; docs/lights.md).
    """

    width: int | None = None
    height: int | None = None
    camera: str | None = None
    method: str = "diffuse"
    shading: str = "fragment"
    bounces: int = 0
    frames: tuple[float, float, float] | None = None
    time: float | None = None
    msaa: int = DEFAULT_MSAA
    aov: str = "color"
    exposure: float = 0.0
    tone: str = "none"
    bands: int | None = None
    background: str = "dome"
    texture_precision: str = "float"
    tp_variant: str = "sparse"
    lobe: str = "ggx"
    lobe_window: str = "none"
    light_window: str = "none"
    #: ``aov="error"``: the frame (an image file, linear EXR or sRGB PNG) the colour is compared with
    reference: str | None = None
    sun: str = "auto"

    def validate(self) -> None:
        """PrtError on a value no render can use."""
        by_name(self.method)
        if self.shading not in SHADINGS:
            raise PrtError(f"unknown shading {self.shading!r}; choose {', '.join(SHADINGS)}")
        if self.bounces not in (0, 1):
            raise PrtError(f"--bounces must be 0 or 1, got {self.bounces}")
        if self.aov not in AOVS and self.aov not in DEBUG_VIEWS and self.aov != "error":
            raise PrtError(f"unknown AOV {self.aov!r}; choose {', '.join((*AOVS, *DEBUG_VIEWS, 'error'))}")
        if (self.aov == "error") != (self.reference is not None):
            raise PrtError("--aov error compares with a reference frame: give both --aov error and --reference")
        if self.msaa < 1:
            raise PrtError(f"--msaa must be at least 1 (1 turns multisampling off), got {self.msaa}")
        if self.tone not in TONE_CURVES:
            raise PrtError(f"unknown tone curve {self.tone!r}; choose {', '.join(TONE_CURVES)}")
        if self.background not in BACKGROUNDS:
            raise PrtError(f"unknown background {self.background!r}; choose {', '.join(BACKGROUNDS)}")
        if self.texture_precision not in TEXTURE_PRECISIONS:
            raise PrtError(f"unknown texture precision {self.texture_precision!r}; choose float or half")
        if self.tp_variant not in TP_VARIANTS:
            raise PrtError(f"unknown TP variant {self.tp_variant!r}; choose {', '.join(TP_VARIANTS)}")
        if self.lobe not in LOBES:
            raise PrtError(f"unknown glossy lobe {self.lobe!r}; choose {', '.join(LOBES)}")
        if self.lobe_window not in LOBE_WINDOWS:
            raise PrtError(f"unknown lobe window {self.lobe_window!r}; choose {', '.join(LOBE_WINDOWS)}")
        if self.light_window not in LOBE_WINDOWS:
            raise PrtError(f"unknown light window {self.light_window!r}; choose {', '.join(LOBE_WINDOWS)}")
        check_sun_path(self.sun)
        if self.bands is not None and not 1 <= self.bands <= 8:
            raise PrtError(f"bands must be between 1 and 8, got {self.bands}")


_FRAMES = re.compile(r"^\s*(-?[\d.]+)\s*(?::\s*(-?[\d.]+)\s*(?:x\s*([\d.]+))?)?\s*$")


def parse_frames(text: str) -> tuple[float, float, float]:
    """``"A"``, ``"A:B"`` or ``"A:BxS"`` (usdrecord's syntax) → (start, end, step)."""
    m = _FRAMES.match(text or "")
    if not m:
        raise PrtError(f"cannot read frames {text!r}: use A, A:B or A:BxS (for example 1:48 or 1:48x2)")
    try:
        start = float(m.group(1))
        end = float(m.group(2)) if m.group(2) is not None else start
        step = float(m.group(3)) if m.group(3) is not None else 1.0
    except ValueError:
        raise PrtError(f"cannot read frames {text!r}: use A, A:B or A:BxS") from None
    if step <= 0:
        raise PrtError(f"frame step must be positive in {text!r}")
    if end < start:
        raise PrtError(f"frame range {text!r} ends before it starts")
    return start, end, step


def frame_times(settings: RenderSettings) -> list[float | None]:
    """The time codes to render: the frame range, else ``time`` (None: default time)."""
    if settings.frames is None:
        return [settings.time]
    start, end, step = settings.frames
    n = int(math.floor((end - start) / step + 1e-9)) + 1
    return [start + i * step for i in range(n)]


@dataclass
class Frame:
    """One rendered frame.

    Attributes
    ----------
    time : float or None
    aovs : dict of str to ndarray
        See :func:`prtusd.render.passes.read_aovs`.
    timings : PassTimings
    camera : str
        Camera path (``"<framing>"`` for the framing camera).
    view : ViewSetup
        The camera's matrices for this image (to project world points).
    fallback_prims, stale_prims : list of str
    unbounced_prims : list of str
        ``bounces=1``: meshes without an inter-reflection texture (no
        indirect light); empty with ``bounces=0``.
    """

    time: float | None
    aovs: dict
    timings: PassTimings
    camera: str
    view: ViewSetup
    fallback_prims: list[str] = field(default_factory=list)
    stale_prims: list[str] = field(default_factory=list)
    unbounced_prims: list[str] = field(default_factory=list)
    suns: dict = field(default_factory=dict)    # :meth:`prtusd.render.shadow.SunShadows.summary`

    @property
    def color(self) -> np.ndarray:
        return self.aovs["color"]


class Renderer:
    """Renders frames of one stage (see the module docs).

    Parameters
    ----------
    stage : Usd.Stage or path
    settings : RenderSettings
    report : Reporter, optional
    gl : GLContext, optional
        Shared context (tests pass one); by default the renderer makes and
        owns one.
    """

    def __init__(self, stage, settings: RenderSettings, report: Reporter | None = None,
                 gl: GLContext | None = None) -> None:
        settings.validate()
        self.settings = settings
        self.report = ensure(report)
        self.stage = stage if isinstance(stage, Usd.Stage) else open_stage(stage)
        self.request = view_request(self.stage, settings.camera, settings.width, settings.height, self.report)
        self._owns_gl = gl is None
        self.gl = gl or GLContext()
        if settings.msaa > self.gl.max_samples:
            raise PrtError(f"--msaa {settings.msaa} is more than this OpenGL context offers "
                           f"({self.gl.max_samples} samples on {self.gl.renderer})")
        self.index = SceneIndex(self.stage, self.request.camera, self.request.aspect, self.report)
        self.delegate: RenderDelegate | None = None
        self.targets: Targets | None = None
        self.suns = SunShadows(self.gl, settings.sun)
        self._maps: DebugMaps | None = None            # the map views' textures (render/debugviews.py)
        self._warned: set[str] = set()

    def _bands(self, scene: RenderScene) -> int:
        if self.settings.bands is not None:
            return self.settings.bands
        baked = [m.transfer.bands for m in scene.meshes if m.transfer is not None]
        return max(baked) if baked else DEFAULT_BANDS

    def sync(self, time: float | None) -> RenderScene:
        """Bring the scene index and the delegate to ``time``."""
        scene, dirty = self.index.sync(time)
        if self.delegate is None:
            self.delegate = RenderDelegate(self.gl, self.settings.method, self.settings.shading,
                                           self._bands(scene), self.settings.texture_precision, self.report,
                                           tp_variant=self.settings.tp_variant,
                                           lobe_window=self.settings.lobe_window, lobe=self.settings.lobe,
                                           bounces=self.settings.bounces,
                                           light_window=self.settings.light_window)
        sharp = self.suns.select(scene.lights)
        self.delegate.sun_shadows = len(sharp)        # T0's SH light: the set without its sharp suns
        self.delegate.sync(dataclasses.replace(scene, lights=sky_lights(scene.lights, sharp)) if sharp else scene,
                           dirty)
        self._report(scene)
        return scene

    def _report(self, scene: RenderScene) -> None:
        when = "the default time" if scene.time is None else f"time {scene.time:g}"
        fallback = scene.fallback_prims
        if fallback:
            self._warn_once(f"{len(fallback)} mesh(es) have no transfer texture and are shaded with unshadowed "
                            f"SH irradiance: {', '.join(fallback)}")
        unbounced = scene.unbounced_prims if self.settings.bounces else []
        if unbounced:
            self._warn_once(f"{len(unbounced)} mesh(es) have no inter-reflection texture and get no indirect "
                            f"light (bake with --bounces 1): {', '.join(unbounced)}")
        space = self.delegate.texture_space if self.delegate is not None else None
        shared = [path for path, why in (space.per_fragment if space is not None else []) if "rotations" in why]
        if shared:
            self._warn_once(f"{len(shared)} mesh(es) share a transfer texture under several rotations and are "
                            "shaded by per-fragment TPFL (one u texture per rotation does not pay): "
                            f"{', '.join(shared)}")
        mirrored = [m.path for m in scene.meshes if m.mirrored]
        if mirrored:
            self._warn_once(f"{len(mirrored)} mesh(es) with a transfer in their own frame have a mirroring "
                            "transform (det < 0): shaded right only while it is the bake's scale and mirroring "
                            f"(else they are stale: re-run prtusd bake): {', '.join(mirrored)}")
        stale = scene.stale_prims
        if stale:
            self._warn_once(f"{len(stale)} baked mesh(es) changed since the bake (stale at {when}; re-run "
                            f"prtusd bake): {', '.join(stale)}")
        # T1 of a mesh whose T0 is stale is said above: one cause, one warning
        stale_t1 = [p for p in (scene.stale_interreflection_prims() if self.settings.bounces else [])
                    if p not in stale]
        if stale_t1:
            self._warn_once(f"{len(stale_t1)} inter-reflection texture(s) no longer match what they see (stale "
                            f"at {when}; re-run prtusd bake): {', '.join(stale_t1)}")

    def _warn_once(self, message: str) -> None:
        """Warn, once per renderer, however many frames repeat the message."""
        if message not in self._warned:
            self._warned.add(message)
            self.report.warn(message)

    def render(self, time: float | None = None, timed: bool = False, aovs=AOVS, camera=None) -> Frame:
        """Render one frame at ``time`` (None: the stage's default time).

        Parameters
        ----------
        time : float or None
        timed : bool
            Measure the passes with GL timer queries.
        aovs : sequence of str
            The AOVs to read back (all by default; reading fewer is faster).
        camera : prtusd.usd.camera.Camera, optional
            Look through this camera instead of the stage's (``prtusd view``'s orbit camera).
        """
        scene = self.sync(time)
        camera = scene.camera if camera is None else camera
        width, height = image_size(camera, self.request.width, self.request.height)
        view = view_setup(camera, width, height, self.request.pixel_aspect)
        debug = self.settings.aov if self.settings.aov in DEBUG_VIEWS else None     # prtusd/render/debugviews.py
        self.delegate.debug_view = DEBUG_VIEWS.get(debug, 0)
        self.delegate.debug_values = debug_values(debug, scene, self.stage) if debug else {}
        if debug in MAP_VIEWS:
            self._maps = self._maps or DebugMaps(self.gl.ctx)
            self.delegate.debug_maps, self.delegate.debug_empty = self._maps.for_scene(debug, scene), self._maps.empty
        samples = 1 if debug else self.settings.msaa
        if self.targets is None or self.targets.size != (width, height) or self.targets.samples != samples:
            if self.targets is not None:
                self.targets.release(self.gl)
            self.targets = Targets(self.gl.ctx, width, height, samples)
        wanted = tuple(a for a in aovs if a in AOVS) + (("color", "primId") if debug else ()) + \
            (("color",) if self.settings.aov == "error" else ())
        aux = any(a != "color" for a in wanted) or bool(debug)
        timings = draw_frame(self.delegate, self.targets, view, self.settings.background == "dome" and not debug,
                             timed, aux, sun=self.suns, bounds=scene.bounds)
        images, timings.readback = read_aovs(self.targets, tuple(dict.fromkeys(wanted)))
        if debug:
            images[debug] = debug_image(debug, images["color"], images["primId"])
        if self.settings.aov == "error":
            images["error"] = error_image(images["color"], self.settings.reference)
        self.gl.check("reading the frame back")
        return Frame(time=time, aovs=images, timings=timings, camera=view.path, view=view,
                     fallback_prims=scene.fallback_prims, stale_prims=scene.stale_prims,
                     unbounced_prims=scene.unbounced_prims if self.settings.bounces else [],
                     suns=self.suns.summary())

    def close(self) -> None:
        """Free GPU resources (and the context when the renderer made it)."""
        self.index.close()
        if self.targets is not None:
            self.targets.release(self.gl)
            self.targets = None
        self.suns.release()
        if self._maps is not None:
            self._maps.release()
            self._maps = None
        if self.delegate is not None:
            self.delegate.release()
            self.delegate = None
        if self._owns_gl:
            self.gl.release()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_frames(stage, settings: RenderSettings, report: Reporter | None = None,
                  gl: GLContext | None = None) -> list[np.ndarray]:
    """Render every frame of ``settings`` and return its ``settings.aov`` images.

    Parameters
    ----------
    stage : Usd.Stage or path
    settings : RenderSettings
    report : Reporter, optional
    gl : GLContext, optional

    Returns
    -------
    list of (H, W, C) ndarray
        One per time of :func:`frame_times`; colour is (H, W, 4) float32.
    """
    report = ensure(report)
    times = frame_times(settings)
    out = []
    with Renderer(stage, settings, report, gl) as renderer:
        report.begin("render", len(times), "frames")
        for t in times:
            out.append(renderer.render(t, aovs=(settings.aov,)).aovs[settings.aov])
            report.advance(1)
        report.end()
    return out


@dataclass
class WrittenFrames:
    """What :func:`render_to_files` wrote.

    Attributes
    ----------
    files : list of Path
        The files written, in frame order.
    cameras : list of str
        Per file, the camera its frame looked through (:attr:`Frame.camera`).
    stale : list of list of str
        Per file, the meshes stale at its frame (:attr:`Frame.stale_prims`).
    """

    files: list[Path] = field(default_factory=list)
    cameras: list[str] = field(default_factory=list)
    stale: list[list[str]] = field(default_factory=list)
    suns: dict = field(default_factory=dict)     # the last frame's :attr:`Frame.suns`


def render_to_files(stage, output: str | os.PathLike, settings: RenderSettings,
                    report: Reporter | None = None, gl: GLContext | None = None) -> WrittenFrames:
    """Render every frame of ``settings`` to ``output`` (``####`` numbers frames).

    A frame is encoded and written on a writer thread while the next one
    renders (one frame waits at most); a ``density`` PNG's legend ticks the
    densities the bake's decisions record (:func:`decided_densities`).

    Returns
    -------
    WrittenFrames
        The files written and the camera of each, in frame order.
    """
    report = ensure(report)
    output = os.fspath(output)
    times = frame_times(settings)
    check_output(output, len(times))
    written = WrittenFrames()

    def encode(path: str, image: np.ndarray, marks) -> Path:
        if settings.aov == "color":
            image = file_color(image, settings.background)
        legend = ramp_legend(image, "density", marks) if settings.aov == "density" else None
        return write_image(path, image, settings.aov, settings.exposure, settings.tone, legend=legend)

    # Frame i is encoded and written on one writer thread while frame i + 1 renders (OpenImageIO and
    # numpy release the GIL); at most one frame waits, and every write finishes before this returns.
    with Renderer(stage, settings, report, gl) as renderer, ThreadPoolExecutor(1, "prtusd-write") as writer:
        report.begin("render", len(times), "frames")
        pending: deque = deque()
        try:
            for t in times:
                frame = renderer.render(t, aovs=(settings.aov,))
                frame_number = t if t is not None else (0 if "#" in output else None)
                marks = decided_densities(renderer.index.current) if settings.aov == "density" else ()
                pending.append(writer.submit(encode, frame_path(output, frame_number), frame.aovs[settings.aov],
                                             marks))
                written.cameras.append(frame.camera)
                written.stale.append(list(frame.stale_prims))
                written.suns = frame.suns
                while len(pending) > 1:
                    written.files.append(pending.popleft().result())
                    report.advance(1)
            while pending:
                written.files.append(pending.popleft().result())
                report.advance(1)
        finally:
            for job in pending:
                job.cancel()
        report.end()
    return written
