r"""Which prims a prim's transfer rays can reach: the dependency rule of incremental bakes.

A texel of mesh B at surface point p with shading normal n shoots rays
``o + tω`` with ``ω·n > 0`` and ``t > 0`` (cosine-weighted about n, origin
``o = p + ε·n_g`` lifted to n's side, :mod:`prtusd.geometry.raytrace`). Every point y of
such a ray has ``(y − p)·n > 0``: rays never leave the open half-space above
p's tangent plane. So another mesh A can change B's transfer (T0: occlusion;
T1: what B's rays hit) **only if A's world box meets the half-space above
some point of B**. That is the rule; it is sound for unbounded rays, and it
is what :func:`reach_mask` tests, conservatively, per triangle of B.

The test per triangle
---------------------
A texel's point p lies in one triangle (the G-buffer clamps it there,
:mod:`prtusd.geometry.gbuffer`), ``p = Σ b_i v_i`` with barycentrics b ≥ 0, and its
shading normal is ``N(b)/|N(b)|`` with ``N(b) = Σ b_j n_j`` (corner
normals), or the unit face normal g where N(b) vanishes. For a point x of
A's box,

.. math::

    (x - p)\cdot N(b) = \sum_j b_j\, x\cdot n_j - \sum_{ij} b_i b_j\, v_i\cdot n_j
    \le \max_j S_A(n_j) - \min_{ij} v_i\cdot n_j ,

with ``S_A(d) = max_{x ∈ box A} x·d`` the box's support function (the b_i b_j
are ≥ 0 and sum to 1). If that bound is ≤ ``−margin`` for every triangle of
B, and so is ``S_A(g) − min_i v_i·g`` for the face-normal fallback, no ray of
B can reach A. The bound is exact for flat triangles (a floor sees nothing
entirely below its plane) and loose by the spread of the corner normals on
curved ones (a closed mesh reaches every box around it).

Margin
------
``margin = REACH_MARGIN_OFFSETS · ε`` with ε ≥ 1e-5 · the prim's own size and ≥ 64
float32 ulps of its largest coordinate (:class:`prtusd.store.framereach.FrameReach`,
which runs this test in the prim's own frame): it covers the float32 rounding of
vertices, origins and directions in Embree (directions leave the hemisphere
by at most ~1e-7 rad; ``z = √(1 − u) ≥ 2⁻¹²`` keeps them well inside), so a
box that touches B's plane counts as reachable.

What the rule does not claim: that a reachable box *does* change B's
transfer (a third mesh may hide it). It is a conservative superset, computed
from bounds only, so the same scene always gives the same sets, at bake time
and whenever :mod:`prtusd.store.provenance` recomputes an input hash (for
``inspect``, ``check`` and the renderer).

What it assumes: that a ray's result depends on the triangles along it, not
on how Embree's BVH groups the scene (which every mesh changes). Embree's
triangle test is watertight and its box tests are conservative up to float
rounding; tests/test_pipeline.py checks that an incremental re-bake equals a
fresh bake of the edited stage byte for byte.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath.vec import unit
from prtusd.usd.mesh import Mesh

#: The margin of the half-space test, in ray offsets ε (module docs).
REACH_MARGIN_OFFSETS = 16.0
#: (triangle, box) pairs evaluated at once (memory: about 100 bytes each).
PAIR_CHUNK = 1 << 21


def mesh_bounds(mesh: Mesh) -> np.ndarray:
    """(2, 3) float64 world box ``[lo, hi]`` of the mesh's triangle corners."""
    pts = mesh.corner_points[np.asarray(mesh.triangles, dtype=np.int64).ravel()]
    if len(pts) == 0:
        pts = np.asarray(mesh.points, dtype=np.float64).reshape(-1, 3)
    return np.stack([pts.min(0), pts.max(0)]).astype(np.float64)


def support(bounds: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Support functions ``max_{x ∈ box} x·d`` of boxes along directions.

    Parameters
    ----------
    bounds : (M, 2, 3) float64 boxes ``[lo, hi]``.
    directions : (D, 3) float64.

    Returns
    -------
    (D, M) float64.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    center = 0.5 * (bounds[:, 0] + bounds[:, 1])          # (M, 3)
    half = 0.5 * (bounds[:, 1] - bounds[:, 0])            # (M, 3)
    d = np.asarray(directions, dtype=np.float64)
    return d @ center.T + np.abs(d) @ half.T


def reach_mask(mesh: Mesh, bounds: np.ndarray, margin: float) -> np.ndarray:
    """(M,) bool: can some ray of ``mesh``'s texels reach box m? (module docs)

    Parameters
    ----------
    mesh : Mesh
        B, the mesh whose rays are traced (world space, corner normals).
    bounds : (M, 2, 3) float64
        The boxes of the other meshes (B's own box may be among them; the
        caller decides what to do with it).
    margin : float
        World length; a box within ``margin`` of the half-space counts.
    """
    bounds = np.asarray(bounds, dtype=np.float64).reshape(-1, 2, 3)
    out = np.zeros(len(bounds), dtype=bool)
    tris = np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3)
    if len(bounds) == 0 or len(tris) == 0:
        return out
    corner_pts = mesh.corner_points
    corner_nrm = np.asarray(mesh.normals, dtype=np.float64)
    step = max(64, PAIR_CHUNK // len(bounds))
    for start in range(0, len(tris), step):
        t = tris[start:start + step]
        v = corner_pts[t]                                  # (T, 3, 3) vertices
        n = corner_nrm[t]                                  # (T, 3, 3) corner normals
        g = unit(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]))  # a zero g (no area) reaches every box
        # min_ij v_i·n_j per triangle, and min_i v_i·g
        low_n = np.einsum("tik,tjk->tij", v, n).reshape(len(t), -1).min(1)      # (T,)
        low_g = np.einsum("tik,tk->ti", v, g).min(1)                            # (T,)
        s_n = support(bounds, n.reshape(-1, 3)).reshape(len(t), 3, -1).max(1)   # (T, M)
        s_g = support(bounds, g)                                                # (T, M)
        hit = (s_n - low_n[:, None] > -margin) | (s_g - low_g[:, None] > -margin)
        out |= hit.any(0)
        if out.all():
            break
    return out
