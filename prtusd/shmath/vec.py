"""Vector helpers shared by every layer: the one definition of a unit vector.

:func:`unit` normalizes the last axis. A row of length zero has no
direction: it becomes ``fallback`` (default the zero vector), never NaN. The
dtype of ``v`` is kept (float32 rows are normalized in float32), so callers
that need float64 pass float64.
"""

from __future__ import annotations

import numpy as np


def unit(v: np.ndarray, fallback: np.ndarray | float | None = None) -> np.ndarray:
    """Rows of ``v`` divided by their length; ``fallback`` where the length is 0.

    Parameters
    ----------
    v : (..., 3) array
    fallback : (..., 3) array, (3,) array or scalar, optional
        What a zero row becomes (broadcast against ``v``); default 0.

    Returns
    -------
    (..., 3) array
    """
    v = np.asarray(v)
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = length > 0
    out = v / np.where(ok, length, 1.0)
    return np.where(ok, out, 0.0 if fallback is None else fallback)
