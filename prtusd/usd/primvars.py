"""UV primvars as authored: what ``inspect`` and ``check`` report about a transfer UV primvar.

:func:`read_uv_primvar` reads ``primvars:<name>`` of a mesh prim at a time
code *before* expansion to corners and measures it against the mesh's
topology: an :class:`UvPrimvarInfo` with its type, interpolation, the
element count it addresses (the indices when indexed) against the count the
interpolation needs (corners for faceVarying, points for vertex/varying,
faces for uniform, 1 for constant), whether every index addresses a value,
whether the values are finite, and their range (in [0, 1] up to
:data:`UV_RANGE_TOL`). :meth:`UvPrimvarInfo.to_dict` is its entry in the
``prtusd inspect`` document. It never raises for a bad primvar: a missing
one reads as ``present=False``. The expanded per-corner values the pipeline
uses are :mod:`prtusd.usd.mesh`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pxr import Usd, UsdGeom

UV_RANGE_TOL = 1e-6
"""UVs this far outside [0, 1] still count as inside (float32 round-off)."""


# --------------------------------------------------------------------------
# UV primvars


@dataclass(frozen=True)
class UvPrimvarInfo:
    """An authored UV primvar as USD holds it (before expansion to corners).

    ``count`` is the number of elements the interpolation addresses (the
    indices when the primvar is indexed, else the values); ``expected`` what
    the mesh topology asks for (corners for faceVarying, points for
    vertex/varying, faces for uniform, 1 for constant).
    """

    name: str
    present: bool
    type_name: str = ""
    interpolation: str = ""
    count: int = 0
    expected: int = 0
    indices_ok: bool = True        # every index addresses a value
    finite: bool = True
    minimum: float | None = None
    maximum: float | None = None

    @property
    def length_ok(self) -> bool:
        return self.present and self.count == self.expected and self.indices_ok

    @property
    def in_range(self) -> bool:
        if self.minimum is None or self.maximum is None:
            return True
        return self.minimum >= -UV_RANGE_TOL and self.maximum <= 1.0 + UV_RANGE_TOL

    def to_dict(self) -> dict[str, Any]:
        return {"primvar": self.name, "present": self.present, "type": self.type_name or None,
                "interpolation": self.interpolation or None, "count": self.count,
                "expected": self.expected, "lengthOk": self.length_ok, "finite": self.finite,
                "inRange": self.in_range, "min": self.minimum, "max": self.maximum}


def read_uv_primvar(prim, name: str, time: float | None = None) -> UvPrimvarInfo:
    """The UV primvar ``primvars:<name>`` of a mesh prim, measured against its topology."""
    tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasValue():
        return UvPrimvarInfo(name=name, present=False)
    mesh = UsdGeom.Mesh(prim)
    interp = str(pv.GetInterpolation())
    corners = len(mesh.GetFaceVertexIndicesAttr().Get(tc) or []) if mesh else 0
    expected = {
        "faceVarying": corners,
        "vertex": len(mesh.GetPointsAttr().Get(tc) or []) if mesh else 0,
        "varying": len(mesh.GetPointsAttr().Get(tc) or []) if mesh else 0,
        "uniform": len(mesh.GetFaceVertexCountsAttr().Get(tc) or []) if mesh else 0,
        "constant": 1,
    }.get(interp, corners)
    values = pv.Get(tc)
    arr = np.asarray(values if values is not None else [], dtype=np.float64)
    type_name = str(pv.GetTypeName())
    if arr.ndim != 2 or (arr.size and arr.shape[1] != 2):
        arr = arr.reshape(-1, 2) if arr.size % 2 == 0 else arr.reshape(-1, 1)
    count, indices_ok = len(arr), True
    if pv.IsIndexed():
        idx = np.asarray(pv.GetIndices(tc) or [], dtype=np.int64)
        count = len(idx)
        indices_ok = bool(np.all((idx >= 0) & (idx < len(arr)))) if len(idx) else True
    finite = bool(np.all(np.isfinite(arr)))
    good = arr[np.isfinite(arr)]
    lo = float(good.min()) if good.size else None
    hi = float(good.max()) if good.size else None
    return UvPrimvarInfo(name=name, present=True, type_name=type_name, interpolation=interp,
                         count=count, expected=expected, indices_ok=indices_ok, finite=finite,
                         minimum=lo, maximum=hi)
