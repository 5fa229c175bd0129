"""Debug views of the bake: ``render --aov ao|bands|stale`` (and ``prtusd view``'s ``aov`` command).

Each view is a shading program of its own (``glsl/debug.frag``) that writes one
value per fragment; the frame is drawn without MSAA and without the dome (a
band count or a state is never averaged with its neighbour or the sky) and
read back as an (H, W, 1) float32 AOV:

- ``ao``: ``T₀₀ / (√π/2)``, the transfer's DC coefficient against the
  unoccluded clamped cosine's: 1 where nothing occludes, 0 where everything
  does. A mesh without a texture (analytic, or unbaked) is exactly 1.
- ``bands``: the bands of each mesh's transfer texture (0: none).
- ``charts``: the UV chart of the texel under the fragment, numbered from 1
  per mesh (:func:`prtusd.geometry.charts.chart_ids`: triangles joined by
  UV edges), 0 off every chart; the PNG gives each number its own colour.
  A second channel ``grid`` is the texel grid at magnification: 1 on a
  boundary between the map's texels (the transfer texture's, at its
  resolution; lines about a pixel wide, from the UV's screen-space
  derivatives), fading to 0 as a texel shrinks from 4 to 2 pixels; the PNG
  darkens the chart colour by it.
- ``density``: texels per world unit at the texel under the fragment,
  ``1 / √(world area of a texel)`` from the mesh's G-buffer at its texture
  size: what the bake's ``resolution`` decision aimed at (its ``density`` in
  ``prt:bake:decisions``). The PNG is a heat ramp from 0 to the frame's
  largest value (the EXR holds the values) with a legend
  (:mod:`prtusd.store.legend`) that ticks the densities the decisions
  record (:func:`decided_densities`) on the ramp.
- ``stale``: :data:`STATE_CODES` per mesh, the renderer's own freshness
  (what ``inspect`` and ``check`` say): 0 fresh, 1 stale, 2 unbaked. A
  record whose texture is missing is no state a frame shows: the renderer
  refuses the stage, naming the file (exit 2).

``error`` (``--aov error --reference IMG``, :func:`error_image`) is the
per-pixel difference to a reference frame: ``max_c |Lo_c − ref_c|`` in
linear radiance (a PNG reference is sRGB-decoded), drawn with the colour's
MSAA and dome, a heat ramp up to the largest difference in the PNG.

Background pixels are −1 (their primId is −1; a PNG shows them black). PNGs map the values to colours
(:func:`prtusd.store.images.display_8bit`): ``ao`` grey, ``bands`` and
``stale`` from :data:`prtusd.store.images.DEBUG_PALETTES`.
"""

from __future__ import annotations

import moderngl
import numpy as np

from prtusd.core.errors import PrtError
from prtusd.geometry.charts import chart_ids
from prtusd.geometry.gbuffer import rasterize
from prtusd.render.packing import gl_rows
from prtusd.shmath.color import srgb_decode
from prtusd.store.images import read_image

#: ``DEBUG_VIEW`` of ``glsl/debug.frag`` per view name.
DEBUG_VIEWS = {"ao": 1, "bands": 2, "stale": 3, "charts": 4, "density": 5}
#: The views read from a per-mesh map (:func:`debug_maps`) at the transfer UV.
MAP_VIEWS = ("charts", "density")
#: The ``stale`` view's value per state.
STATE_CODES = {"fresh": 0, "stale": 1, "unbaked": 2}


def debug_values(view: str, scene, stage=None) -> dict[int, float]:
    """``{prim id: value}`` of the per-mesh views (``bands``, ``stale``) for ``scene``'s meshes."""
    out = {}
    for m in scene.meshes:
        if view == "bands":
            out[m.prim_id] = float(m.transfer.bands) if m.transfer is not None and not m.analytic else 0.0
        elif view == "stale":
            if m.stale:
                state = "stale"
            else:
                state = "fresh" if m.transfer is not None or m.analytic else "unbaked"
            out[m.prim_id] = float(STATE_CODES[state])
    return out


def decided_densities(scene) -> list[float]:
    """The texel densities the bake's ``resolution`` decisions record for ``scene``'s baked meshes (distinct,
    ascending): the marks on the ``density`` PNG's legend."""
    out = set()
    for m in scene.meshes:
        try:
            entry = (m.transfer.decisions_dict or {}).get("resolution") if m.transfer is not None else None
        except ValueError:                                   # unreadable decisions: nothing to mark
            entry = None
        if isinstance(entry, dict) and isinstance(entry.get("density"), (int, float)):
            out.add(float(entry["density"]))
    return sorted(out)


def debug_image(view: str, color: np.ndarray, prim: np.ndarray) -> np.ndarray:
    """The view's AOV from the drawn frame: (H, W, 1) float32, −1 where no prim is; ``charts`` (H, W, 2),
    the chart number and the texel grid's weight (0 where no prim is)."""
    covered = prim[..., :1] >= 0
    out = np.where(covered, color[..., :1], -1.0)
    if view == "charts":
        out = np.concatenate([out, np.where(covered, color[..., 1:2], 0.0)], axis=-1)
    return out.astype(np.float32)


def _map(mesh, uv, resolution: int, view: str) -> np.ndarray:
    """(R, R) float32 image rows of the ``charts`` or ``density`` view of one mesh."""
    gbuf = rasterize(mesh, np.asarray(uv, np.float64), resolution)
    if view == "charts":
        charts = chart_ids(mesh.triangles, uv)
        values = np.where(gbuf.mask, charts[np.where(gbuf.mask, gbuf.triangle, 0)] + 1.0, 0.0)
    else:
        area = np.asarray(gbuf.texel_area, np.float64)
        values = np.where(gbuf.mask & (area > 0), np.sqrt(np.reciprocal(np.where(area > 0, area, 1.0))), 0.0)
    return values.astype(np.float32)


class DebugMaps:
    """The per-mesh textures of the map views, made once per mesh content and view (a G-buffer each)."""

    def __init__(self, ctx) -> None:
        self.ctx = ctx
        self._maps: dict[tuple, object] = {}
        self.empty = ctx.texture((1, 1), 1, np.zeros(1, np.float32).tobytes(), dtype="f4")

    def for_scene(self, view: str, scene) -> dict[int, object]:
        """``{prim id: texture}`` of ``view`` (``charts``/``density``) for every baked mesh of ``scene``."""
        out = {}
        for m in scene.meshes:
            if m.transfer is None or m.transfer_uv is None:
                continue
            resolution = int(getattr(m.transfer, "uv_resolution", 0) or 64)
            key = (view, m.fingerprint, resolution)
            if key not in self._maps:
                values = gl_rows(_map(m.mesh, m.transfer_uv, resolution, view)[..., None])
                texture = self.ctx.texture((resolution, resolution), 1, np.ascontiguousarray(values).tobytes(),
                                           dtype="f4")
                texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
                texture.repeat_x = texture.repeat_y = False
                self._maps[key] = texture
            out[m.prim_id] = self._maps[key]
        return out

    def release(self) -> None:
        for texture in self._maps.values():
            texture.release()
        self._maps.clear()
        self.empty.release()


def error_image(color: np.ndarray, reference: str) -> np.ndarray:
    """(H, W, 1) float32 ``max_c |color_c − reference_c|`` (module docs); PrtError when the sizes differ."""
    ref = np.asarray(read_image(reference), np.float32)
    if ref.shape[:2] != color.shape[:2]:
        raise PrtError(f"reference {reference} is {ref.shape[1]}x{ref.shape[0]}, the frame "
                       f"{color.shape[1]}x{color.shape[0]}")
    rgb = ref[..., :3] if ref.shape[-1] >= 3 else np.repeat(ref[..., :1], 3, axis=-1)
    if str(reference).lower().endswith(".png"):
        rgb = srgb_decode(rgb)
    return np.abs(color[..., :3] - rgb).max(axis=-1, keepdims=True).astype(np.float32)
