"""UV charts: which triangles of a mesh form one island of its atlas (the ``charts`` views and thumbnails)."""

from __future__ import annotations

import numpy as np


def chart_ids(triangles: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(T,) int chart of each triangle: triangles sharing an edge whose two UV endpoints coincide
    (to 2⁻²⁴) are in one chart; charts are numbered by their first triangle."""
    tri = np.asarray(triangles, np.int64)
    key = np.round(np.asarray(uv, np.float64) * 2 ** 24).astype(np.int64)
    parent = np.arange(len(tri))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    seen: dict[tuple, int] = {}
    for t, corners in enumerate(tri):
        for a, b in ((0, 1), (1, 2), (2, 0)):
            ends = sorted((tuple(key[corners[a]]), tuple(key[corners[b]])))
            edge = (ends[0], ends[1])
            if edge in seen:
                ra, rb = find(seen[edge]), find(t)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
            else:
                seen[edge] = t
    roots = np.array([find(i) for i in range(len(tri))], dtype=np.int64)
    _, ids = np.unique(roots, return_inverse=True)
    return ids.astype(np.int64)
