"""The cutouts and translucency a mesh's geometry hash folds in (docs/materials.md, "Freshness").

:func:`cut_geometry_hash` is called by :class:`prtusd.store.provenance.OcclusionIndex` for every mesh:
rays pass through cut and translucent texels (:mod:`prtusd.geometry.raytrace`), so what decides which
rays pass is part of the geometry every reaching prim's T0 hash holds. A mesh without cut or
translucent faces keeps its plain geometry hash.
"""

from __future__ import annotations

import numpy as np

from prtusd.store.digests import digest
from prtusd.store.framereach import NORMAL_QUANTUM, quantized


def cut_geometry_hash(geometry: str, mesh, materials, file_digest) -> str:
    """A geometry hash with the cutouts (``opacityThreshold > 0``) of ``mesh``'s faces folded into its
    shape part: which faces are cut, each cut material's threshold, opacity and opacity texture (its
    file's bytes and reader settings), and the ``st`` they are read at; unchanged without cutouts, so
    rays through cut texels make the T0 of every prim reaching it stale when the cutout changes.
    ``file_digest(path)`` hashes a texture's bytes (:func:`prtusd.store.provenance.file_digest`)."""
    materials = list(materials or [])
    cut = sorted(int(i) for i in np.unique(mesh.face_material)
                 if 0 <= i < len(materials) and (getattr(materials[int(i)], "cutout", False)
                                                 or getattr(materials[int(i)], "translucent", False)))
    if not cut:
        return geometry
    parts = []
    for i in cut:
        mat = materials[i]
        tex = mat.textures.get("opacity")
        tex_part = None if tex is None else (tex.output, tex.wrap_s, tex.wrap_t, np.asarray(tex.scale, np.float64),
                                             np.asarray(tex.bias, np.float64), tex.source_color_space,
                                             repr(tex.st_transform), file_digest(tex.file))
        st = mesh.primvars.get(mat.st_primvar, mesh.primvars.get("st"))      # as the tracer reads it
        parts.append((float(mat.opacity_threshold), float(mat.opacity), tex_part,
                      (mesh.face_material == i).astype(np.uint8),
                      None if st is None else quantized(st, NORMAL_QUANTUM)))   # absolute: st is not scale-free
    shape, scale = geometry.split(".", 1)
    return f"{digest('cut-v1', shape, *parts)[:48]}.{scale}"
