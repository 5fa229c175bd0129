"""``prtusd uv``: the lightmap UVs a bake would make, alone in an overlay layer.

:func:`uv_layer` plans a bake of STAGE (:func:`prtusd.bake.plan.build_plan`,
no rays traced) and authors the UVs the plan chose, as the bake would
(:func:`prtusd.bake.uvs.author_uv`: :data:`prtusd.bake.settings.UV_PRIMVAR`
with ``prt:uv:resolution`` and ``prt:uv:padding``), in an overlay OUT over
STAGE (:mod:`prtusd.usd.overlay`: sublayer, copied stage metadata, written
atomically; STAGE is never written).

- ``resolution`` given: every mesh is packed for it, as ``prtusd bake
  --resolution N`` packs; a bake of OUT at N or more reuses the UVs (at
  fewer texels their padding is too thin, :func:`prtusd.bake.uvs.existing_uv`,
  and it packs again).
- ``resolution`` None: each mesh is packed for the size a default ``prtusd
  bake`` chooses for it (texel density and budget,
  :mod:`prtusd.bake.sizing`), so a default bake of OUT reuses every one.

Meshes whose prtusd UVs on STAGE are packed well enough are kept (listed in
:attr:`UVLayerResult.kept`, nothing authored). Tests build their UV layers
with it too (``resolution`` given).
"""

from __future__ import annotations

from prtusd.bake.plan import build_plan
from prtusd.bake.settings import BakeSettings
from prtusd.bake.uvs import UVLayerResult, author_uv
from prtusd.core.progress import Reporter, ensure
from prtusd.usd.overlay import create_overlay


def uv_layer(stage_path: str, output: str, *, resolution: int | None = None, time: float | None = None,
             report: Reporter | None = None) -> UVLayerResult:
    """Write OUT with the lightmap UVs a bake of STAGE would generate (module docs).

    Raises
    ------
    PrtError
        STAGE missing or unreadable, OUT not a layer name that can be written,
        OUT one of STAGE's layers, charts that fit no atlas.
    """
    report = ensure(report)
    plan = build_plan(stage_path, output, BakeSettings(resolution=resolution, time=time), report=report)
    overlay = create_overlay(stage_path, output)
    generated, kept, sizes = [], [], {}
    for w in plan.work:
        if w.uv is None:
            continue
        sizes[w.path] = int(w.uv.resolution)
        if w.uv.generated:
            author_uv(overlay, w.mesh, w.uv)
            generated.append(w.path)
        else:
            kept.append(w.path)
    overlay.save()
    return UVLayerResult(str(output), len(generated), resolution or 0, generated, kept,
                         list(overlay.opened_instances), sizes)
