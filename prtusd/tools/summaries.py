"""The ``--json`` documents of ``prtusd render`` and ``prtusd reference``: what a render wrote.

The renderer and the reference return images and write files; these
builders turn what they did into a JSON-able document for the command line
(:func:`prtusd.tools.terminal.emit_json` writes it as strict JSON).

Conventions
-----------
- Keys are camelCase, as in every ``--json`` document of prtusd; ``format``
  names the layout (:data:`RENDER_FORMAT`, :data:`REFERENCE_FORMAT`), bumped
  when a key changes meaning.
- ``files`` are absolute paths in frame order; ``images`` gives each file's
  time code and size as its header says (OpenImageIO, no pixels read).
- ``camera`` is the camera the render looked through, as the renderer
  returns it (``"<framing>"`` for the framing camera): for ``render`` the
  first frame's of :class:`prtusd.render.engine.WrittenFrames`, for
  ``reference`` :attr:`prtusd.reference.renderer.ReferenceImage.camera`; the
  stage is not read again.
- ``sun`` (render): ``option`` (``--sun``), ``lights`` (each DistantLight's
  path, ``"sharp"`` or ``"prt"``) and ``shadowMapSize`` (None without a sharp
  sun): :meth:`prtusd.render.shadow.SunShadows.summary` of the last frame.
- ``seconds`` is the command's wall time around the library call;
  ``warnings`` what the command reported (each distinct message once).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import OpenImageIO as oiio

from prtusd.core.errors import PrtError
from prtusd.render.engine import RenderSettings, WrittenFrames, frame_times
from prtusd.reference.renderer import ReferenceImage
from prtusd.reference.settings import ReferenceSettings

RENDER_FORMAT = "prtusd.render/1"
REFERENCE_FORMAT = "prtusd.reference/1"


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of an image file from its header."""
    inp = oiio.ImageInput.open(os.fspath(path))
    if inp is None:
        raise PrtError(f"cannot read the image {path} just written: {oiio.geterror()}")
    try:
        spec = inp.spec()
        return int(spec.width), int(spec.height)
    finally:
        inp.close()


def _images(files, times, stale=None) -> list[dict[str, Any]]:
    out = []
    for i, (path, t) in enumerate(zip(files, times)):
        width, height = image_size(path)
        out.append({"file": str(Path(path).absolute()), "time": t, "width": width, "height": height,
                    **({"stale": list(stale[i])} if stale is not None and i < len(stale) else {})})
    return out


def render_summary(stage_path, settings: RenderSettings, written: WrittenFrames, seconds: float,
                   warnings: list[str]) -> dict[str, Any]:
    """The document of ``prtusd render --json`` (:data:`RENDER_FORMAT`).

    Parameters
    ----------
    stage_path : path
    settings : RenderSettings
        What was rendered.
    written : WrittenFrames
        What :func:`prtusd.render.engine.render_to_files` wrote: the files
        in frame order and the camera of each.
    seconds : float
        Wall time of the render.
    warnings : list of str
    """
    times = frame_times(settings)
    images = _images(written.files, times, written.stale)
    first = images[0] if images else {"width": None, "height": None}
    return {
        "format": RENDER_FORMAT,
        "stage": str(Path(stage_path).absolute()),
        "files": [image["file"] for image in images],
        "frames": list(times),
        "images": images,
        "width": first["width"], "height": first["height"],
        "camera": written.cameras[0] if written.cameras else None,
        "method": settings.method, "lobe": settings.lobe, "shading": settings.shading, "bounces": settings.bounces,
        "aov": settings.aov, "msaa": settings.msaa, "background": settings.background,
        "exposure": settings.exposure, "tone": settings.tone,
        "sun": written.suns or {"option": settings.sun, "lights": {}, "shadowMapSize": None},
        "seconds": seconds,
        "framesPerSecond": len(images) / seconds if seconds > 0 else 0.0,
        "warnings": list(warnings),
    }


def reference_summary(stage_path, settings: ReferenceSettings, path, result: ReferenceImage, seconds: float,
                      exposure: float, warnings: list[str]) -> dict[str, Any]:
    """The document of ``prtusd reference --json`` (:data:`REFERENCE_FORMAT`).

    Parameters
    ----------
    stage_path : path
    settings : ReferenceSettings
    path : path
        The image written.
    result : ReferenceImage
        What :func:`prtusd.reference.render` returned.
    seconds : float
        Wall time of the command's render and write (``traceSeconds``: the tracing alone).
    exposure : float
        Stops applied to PNG output.
    warnings : list of str
    """
    images = _images([path], [settings.time])
    height, width = result.alpha.shape
    return {
        "format": REFERENCE_FORMAT,
        "stage": str(Path(stage_path).absolute()),
        "files": [images[0]["file"]],
        "frames": [settings.time],
        "images": images,
        "width": int(width), "height": int(height),
        "camera": result.camera,
        "model": settings.model, "spp": result.spp, "bounces": settings.bounces, "seed": settings.seed,
        "background": settings.background, "exposure": exposure,
        "seconds": seconds, "traceSeconds": result.seconds,
        "rays": result.rays,
        "raysPerSecond": result.rays / result.seconds if result.seconds > 0 else 0.0,
        "samplesPerSecond": result.samples_per_second,
        "warnings": list(warnings),
    }
