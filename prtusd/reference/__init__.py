"""The Monte Carlo reference: ``prtusd reference``, the ground truth PRT is measured against.

It renders the same scene, camera and material model as the rasterizer by
path tracing with Embree (:mod:`.renderer`: pixels, tiles, the camera's
rays; :mod:`.integrator`: direct light by multiple importance sampling of the
dome and the BRDF, and optionally one bounce; :mod:`.environment`: the dome as
a function of direction and its importance sampler). It reads the stage
through :mod:`prtusd.usd` and never the bake's textures: its difference from a
PRT frame is PRT's own error. It imports nothing from :mod:`prtusd.bake` or
:mod:`prtusd.render`.
"""

from __future__ import annotations

from prtusd.reference.renderer import ReferenceImage, render, render_reference
from prtusd.reference.settings import MAX_SPP, MODELS, ReferenceSettings

__all__ = ["MAX_SPP", "MODELS", "ReferenceImage", "ReferenceSettings", "render", "render_reference"]
