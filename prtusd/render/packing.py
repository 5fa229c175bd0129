"""CPU layouts of the shading data: GL row order, coefficient fitting, packed T1, the dome's key.

:func:`gl_rows` flips a texture to GL's upload order, :func:`corner_st` picks
the albedo ``st`` of every corner, :func:`fit_coefficients`
zero-pads or truncates coefficients to the render's band count,
:func:`pack_interreflection` (with :func:`interreflection_layers`) packs T1
for the shaders, and :func:`dome_key` (:func:`lights_key` for a light set) says when the light must be
re-projected. The light's SH itself is :func:`prtusd.shmath.lighting.light_coefficients`'s
and the unshadowed transfer :func:`prtusd.shmath.zonal.unshadowed_transfer`'s.

Conventions
-----------
- SH as in :mod:`prtusd.shmath.sh` (index ``l(l+1)+m``, +Z polar, no
  Condon–Shortley phase); the GLSL of ``glsl/sh.glsl`` evaluates the same
  basis.
- Light (:mod:`prtusd.shmath.lighting`): ``L = scale · project_latlong(image,
  to_world, B)``, (k, 3) RGB, world space; a dome without an image is the
  constant radiance ``scale``, ``L_0 = √(4π)·scale``.
- Transfer textures are given in image row order (row 0 = top = v ≈ 1, as
  :func:`prtusd.store.textures.read_sh_texture` returns them) and uploaded
  *bottom-up* (:func:`gl_rows`), so GL's t = 0 is the image's bottom row and
  the USD ``st`` convention ((0, 0) = lower-left) holds without a flip in
  the shaders.
- :func:`prtusd.shmath.texlookup.sample_st` reproduces GL's ``LINEAR``
  filter with ``CLAMP_TO_EDGE`` at ``st`` on that layout (texel centres at
  ``(i + ½)/W``), so per-vertex shading fetches what a fragment at the
  vertex's UV would.
- Inter-reflection vectors T1 ``(…, k, 3)`` (per unit light scale) are packed
  by :func:`pack_interreflection` into the RGBA layers of
  ``glsl/interreflection.glsl``: one layer ``(T1_00 R, G, B, 0)`` for
  ``method="diffuse"``; ``3·⌈k/4⌉`` layers, channel-major (layer
  ``c·⌈k/4⌉ + j`` = coefficients ``4j … 4j+3`` of channel c), for TP/TPFL.
"""

from __future__ import annotations

import numpy as np

from prtusd.render.methods import by_name
from prtusd.store.provenance import digest
from prtusd.usd.light import DomeLight


def dome_key(dome: DomeLight, bands: int) -> str:
    """A digest of what :func:`prtusd.shmath.lighting.light_coefficients` reads (to re-project only on change)."""
    image = None if dome.image is None else np.asarray(dome.image)
    return digest("dome-sh", int(bands), np.asarray(dome.scale, dtype=np.float64),
                  np.asarray(dome.to_world, dtype=np.float64), image)


def _specular(light):
    inputs = getattr(light, "inputs", None)
    return None if inputs is None else np.asarray(inputs.specular_scale, np.float64)


def _area_key(light) -> str:
    return digest("area", light.shape, np.asarray(light.to_world, np.float64), float(light.radius),
                  float(light.width), float(light.height), float(light.length), light.triangles,
                  bool(light.two_sided), bool(light.normalize), np.asarray(light.scale, np.float64),
                  _specular(light))


def lights_key(lights, bands: int, window: str = "none") -> str:
    """:func:`dome_key` of a light set (every dome; every sun's direction, angle, normalize, scale) and window."""
    parts = [digest(dome_key(light, bands), _specular(light)) if light.kind == "dome" else _area_key(light) if light.kind == "area" else
             digest("sun", np.asarray(light.direction, np.float64), float(light.angle_deg), bool(light.normalize),
                    np.asarray(light.scale, np.float64), _specular(light)) for light in lights.lights]
    return digest("lights-sh", int(bands), window, *parts)


def corner_st(mesh, materials, corners: int) -> np.ndarray:
    """(C, 2) float32 albedo ``st`` per corner: the primvar the mesh's first textured material names,
    else ``st``, else zeros."""
    names = ["st"]
    for idx in np.unique(mesh.face_material):
        mat = materials[int(idx)] if 0 <= idx < len(materials) else None
        if mat is not None and (mat.diffuse_texture is not None or mat.textures):
            names.insert(0, mat.st_primvar)
            break
    for name in names:
        value = mesh.primvars.get(name)
        if value is not None and value.ndim == 2 and value.shape[1] >= 2 and value.shape[0] == corners:
            return np.ascontiguousarray(value[:, :2], dtype=np.float32)
    return np.zeros((corners, 2), dtype=np.float32)


def corner_colors(mesh, materials, corners: int) -> np.ndarray:
    """(C, 3) float32 per-corner diffuseColor of the faces whose material reads it from a primvar
    (:attr:`prtusd.usd.material.Material.color_primvar`); zeros elsewhere."""
    out = np.zeros((corners, 3), np.float32)
    corner_face = np.repeat(np.arange(len(mesh.face_vertex_counts)), mesh.face_vertex_counts)
    for idx in np.unique(mesh.face_material):
        mat = materials[int(idx)] if 0 <= idx < len(materials) else None
        value = mesh.primvars.get(mat.color_primvar) if mat is not None and mat.color_primvar else None
        if value is not None and value.shape == (corners, 3):
            sel = mesh.face_material[corner_face] == idx
            out[sel] = value[sel]
    return out


def gl_rows(image_rows: np.ndarray) -> np.ndarray:
    """Image row order (row 0 = top) → GL upload order (row 0 = bottom, t ≈ 0)."""
    return np.ascontiguousarray(np.asarray(image_rows)[::-1])


def fit_coefficients(data: np.ndarray, k: int) -> np.ndarray:
    """Zero-pad or truncate the last axis of ``data`` to ``k`` coefficients."""
    have = data.shape[-1]
    if have == k:
        return data
    if have > k:
        return data[..., :k]
    pad = np.zeros(data.shape[:-1] + (k - have,), dtype=data.dtype)
    return np.concatenate([data, pad], axis=-1)


def interreflection_layers(k: int, method: str) -> int:
    """RGBA layers of one packed T1 vector (``T1_LAYERS`` of glsl/common.glsl)."""
    return 3 * ((k + 3) // 4) if by_name(method).glossy else 1


def pack_interreflection(t1: np.ndarray, k: int, method: str) -> np.ndarray:
    """T1 ``(…, k', 3)`` → ``(…, 4·layers)`` float32 in the layout of glsl/interreflection.glsl.

    Parameters
    ----------
    t1 : (..., k', 3) array
        Inter-reflection coefficients per colour channel; zero-padded or
        truncated to ``k`` coefficients.
    k : int
        Coefficients of the shaders (B²).
    method : {"diffuse", "tp", "tpfl"}
        A method that is not glossy keeps T1_00 alone (module docs).

    Returns
    -------
    (..., 4·layers) float32
        Layer j is ``out[..., 4j:4j+4]``.
    """
    t1 = np.asarray(t1, dtype=np.float32)
    lead = t1.shape[:-2]
    if not by_name(method).glossy:
        out = np.zeros(lead + (4,), dtype=np.float32)
        out[..., :3] = t1[..., 0, :]
        return out
    vec4s = (k + 3) // 4
    per_channel = fit_coefficients(np.swapaxes(t1, -1, -2), k)          # (..., 3, k)
    out = np.zeros(lead + (3, 4 * vec4s), dtype=np.float32)
    out[..., :k] = per_channel
    return out.reshape(lead + (12 * vec4s,))
