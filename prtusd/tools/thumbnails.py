"""``prtusd inspect --thumbnails DIR``: per baked prim, its AO map and its UV chart layout as PNGs.

Pictures of the bake that an image viewer shows (a 25-channel EXR shows as
noise):

- **AO map** ``<stem>.ao.png``: the transfer texture's DC coefficient
  normalised by its unoccluded value, ``T₀₀ / (√π / 2)`` (the clamped
  cosine's ``c₀ = π·y₀₀``), so open sky is 1 and a contact shadow is dark;
  linear AO written as an sRGB PNG like every prtusd image. An analytic prim
  (no texture: nothing occludes it) is 1 on its charts. A strip under the
  map holds its legend (:mod:`prtusd.store.legend`: the grey ramp from 0 to
  1 and its title), :data:`prtusd.store.legend.BOX_HEIGHT` rows.
- **Chart layout** ``<stem>.charts.png``: each UV chart (triangles joined by
  UV-space edges, :func:`prtusd.geometry.charts.chart_ids`) in its own colour, texel by texel, with
  the texel grid drawn where a texel is at least 4 pixels.

Texels outside every chart are a dark slate grey in both. Texel (r, c) is
``(scale·r … , scale·c …)`` of the PNG, image rows as the textures store them
(row 0 is the top, v near 1: :mod:`prtusd.geometry.gbuffer`); each PNG is at
least :data:`MIN_PIXELS` wide (an integer upscale, nearest). ``<stem>`` is the
prim's texture stem (:func:`prtusd.store.record.texture_stem`: injective, so
two prims never share a file). Files are written atomically; a prim that is
not baked, or whose texture is missing, gets none (``thumbnails: null``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry.charts import chart_ids
from prtusd.geometry.gbuffer import rasterize
from prtusd.store.images import write_image
from prtusd.store.legend import Legend
from prtusd.store.record import texture_stem
from prtusd.store.textures import read_sh_texture
from prtusd.usd import schema
from prtusd.usd.stage import open_stage, read_scene

#: The DC coefficient of the unoccluded clamped cosine, ``∫ max(n·ω, 0) y₀₀ dω = √π / 2``.
UNOCCLUDED_T00 = math.sqrt(math.pi) / 2.0
#: Smallest width of a thumbnail in pixels (textures are upscaled by an integer factor).
MIN_PIXELS = 256
#: The AO map's legend title (its ramp: linear AO 0…1, grey, in a strip under the map).
AO_TITLE = "AO: T00 / unoccluded T00"
#: Colour of texels outside every chart (linear RGB).
EMPTY = (0.02, 0.025, 0.035)


def chart_colours(count: int) -> np.ndarray:
    """(count, 3) linear RGB, distinct hues (golden-ratio steps), mid saturation."""
    h = (np.arange(count) * 0.61803398875) % 1.0
    k = (np.array([5.0, 3.0, 1.0])[None, :] + h[:, None] * 6.0) % 6.0
    rgb = 1.0 - 0.55 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)    # HSV with s 0.55, v 1
    return (rgb ** 2.2).astype(np.float32)


def _upscaled(image: np.ndarray, grid: bool) -> np.ndarray:
    res = image.shape[0]
    scale = max(1, math.ceil(MIN_PIXELS / res))
    big = np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)
    if grid and scale >= 4:
        edge = (np.arange(res * scale) % scale) == 0
        big[edge, :, :3] *= 0.6
        big[:, edge, :3] *= 0.6
    return big


def thumbnails_for(mesh, record: schema.TransferRecord, folder: Path) -> dict[str, str]:
    """Write ``mesh``'s AO map and chart layout (module docs); ``{"ao": path, "charts": path}``."""
    uv = mesh.primvars.get(record.uv_primvar)
    if uv is None:
        raise PrtError(f"{mesh.path} has no UV primvar {record.uv_primvar!r}")
    texture = read_sh_texture(record.file, expect_kind="transfer") if record.file else None
    res = texture.width if texture is not None else int(record.uv_resolution or 64)
    gbuf = rasterize(mesh, np.asarray(uv, np.float64), res)
    empty = np.broadcast_to(np.asarray(EMPTY, np.float32), (res, res, 3))
    if texture is not None:
        dc = texture.data[..., 0] if texture.data.ndim == 3 else texture.data[..., 0, :].mean(-1)
        ao = np.clip(dc / UNOCCLUDED_T00, 0.0, None)
    else:
        ao = np.ones((res, res), np.float32)
    ao_rgb = np.where(gbuf.mask[..., None], np.repeat(ao[..., None], 3, -1), empty)
    charts = chart_ids(mesh.triangles, uv)
    colours = chart_colours(int(charts.max()) + 1 if len(charts) else 1)
    tri = np.where(gbuf.mask, gbuf.triangle, 0)
    chart_rgb = np.where(gbuf.mask[..., None], colours[charts[tri]] if len(charts) else empty, empty)
    stem = texture_stem(mesh.path)
    out = {}
    for name, rgb, grid in (("ao", ao_rgb, False), ("charts", chart_rgb, True)):
        rgba = np.concatenate([rgb, np.ones((res, res, 1), np.float32)], -1).astype(np.float32)
        path = folder / f"{stem}.{name}.png"
        legend = None if grid else Legend(AO_TITLE, 0.0, 1.0, "grey", below=True)
        write_image(path, _upscaled(rgba, grid), "color", legend=legend)
        out[name] = str(path)
    return out


def write_thumbnails(stage_path: str, doc: dict, folder: str, *, time: float | None = None,
                     report: Reporter | None = None) -> dict:
    """Add ``thumbnails`` (``{"ao", "charts"}`` paths, or None) to every mesh of ``inspect``'s ``doc``."""
    report = ensure(report)
    target = Path(folder).absolute()
    target.mkdir(parents=True, exist_ok=True)
    stage = open_stage(stage_path)
    meshes = {m.path: m for m in read_scene(stage, time=time, report=report).meshes}
    for entry in doc["meshes"]:
        entry["thumbnails"] = None
        mesh = meshes.get(entry["path"])
        if mesh is None or entry["prt"] is None or entry["state"] == "missing":
            continue
        record = schema.read_transfer(stage.GetPrimAtPath(entry["path"]))
        if record is None:
            continue
        entry["thumbnails"] = thumbnails_for(mesh, record, target)
    return doc
