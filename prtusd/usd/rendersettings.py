"""The stage's ``UsdRender.Settings``: the camera and image size a render uses without flags.

:func:`stage_render_settings` finds and reads the settings prim;
:func:`view_request` merges it with what a command was asked
(``--camera``, ``--width``, ``--height``) into a :class:`ViewRequest`, the
camera path and size that ``prtusd render`` and ``prtusd reference`` hand
to :func:`prtusd.usd.camera.choose_camera` and
:func:`prtusd.usd.camera.image_size`.

Conventions
-----------
- **Which prim.** The one the root layer's ``renderSettingsPrimPath``
  names (``UsdRender.Settings.GetStageRenderSettings``); a path that names
  no ``UsdRender.Settings`` prim is warned about and no settings are used.
  Without that metadatum, the only ``UsdRender.Settings`` prim under
  ``/Render`` (USD's convention for render prims) when there is exactly one;
  with several, none is used (a warning says so). A baked or ``prtusd uv``
  overlay copies ``renderSettingsPrimPath`` (:mod:`prtusd.usd.overlay`).
- **Camera.** The first target of the ``camera`` relationship, used when
  ``--camera`` is not given; a target that is no ``UsdGeomCamera`` is a
  PrtError. Unauthored: the usual choice (primary camera, first camera,
  framing camera).
- **Size.** ``resolution`` when authored and neither ``--width`` nor
  ``--height`` is given (either flag replaces it: a flag alone takes the
  other side from the camera's aspect, as without settings). The schema's
  fallback (2048 × 1080) is not used: a settings prim that authors no
  resolution leaves prtusd's default (960 wide). ``pixelAspectRatio``
  (pixel width / height) goes with the settings' resolution: the camera's
  aperture is fitted to ``width · pixelAspectRatio / height``; a size from
  the flags has square pixels.
- **Ignored.** ``dataWindowNDC`` (the whole image is rendered),
  ``aspectRatioConformPolicy`` other than ``expandAperture`` (the fit
  prtusd always uses; another authored policy is warned about), the
  products' own camera and resolution overrides, purposes, shutter and
  colour space.
"""

from __future__ import annotations

from dataclasses import dataclass

from pxr import Usd, UsdGeom, UsdRender

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure

RENDER_SCOPE = "/Render"
"""Where render settings live by USD's convention (searched when no path is named)."""

FIT_POLICY = "expandAperture"
"""The one ``aspectRatioConformPolicy`` prtusd implements (:mod:`prtusd.usd.camera`)."""


@dataclass
class RenderSettingsPrim:
    """What prtusd reads of a ``UsdRender.Settings`` prim.

    Attributes
    ----------
    path : str
    camera : str or None
        First target of the ``camera`` relationship.
    resolution : (int, int) or None
        Authored ``resolution`` (width, height).
    pixel_aspect : float
        Authored ``pixelAspectRatio``, else 1.
    """

    path: str
    camera: str | None
    resolution: tuple[int, int] | None
    pixel_aspect: float = 1.0


@dataclass
class ViewRequest:
    """The camera and size a render asks for, flags merged with the render settings.

    ``camera``, ``width``, ``height`` may be None (the usual defaults then
    apply); ``settings`` is the settings prim used, or None.
    """

    camera: str | None
    width: int | None
    height: int | None
    pixel_aspect: float = 1.0
    settings: str | None = None

    @property
    def aspect(self) -> float | None:
        """Image aspect when both sides are known (for a framing camera), else None."""
        if self.width and self.height:
            return self.width * self.pixel_aspect / self.height
        return None


def _settings_prim(stage: Usd.Stage, report: Reporter) -> Usd.Prim | None:
    named = stage.GetMetadata("renderSettingsPrimPath") if stage.HasAuthoredMetadata(
        "renderSettingsPrimPath") else ""
    if named:
        settings = UsdRender.Settings.GetStageRenderSettings(stage)
        if not settings:
            report.warn(f"renderSettingsPrimPath names {named}, which is no UsdRender.Settings prim; "
                        "no render settings are used")
            return None
        return settings.GetPrim()
    scope = stage.GetPrimAtPath(RENDER_SCOPE)
    if not scope:
        return None
    found = [p for p in Usd.PrimRange(scope) if p.IsA(UsdRender.Settings)]
    if len(found) > 1:
        report.warn(f"{len(found)} UsdRender.Settings prims under {RENDER_SCOPE} and no renderSettingsPrimPath: "
                    "none is used")
        return None
    return found[0] if found else None


def stage_render_settings(stage: Usd.Stage, report: Reporter | None = None) -> RenderSettingsPrim | None:
    """The stage's render settings (module docs), or None.

    Raises
    ------
    PrtError
        The settings name a camera that is no ``UsdGeomCamera``, or author a
        resolution or pixel aspect that is not positive.
    """
    report = ensure(report)
    prim = _settings_prim(stage, report)
    if prim is None:
        return None
    settings = UsdRender.Settings(prim)
    path = str(prim.GetPath())
    targets = settings.GetCameraRel().GetForwardedTargets()
    camera = None
    if targets:
        camera = str(targets[0])
        if not UsdGeom.Camera(stage.GetPrimAtPath(targets[0])):
            raise PrtError(f"render settings {path} name camera {camera}, which is not a UsdGeomCamera")
    resolution = None
    attr = settings.GetResolutionAttr()
    if attr.HasAuthoredValue():
        w, h = (int(v) for v in attr.Get())
        if w < 1 or h < 1:
            raise PrtError(f"render settings {path} have resolution {w}x{h}; both sides must be at least 1")
        resolution = (w, h)
    pixel_aspect = 1.0
    attr = settings.GetPixelAspectRatioAttr()
    if attr.HasAuthoredValue():
        pixel_aspect = float(attr.Get())
        if not pixel_aspect > 0:
            raise PrtError(f"render settings {path} have pixelAspectRatio {pixel_aspect}; it must be positive")
    policy = settings.GetAspectRatioConformPolicyAttr()
    if policy.HasAuthoredValue() and str(policy.Get()) != FIT_POLICY:
        report.warn(f"render settings {path}: aspectRatioConformPolicy {policy.Get()} is not supported; "
                    f"{FIT_POLICY} is used")
    return RenderSettingsPrim(path=path, camera=camera, resolution=resolution, pixel_aspect=pixel_aspect)


def view_request(stage: Usd.Stage, camera: str | None, width: int | None, height: int | None,
                 report: Reporter | None = None) -> ViewRequest:
    """``--camera``/``--width``/``--height`` (None: not given) merged with the stage's render settings."""
    found = stage_render_settings(stage, report)
    if found is None:
        return ViewRequest(camera, width, height)
    pixel_aspect = 1.0
    if width is None and height is None and found.resolution is not None:
        (width, height), pixel_aspect = found.resolution, found.pixel_aspect
    return ViewRequest(camera or found.camera, width, height, pixel_aspect, found.path)
