"""Debug views of the bake: ``render --aov ao|bands|stale`` (and ``prtusd view``'s ``aov`` command).

Each view is a shading program of its own (``glsl/debug.frag``) that writes one
value per fragment; the frame is drawn without MSAA and without the dome (a
band count or a state is never averaged with its neighbour or the sky) and
read back as an (H, W, 1) float32 AOV:

- ``ao``: ``T₀₀ / (√π/2)``, the transfer's DC coefficient against the
  unoccluded clamped cosine's: 1 where nothing occludes, 0 where everything
  does. A mesh without a texture (analytic, or unbaked) is exactly 1.
- ``bands``: the bands of each mesh's transfer texture (0: none).
- ``stale``: :data:`STATE_CODES` per mesh, the renderer's own freshness
  (what ``inspect`` and ``check`` say): 0 fresh, 1 stale, 2 unbaked. A
  record whose texture is missing is no state a frame shows: the renderer
  refuses the stage, naming the file (exit 2).

Background pixels are −1 (their primId is −1; a PNG shows them black). PNGs map the values to colours
(:func:`prtusd.store.images.display_8bit`): ``ao`` grey, ``bands`` and
``stale`` from :data:`prtusd.store.images.DEBUG_PALETTES`.
"""

from __future__ import annotations

#: ``DEBUG_VIEW`` of ``glsl/debug.frag`` per view name.
DEBUG_VIEWS = {"ao": 1, "bands": 2, "stale": 3}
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
