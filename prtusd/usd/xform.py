"""Transforms as numpy matrices: the column-vector convention of the whole package.

USD's ``GfMatrix4d`` is row-vector (``p' = p M``); everything after
:mod:`prtusd.usd` uses numpy **column-vector** matrices, ``p_world = M @ [p,
1]``, so a USD matrix is transposed once, here (:func:`to_matrix`). Normals
transform by the inverse-transpose (:func:`normal_matrix`, defined for
singular matrices too); directions of lights and environments by the
orthonormal factor of the linear part (:func:`rotation_part`, a reflection
stays a reflection). A prim's own frame, the frame its transfer is stored
in, is the *proper* rotation of its linear part (:func:`prim_frame`).
"""

from __future__ import annotations

import numpy as np


def to_matrix(gf) -> np.ndarray:
    """GfMatrix4d (row-vector) → (4, 4) column-vector numpy matrix."""
    return np.array(gf, dtype=np.float64).T


def normal_matrix(linear: np.ndarray) -> np.ndarray:
    """(3, 3) inverse-transpose of ``linear`` up to a positive factor.

    The cofactor matrix times sign(det): defined for singular transforms too.
    """
    a, b, c = linear[:, 0], linear[:, 1], linear[:, 2]
    cof = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], 1)
    return cof if np.linalg.det(linear) >= 0 else -cof


def rotation_part(linear: np.ndarray) -> np.ndarray:
    """Orthonormal factor of a (3, 3) matrix (polar decomposition by SVD)."""
    u, _s, vt = np.linalg.svd(linear)
    return u @ vt


def prim_frame(linear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, S)`` with ``linear = R @ S``: ``R`` the proper rotation (det +1) of the polar decomposition,
    ``S = Rᵀ · linear`` the rest (symmetric positive semi-definite, or its negative when ``linear``
    mirrors: ``R = −U·Vᵀ``).

    ``R`` is the prim's own frame: a world direction ``d`` has the prim-frame
    coordinates ``Rᵀ d``. Rotating or moving a prim changes ``R`` (and its
    translation) only; scaling changes ``S``; a mirror stays in ``S``.
    """
    linear = np.asarray(linear, dtype=np.float64)
    u, _s, vt = np.linalg.svd(linear)
    r = u @ vt
    if np.linalg.det(r) < 0:
        # A mirror: R = −U·Vᵀ (det +1) and S = −V·Σ·Vᵀ, the unique split that turns with the prim
        # (flipping one singular vector instead would pick an arbitrary axis for a pure reflection).
        r = -r
    return r, r.T @ linear
