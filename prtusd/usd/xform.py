"""Transforms as numpy matrices: the column-vector convention of the whole package.

USD's ``GfMatrix4d`` is row-vector (``p' = p M``); everything after
:mod:`prtusd.usd` uses numpy **column-vector** matrices, ``p_world = M @ [p,
1]``, so a USD matrix is transposed once, here (:func:`to_matrix`). Normals
transform by the inverse-transpose (:func:`normal_matrix`, defined for
singular matrices too); directions of lights and environments by the
orthonormal factor of the linear part (:func:`rotation_part`, a reflection
stays a reflection).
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
