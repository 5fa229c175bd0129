"""Material inputs the transfer hashes read beyond geometry: normal maps (T0) and emission (T1).

- :func:`normal_map_hash`: a mesh's texels are baked about the normal-mapped
  normal (:mod:`prtusd.bake.normalmap`), so its own T0 input hash
  (:func:`prtusd.store.provenance.transfer_input_hash`, through
  :class:`~prtusd.store.provenance.OcclusionIndex`) folds in its materials' normal
  maps: file bytes, reader settings, the ``st`` primvar. None without any, so
  every other prim's hash is as before.
- :func:`material_parts` (with :func:`texture_parts`): what the materials hash
  T1 is judged by reads of a material.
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


def texture_parts(tex, file_digest) -> tuple | None:
    """A texture input's reader settings and its file's bytes, for the materials hash (None: no texture)."""
    return None if tex is None else (
        tex.st_primvar, tex.wrap_s, tex.wrap_t, np.asarray(tex.scale, np.float64),
        np.asarray(tex.bias, np.float64), tex.source_color_space, tex.output,
        np.asarray(tex.fallback, np.float64), file_digest(tex.file))


def material_parts(mat, file_digest) -> tuple:
    """What T1 reads of a material (:func:`prtusd.store.provenance.materials_hash`): its constant inputs, the
    diffuse texture, and where present the metallic texture, a primvar reader's colour and the emission."""
    parts = (np.asarray(mat.diffuse_color, np.float64), texture_parts(mat.diffuse_texture, file_digest),
             float(mat.roughness), float(mat.metallic), float(mat.ior), bool(mat.use_specular_workflow),
             np.asarray(mat.specular_color, np.float64), float(mat.opacity))
    # what T1's hits also read (the metallic texture, a primvar reader's colour); a material without them as before
    metallic, color = (getattr(mat, "textures", None) or {}).get("metallic"), getattr(mat, "color_primvar", None)
    if metallic is not None or color:
        parts = parts + ("t1-inputs", texture_parts(metallic, file_digest), color)
    return parts + emission_parts(mat, file_digest)
