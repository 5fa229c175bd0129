"""The bake's shading normal through a material's normal map (docs/materials.md, "Normal maps").

A texel of a mesh whose material has a tangent-space ``normal`` texture is
baked about the mapped normal ``n'`` at its ``st``, so the transfer's cosine
(T0, and T1's rays) follows the map as the renderer's and the reference's
shading do. The frame is the reference's and Storm's: per triangle T = ∂p/∂s,
B = ∂p/∂t, T made orthogonal to the interpolated normal n, B' = ±n×T on B's
side, ``n' = unit(x T + y B' + z n)``; ``st`` is the material's primvar (else
``st``), interpolated with the texel's barycentrics. Texels of other materials,
or where ``st`` is degenerate, keep n.

:func:`bend_normals` rewrites a G-buffer's ``normal`` in place (once, where the
G-buffer is made: the plan and a worker's context);
:func:`prtusd.store.maphash.normal_map_hash` is what the prim's own T0 input
hash folds in, so that a changed map makes T0 stale (bake, ``check``,
``inspect``, the renderer).
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath.vec import unit
from prtusd.store.maphash import normal_mapped_materials
from prtusd.usd import mattable


def _corner_st(mesh, name: str) -> np.ndarray | None:
    for key in (name, "st"):
        pv = mesh.primvars.get(key)
        if pv is not None and pv.ndim == 2 and pv.shape[1] >= 2 and pv.shape[0] == len(mesh.face_vertex_indices):
            return np.asarray(pv[:, :2], np.float64)
    return None


def bend_normals(scene, mesh, gbuf, tables: dict) -> None:
    """Replace ``gbuf.normal`` by the normal-mapped normal where the texel's material has a normal map.

    ``tables`` caches the scene's :class:`~prtusd.usd.mattable.MaterialTable` (key ``"table"``).
    """
    used = normal_mapped_materials(mesh, scene.materials)
    if not used:
        return
    if "table" not in tables:
        tables["table"] = mattable.material_table(scene.materials)
    table = tables["table"]
    flat = np.flatnonzero(gbuf.mask.ravel())
    tri = gbuf.triangle.reshape(-1)[flat]
    mat = np.asarray(mesh.face_material, np.int64)[np.asarray(mesh.tri_face, np.int64)[tri]]
    normals = gbuf.normal.reshape(-1, 3)
    corners = mesh.triangles[tri]                                               # (n, 3)
    bary = gbuf.bary.reshape(-1, 3)[flat].astype(np.float64)[:, :, None]
    for mi in used:
        sel = np.flatnonzero(mat == mi)
        st = _corner_st(mesh, scene.materials[mi].st_primvar)
        if sel.size == 0 or st is None:
            continue
        c = corners[sel]
        pos, tst = mesh.corner_points[c], st[c]                                 # (s, 3, 3), (s, 3, 2)
        e1, e2 = pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0]
        d1, d2 = tst[:, 1] - tst[:, 0], tst[:, 2] - tst[:, 0]
        det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
        ok = np.abs(det) > 1e-20
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
        tangent = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
        bitangent = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
        n = normals[flat[sel]].astype(np.float64)
        t = tangent - np.einsum("ij,ij->i", tangent, n)[:, None] * n
        ok &= np.einsum("ij,ij->i", t, t) > 0.0
        t = unit(t, n)
        b = np.cross(n, t)
        b *= np.where(np.einsum("ij,ij->i", b, bitangent) < 0.0, -1.0, 1.0)[:, None]
        tn = table.normals(np.full(sel.size, mi), (bary[sel] * tst).sum(axis=1))
        if tn is None:                              # its texture could not be read: the constant (0, 0, 1)
            continue
        bent = unit(tn[:, 0:1] * t + tn[:, 1:2] * b + tn[:, 2:3] * n, n)
        normals[flat[sel[ok]]] = bent[ok].astype(normals.dtype)
    gbuf.normal[...] = normals.reshape(gbuf.normal.shape)
