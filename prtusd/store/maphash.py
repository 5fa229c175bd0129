"""Material inputs the transfer hashes read beyond geometry: normal maps (T0) and emission (T1).

- :func:`normal_map_hash`: a mesh's texels are baked about the normal-mapped
  normal (:mod:`prtusd.bake.normalmap`), so its own T0 input hash
  (:func:`prtusd.store.provenance.transfer_input_hash`, through
  :class:`~prtusd.store.provenance.OcclusionIndex`) folds in its materials' normal
  maps: file bytes, reader settings, the ``st`` primvar. None without any, so
  every other prim's hash is as before.
- :func:`emission_parts`: an emitting material's emission (constant, texture),
  part of the materials hash T1 is judged by (T1's emitted term reads it); empty
  for a material that emits nothing, so other hashes stay.

``file_digest(path)`` hashes a texture's bytes (:func:`prtusd.store.provenance.file_digest`).
"""

from __future__ import annotations

import numpy as np

from prtusd.store.digests import digest


def normal_mapped_materials(mesh, materials) -> list[int]:
    """Indices of the materials ``mesh`` binds that carry a ``normal`` texture."""
    materials = list(materials or [])
    return [int(i) for i in np.unique(mesh.face_material)
            if 0 <= i < len(materials) and "normal" in (getattr(materials[int(i)], "textures", None) or {})]


def normal_map_hash(mesh, materials, file_digest) -> str | None:
    """Digest of the normal maps ``mesh``'s materials read, None without any."""
    used = normal_mapped_materials(mesh, materials)
    if not used:
        return None
    parts = []
    for i in used:
        mat = materials[i]
        tex = mat.textures["normal"]
        parts += [mat.st_primvar, file_digest(tex.file), tex.st_primvar, tex.output, tex.source_color_space,
                  np.asarray(tex.scale, np.float64), np.asarray(tex.bias, np.float64),
                  None if tex.st_transform is None else np.asarray(tex.st_transform, np.float64)]
    return digest("normal-map-v1", *parts)


def emission_parts(mat, file_digest) -> tuple:
    """A material's emission for the materials hash; ``()`` for one that emits nothing."""
    tex = (getattr(mat, "textures", None) or {}).get("emissiveColor")
    color = np.asarray(getattr(mat, "emissive_color", np.zeros(3)), np.float64)
    if tex is None and not color.any():
        return ()
    return ("emission", color, None if tex is None else (file_digest(tex.file), tex.output, tex.st_primvar,
                                                          np.asarray(tex.scale), np.asarray(tex.bias)))
