"""The inputs every UsdLux light has, read once: :func:`read_light_inputs` → :class:`LightInputs`.

One path for every light kind (:mod:`prtusd.usd.light` for DomeLight,
:mod:`prtusd.usd.lights` for DistantLight and the light set):

- ``scale`` = ``intensity · 2^exposure · color`` times
  ``UsdLuxBlackbodyTemperatureAsRgb(colorTemperature)`` when
  ``enableColorTemperature`` is on, times the ``diffuse`` multiplier.
- ``diffuse`` and ``specular`` multipliers: ``scale`` carries ``diffuse``;
  ``specular_scale`` (``base_scale · specular``) is what the glossy term sees
  (:func:`prtusd.shmath.lighting.light_coefficients` with ``term="specular"``;
  the renderer keeps a second SH for the glossy term when any light's
  multipliers differ). A DistantLight the renderer takes sharp still lights
  its glossy term with ``scale`` (a warning says so).
- ``normalize`` is read (what it means is the light kind's: DistantLight
  divides by the disk's ``π·sin²(angle/2)``; a DomeLight has no size and
  ignores it, as UsdLux says).
- ``shadow:enable`` (``UsdLuxShadowAPI``): honoured by a DistantLight the
  renderer takes sharp (its shadow-map visibility is then 1); otherwise prtusd's transfer always holds the
  occlusion, so an authored ``false`` is warned about and the light still
  casts shadows.

Nothing here warns by itself: :func:`light_input_warnings` returns the
messages for the stage reader to report.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import UsdLux


@dataclass
class LightInputs:
    """The common UsdLux inputs of one light at one time code (module docs)."""

    path: str
    kind: str                  # the prim's type name (DomeLight, DistantLight, …)
    scale: np.ndarray          # (3,) intensity · 2^exposure · color · blackbody · diffuse
    normalize: bool
    diffuse: float
    specular: float
    shadow: bool               # shadow:enable (True when not authored)
    base_scale: np.ndarray | None = None   # (3,) the scale without the diffuse multiplier

    @property
    def specular_scale(self) -> np.ndarray:
        """(3,) what the glossy term sees: ``base_scale · specular``."""
        return self.scale if self.base_scale is None else self.base_scale * self.specular


def read_light_inputs(prim, tc) -> LightInputs:
    """The common inputs of the light ``prim`` at ``tc`` (module docs)."""
    light = UsdLux.LightAPI(prim)
    intensity = float(light.GetIntensityAttr().Get(tc))
    exposure = float(light.GetExposureAttr().Get(tc))
    color = np.array(light.GetColorAttr().Get(tc), dtype=np.float64)
    scale = intensity * 2.0 ** exposure * color
    if light.GetEnableColorTemperatureAttr().Get(tc):
        kelvin = float(light.GetColorTemperatureAttr().Get(tc))
        scale = scale * np.array(UsdLux.BlackbodyTemperatureAsRgb(kelvin), dtype=np.float64)
    diffuse = float(light.GetDiffuseAttr().Get(tc))
    specular = float(light.GetSpecularAttr().Get(tc))
    shadow_attr = prim.GetAttribute("inputs:shadow:enable")
    shadow = shadow_attr.Get(tc) if shadow_attr and shadow_attr.HasAuthoredValue() else None
    return LightInputs(path=str(prim.GetPath()), kind=prim.GetTypeName() or "light",
                       scale=scale * diffuse, normalize=bool(light.GetNormalizeAttr().Get(tc)),
                       diffuse=diffuse, specular=specular, shadow=shadow is None or bool(shadow),
                       base_scale=scale)


def light_input_warnings(inputs: LightInputs) -> list[str]:
    """What prtusd does differently from the authored inputs, one sentence each."""
    out = []
    if inputs.specular != inputs.diffuse and inputs.kind == "DistantLight":
        out.append(f"{inputs.kind} {inputs.path}: inputs:specular ({inputs.specular:g}) differs from "
                   f"inputs:diffuse ({inputs.diffuse:g}); honoured in the SH light (the PRT path), but where "
                   f"the renderer takes the sun sharp its glossy term uses the diffuse multiplier too.")
    if not inputs.shadow:
        where = ("honoured where the renderer takes it sharp (render --sun sharp, or auto for a small sun); in "
                 "the SH light (the PRT path, the bake, T1) " if inputs.kind == "DistantLight" else "")
        out.append(f"{inputs.kind} {inputs.path}: inputs:shadow:enable = false is {where}not supported "
                   "(transfer always holds occlusion): it casts shadows there.")
    return out
