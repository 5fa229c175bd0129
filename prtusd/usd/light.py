"""The DomeLight: a ``UsdLux.DomeLight`` (or ``DomeLight_1``) read into a :class:`DomeLight`.

:func:`read_dome` reads the light at a time code (for
:func:`prtusd.usd.stage.read_scene`, which also makes the default
environment, a constant white dome of radiance 1, when the stage has none).

Conventions
-----------
- ``image`` is the latlong texture as linear radiance (H, W, 3) float32,
  row 0 the top, *without* the scale; sRGB-tagged files are decoded
  (:func:`prtusd.shmath.color.srgb_decode`). The latlong mapping is
  :mod:`prtusd.shmath.latlong`'s: in the light frame the image centre looks
  toward +Z, ``u = 0.25`` toward +X, the top row toward +Y.
- ``to_world`` is the light prim's world rotation (polar factor of its
  transform, :func:`prtusd.usd.xform.rotation_part`: a mirror stays a
  reflection) times :data:`POLE_Z_ROTATION` for ``DomeLight_1``'s
  ``poleAxis = "Z"`` (or ``"scene"`` on a Z-up stage).
- ``scale`` is ``intensity · 2^exposure · color``, times the blackbody
  colour of ``colorTemperature`` when ``enableColorTemperature`` is on, times
  the ``diffuse`` multiplier (:mod:`prtusd.usd.luxinputs`, the inputs every
  light shares; ``normalize`` changes nothing for a dome).
- Only latlong textures are read (``texture:format`` in
  :data:`LATLONG_FORMATS`), through USD's asset resolver
  (:mod:`prtusd.usd.assets`: a texture inside a ``.usdz`` reads as one on
  disk; ``texture_file`` is the resolved path, ``pkg.usdz[sky.exr]`` there);
  another format, a missing or unreadable file, or NaN/Inf texels raise :class:`~prtusd.core.errors.PrtError` naming the light.

The light → SH projection is :mod:`prtusd.shmath.lighting`'s; the reference's
sampler of the dome is :mod:`prtusd.reference.environment`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import OpenImageIO as oiio
from pxr import UsdLux

from prtusd.core.errors import PrtError
from prtusd.shmath.color import srgb_decode
from prtusd.shmath.latlong import latlong_texel
from prtusd.shmath.vec import unit
from prtusd.usd import assets
from prtusd.usd.luxinputs import LightInputs, read_light_inputs
from prtusd.usd.xform import rotation_part, to_matrix

#: ``texture:format`` tokens read as latlong maps.
LATLONG_FORMATS = ("automatic", "latlong")


@dataclass
class DomeLight:
    """A ``UsdLux.DomeLight`` (or the default environment).

    ``image`` is linear radiance in the light's latlong convention (row 0 is
    the top, +Y of the light frame; column centre looks toward +Z; u = 0.25
    toward +X; :func:`prtusd.shmath.latlong.latlong_directions`), *without* ``scale``.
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
    inputs: LightInputs | None = field(default=None, repr=False)   # as authored; None: default environment
    kind = "dome"

    def directions_to_light(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) world directions → (N, 3) light-frame directions."""
        return np.asarray(dirs_world, dtype=np.float64) @ self.to_world

    def radiance(self, dirs_world: np.ndarray) -> np.ndarray:
        """(N, 3) world directions → (N, 3) scaled radiance, nearest texel."""
        dirs_world = np.asarray(dirs_world, np.float64)
        if self.image is None:
            return np.broadcast_to(self.scale, dirs_world.shape).astype(np.float64)
        h, w = self.image.shape[:2]
        row, col = latlong_texel(unit(self.directions_to_light(dirs_world)), h, w)
        return self.image[row, col].astype(np.float64) * self.scale


# -- reading ------------------------------------------------------------------


#: DomeLight_1 poleAxis "Z": Rx(+90°) — light +Y → +Z, light +Z → −Y.
POLE_Z_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def read_dome(prim, tc, xcache, up_axis: str) -> DomeLight:
    path = str(prim.GetPath())
    inputs = read_light_inputs(prim, tc)
    scale = inputs.scale

    pole = None
    R = rotation_part(to_matrix(xcache.GetLocalToWorldTransform(prim))[:3, :3])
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
        resolved = assets.resolve(asset)
        if not assets.exists(resolved):
            raise PrtError(f"DomeLight {path}: texture {asset.path} was not found.")
        file = assets.shown(resolved)
        image = _read_latlong(file, path)
    return DomeLight(path=path, image=image, scale=scale, to_world=R, texture_file=file,
                     pole_axis=pole, inputs=inputs)


def _read_latlong(file: str, light_path: str) -> np.ndarray:
    """(H, W, 3) float32 linear radiance, row 0 = top; PrtError when unreadable (read through Ar)."""
    inp = oiio.ImageInput.open(assets.local_file(file))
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
        rgb = srgb_decode(rgb, np.float32)
    if not np.isfinite(rgb).all():
        raise PrtError(f"DomeLight {light_path}: texture {file} has NaN or infinite texels.")
    return np.ascontiguousarray(rgb, dtype=np.float32)
