"""What ``prtusd reference`` is asked for, and the constants of its sampling.

:class:`ReferenceSettings` holds the command's options (checked on
construction: a bad value is a :class:`~prtusd.core.errors.PrtError`). The
keys and streams below fix which random numbers every pixel, path and
bounce draws (counter-based, :mod:`prtusd.shmath.sampling`), so a render does
not depend on tiles, threads or ``jobs``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from prtusd.core.errors import PrtError
from prtusd.shmath.sampling import string_key
from prtusd.store.images import BACKGROUNDS

#: Samples per pixel of ``prtusd reference`` by default.
DEFAULT_SPP = 64
#: Pixels per tile side (fixed: results never depend on it or on ``jobs``).
TILE = 16
#: Paths traced together in one vectorized batch (bounds memory, not results).
BATCH_PATHS = 16384
#: Multiple-importance-sampling heuristics.
HEURISTICS = ("power", "balance")
#: Material models: ``full`` is the shading of docs/conventions.md (what TP/TPFL render);
#: ``diffuse`` shades every material as Lambertian ``albedo/π`` (no Fresnel,
#: no lobe), what ``prtusd render --method diffuse`` renders.
MODELS = ("full", "diffuse")
#: Glossy lobes of the ``full`` model: ``ggx`` is UsdPreviewSurface's GGX microfacet specular
#: (:mod:`prtusd.shmath.ggx`, evaluated exactly, visible-normal sampling); ``phong`` the
#: normalized cosⁿ lobe about r that TP/TPFL render today (:mod:`prtusd.shmath.brdf`), for comparison.
LOBES = ("ggx", "phong")

PIXEL_KEY = string_key("prtusd.reference.pixel")
PATH_KEY = string_key("prtusd.reference.path")
#: A path's key is ``pixel << SAMPLE_BITS | sample``: sample s of pixel p draws the
#: same numbers whatever ``spp`` is (``spp`` ≤ 2^24, pixels < 2^40).
SAMPLE_BITS = 24
MAX_SPP = 1 << SAMPLE_BITS
# Hash streams of the random dimensions (3 uniforms each).
ENV_P, BRDF_P, ENV_Q, BRDF_Q = 10, 20, 30, 40
#: Light j of a kind draws from its strategy's stream + j·LIGHT_STREAM_STEP (the first dome: the stream itself);
#: the suns from the dome's stream + SUN_STREAM + j·LIGHT_STREAM_STEP (2 uniforms each).
LIGHT_STREAM_STEP, SUN_STREAM = 100, 1000


@dataclass
class ReferenceSettings:
    """What ``prtusd reference`` asks for.

    Attributes
    ----------
    width, height : int or None
        Image size as ``prtusd render``: one alone gives the other from the
        camera's aspect; neither gives the render settings' resolution, else
        width 960.
    camera : str or None
        Camera prim path; None: the render settings' camera, else the
        primary camera, else the first, else a framing camera (the
        rasterizer's choice).
    spp : int
        Samples (paths) per pixel.
    bounces : {0, 1}
        0: direct lighting; 1: plus exactly one bounce (:mod:`prtusd.reference.integrator`).
    seed : int
    jobs : int
        Worker threads; 0 uses every core. The image does not depend on it.
    time : float or None
        Time code; None is the stage's default time.
    background : {"dome", "black", "transparent"}
        What shows behind the geometry (the renderer's setting).
    heuristic : {"power", "balance"}
    model : {"full", "diffuse"}
        ``diffuse``: every material as Lambertian albedo/π (:data:`MODELS`).
    lobe : {"ggx", "phong"}
        The glossy lobe of ``model="full"`` (:data:`LOBES`).
    """

    width: int | None = None
    height: int | None = None
    camera: str | None = None
    spp: int = DEFAULT_SPP
    bounces: int = 0
    seed: int = 0
    jobs: int = 0
    time: float | None = None
    background: str = "dome"
    heuristic: str = "power"
    model: str = "full"
    lobe: str = "ggx"

    def validate(self) -> None:
        """PrtError on a value no reference render can use."""
        if int(self.spp) != self.spp or not 1 <= self.spp <= MAX_SPP:
            raise PrtError(f"--spp must be an integer from 1 to {MAX_SPP}, got {self.spp}")
        if self.bounces not in (0, 1):
            raise PrtError(f"--bounces must be 0 or 1, got {self.bounces}")
        if self.background not in BACKGROUNDS:
            raise PrtError(f"unknown background {self.background!r}; choose {', '.join(BACKGROUNDS)}")
        if self.heuristic not in HEURISTICS:
            raise PrtError(f"unknown MIS heuristic {self.heuristic!r}; choose {', '.join(HEURISTICS)}")
        if self.model not in MODELS:
            raise PrtError(f"unknown material model {self.model!r}; choose {', '.join(MODELS)}")
        if self.lobe not in LOBES:
            raise PrtError(f"unknown glossy lobe {self.lobe!r}; choose {', '.join(LOBES)}")
        if self.jobs < 0:
            raise PrtError(f"--jobs must be 0 (every core) or more, got {self.jobs}")

    def workers(self) -> int:
        return self.jobs if self.jobs > 0 else (os.cpu_count() or 1)
