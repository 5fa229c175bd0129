"""Mesh data and environments in code, for the stage builders, the tests and the benchmarks.

Conventions
-----------
- Geometry helpers (:func:`plane`, :func:`box`, :func:`uv_sphere`,
  :func:`torus`) return :class:`MeshData` in *Y-up* coordinates with USD's
  default ``rightHanded`` winding: polygons are counter-clockwise seen from
  their front (outer) side. :meth:`MeshData.transformed` moves them;
  :func:`up_rotation` is the rotation that turns a Y-up layout into the
  layout of a stage with the given ``upAxis`` (identity for ``"Y"``;
  ``Rx(+90°)`` for ``"Z"``: Y-up ``(x, y, z)`` becomes ``(x, -z, y)``).
- Matrices are numpy *column-vector* matrices (``p_world = M @ [p, 1]``):
  :func:`rot_y` (3, 3) and :func:`rigid` (4, 4) build them.
- :func:`sky_image` is a procedural HDR sky in the latlong convention of
  :mod:`prtusd.shmath.latlong` (light frame, +Y up, row 0 the top);
  :func:`write_latlong_exr` writes it as an RGB OpenEXR with no time stamp,
  so the same image gives the same bytes.

:mod:`prtusd.testing.stages` authors these as USD prims.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import OpenImageIO as oiio

from prtusd.shmath.latlong import latlong_directions

# --------------------------------------------------------------------------
# geometry


@dataclass
class MeshData:
    """Polygon mesh in local coordinates, ready to author as a UsdGeomMesh.

    Attributes
    ----------
    points : (P, 3) float64
    face_vertex_counts : (F,) int
    face_vertex_indices : (C,) int
    normals : (N, 3) float64 or None
        Authored as ``primvars:normals`` with ``normals_interpolation``.
    normals_interpolation : str
    st : (K, 2) float64 or None
        Authored as ``primvars:st`` (``texCoord2f[]``) with ``st_interpolation``.
    st_interpolation : str
    subdivision_scheme : str
        ``"none"`` for polygonal meshes (the helpers' default).
    """

    points: np.ndarray
    face_vertex_counts: np.ndarray
    face_vertex_indices: np.ndarray
    normals: np.ndarray | None = None
    normals_interpolation: str = "vertex"
    st: np.ndarray | None = None
    st_interpolation: str = "vertex"
    subdivision_scheme: str = "none"

    def transformed(self, rotation: np.ndarray | None = None,
                    translation: Sequence[float] | None = None,
                    scale: float = 1.0) -> "MeshData":
        """Points ``p ↦ R (s p) + t``; normals rotated (``R`` must be a rotation)."""
        R = np.eye(3) if rotation is None else np.asarray(rotation, float)
        t = np.zeros(3) if translation is None else np.asarray(translation, float)
        pts = (self.points * scale) @ R.T + t
        nrm = None if self.normals is None else self.normals @ R.T
        return replace(self, points=pts, normals=nrm)


def up_rotation(up_axis: str) -> np.ndarray:
    """(3, 3) rotation from a Y-up layout to a stage with ``up_axis``.

    ``"Y"`` → identity; ``"Z"`` → ``Rx(+90°)``, mapping +Y to +Z and +Z to −Y.
    """
    if up_axis == "Y":
        return np.eye(3)
    if up_axis == "Z":
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    raise ValueError(f"up axis must be 'Y' or 'Z', not {up_axis!r}")


def plane(half_size: float = 1.0, *, up_axis: str = "Y",
          center: Sequence[float] = (0.0, 0.0, 0.0), quad: bool = False) -> MeshData:
    """A square ground plane facing the stage's up axis.

    Two triangle faces (``quad=False``, the paper's minimally tessellated
    floor) or one quad (which the reader fan-triangulates into the same two
    triangles). ``st`` (vertex) spans [0, 1]² over the square, ``st = (0, 0)``
    at the (−x, +z) corner of the Y-up layout so that ``t`` grows toward −z
    (away from a camera on +z). No normals authored: faceted ones are exact.
    """
    s = float(half_size)
    pts = np.array([[-s, 0, s], [s, 0, s], [s, 0, -s], [-s, 0, -s]], float)
    st = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    if quad:
        counts, idx = np.array([4]), np.array([0, 1, 2, 3])
    else:
        counts, idx = np.array([3, 3]), np.array([0, 1, 2, 0, 2, 3])
    mesh = MeshData(pts, counts, idx, st=st, st_interpolation="vertex")
    return mesh.transformed(up_rotation(up_axis), center)


def box(half_extents: Sequence[float] | float = 0.5) -> MeshData:
    """An axis-aligned box centred at the origin: 8 points, 6 quads, faceted."""
    h = np.broadcast_to(np.asarray(half_extents, float), (3,))
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    pts = corners * h
    # point index = 4*(x>0) + 2*(y>0) + (z>0); each quad CCW seen from outside
    faces = [
        [4, 6, 7, 5],  # +x
        [0, 1, 3, 2],  # -x
        [2, 3, 7, 6],  # +y
        [0, 4, 5, 1],  # -y
        [1, 5, 7, 3],  # +z
        [0, 2, 6, 4],  # -z
    ]
    return MeshData(pts, np.full(6, 4), np.array(faces).ravel())


def uv_sphere(radius: float = 1.0, *, segments: int = 32, rings: int = 16,
              normals: bool = True, st: bool = False) -> MeshData:
    """A latitude/longitude sphere centred at the origin, poles on ±Y.

    ``segments`` around, ``rings`` from pole to pole; triangle fans at the
    poles (no degenerate faces), quads elsewhere. ``normals`` authors the
    exact vertex normals ``p / r``; ``st`` authors faceVarying ``st``
    (u around from +Z toward +X, v up from the south pole).
    """
    if segments < 3 or rings < 2:
        raise ValueError("a sphere needs segments >= 3 and rings >= 2")
    theta = np.pi * np.arange(1, rings) / rings            # polar angle of inner rings
    phi = 2 * np.pi * np.arange(segments) / segments
    st_, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring_pts = np.stack([st_ * np.sin(phi), np.repeat(ct, segments, 1),
                         st_ * np.cos(phi)], -1).reshape(-1, 3)
    top, bottom = 0, 1 + (rings - 1) * segments
    unit = np.concatenate([[[0, 1, 0]], ring_pts, [[0, -1, 0]]])

    def ring(r, j):  # point index of ring r (0-based), segment j (wrapped)
        return 1 + r * segments + (j % segments)

    counts, idx, uv = [], [], []
    for j in range(segments):  # north cap: (pole, ring0[j], ring0[j+1]) is CCW from outside
        counts.append(3)
        idx += [top, ring(0, j), ring(0, j + 1)]
        uv += [((j + 0.5) / segments, 1.0), (j / segments, 1 - 1 / rings),
               ((j + 1) / segments, 1 - 1 / rings)]
    for r in range(rings - 2):
        v0, v1 = 1 - (r + 1) / rings, 1 - (r + 2) / rings
        for j in range(segments):
            counts.append(4)
            idx += [ring(r, j), ring(r + 1, j), ring(r + 1, j + 1), ring(r, j + 1)]
            u0, u1 = j / segments, (j + 1) / segments
            uv += [(u0, v0), (u0, v1), (u1, v1), (u1, v0)]
    for j in range(segments):  # south cap
        counts.append(3)
        idx += [bottom, ring(rings - 2, j + 1), ring(rings - 2, j)]
        uv += [((j + 0.5) / segments, 0.0), ((j + 1) / segments, 1 / rings),
               (j / segments, 1 / rings)]
    return MeshData(
        unit * radius, np.array(counts), np.array(idx),
        normals=unit.copy() if normals else None, normals_interpolation="vertex",
        st=np.array(uv) if st else None, st_interpolation="faceVarying")


def torus(major_radius: float = 0.4, minor_radius: float = 0.15, *,
          segments: int = 24, sides: int = 12, normals: bool = True) -> MeshData:
    """A torus around the Y axis centred at the origin, quads, vertex normals."""
    a = 2 * np.pi * np.arange(segments) / segments        # around Y
    b = 2 * np.pi * np.arange(sides) / sides              # around the tube
    ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
    cb, sb = np.cos(b)[None, :], np.sin(b)[None, :]
    radial = (major_radius + minor_radius * cb) * np.ones_like(ca)  # (S, K)
    pts = np.stack([radial * sa, np.broadcast_to(minor_radius * sb, radial.shape),
                    radial * ca], -1).reshape(-1, 3)
    nrm = np.stack([cb * sa, np.broadcast_to(sb, radial.shape), cb * ca * np.ones_like(sb)], -1).reshape(-1, 3)
    i, k = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    p = lambda i_, k_: (i_ % segments) * sides + (k_ % sides)  # noqa: E731
    quads = np.stack([p(i, k), p(i + 1, k), p(i + 1, k + 1), p(i, k + 1)], -1).reshape(-1, 4)
    return MeshData(pts, np.full(len(quads), 4), quads.ravel(),
                    normals=nrm if normals else None, normals_interpolation="vertex")


# --------------------------------------------------------------------------
# environments


def sky_image(height: int = 64, width: int = 128, *,
              sun_dir: Sequence[float] = (0.5, 0.6, 0.35),
              sun_radiance: float = 60.0, sun_angle_deg: float = 4.0,
              zenith: Sequence[float] = (0.25, 0.45, 1.0),
              horizon: Sequence[float] = (0.9, 0.95, 1.0),
              ground: Sequence[float] = (0.25, 0.22, 0.2)) -> np.ndarray:
    """A procedural HDR sky in the latlong convention, light frame (+Y up).

    Above the horizon the radiance blends from ``horizon`` to ``zenith`` with
    ``sqrt(y)``; below it is the constant ``ground``. A sun of angular radius
    ``sun_angle_deg`` around ``sun_dir`` adds ``sun_radiance`` to every texel
    whose centre falls inside it (with a one-texel soft edge).

    Returns
    -------
    (height, width, 3) float32 linear radiance, row 0 = top (+Y).
    """
    d = latlong_directions(height, width)
    y = d[..., 1:2]
    sky = np.where(y > 0,
                   np.asarray(horizon) + (np.asarray(zenith) - horizon) * np.sqrt(np.clip(y, 0, 1)),
                   np.asarray(ground, float))
    s = np.asarray(sun_dir, float)
    s = s / np.linalg.norm(s)
    ang = np.degrees(np.arccos(np.clip(d @ s, -1, 1)))
    texel_deg = 180.0 / height
    sun = np.clip((sun_angle_deg - ang) / texel_deg + 0.5, 0, 1)[..., None]
    return (sky + sun_radiance * sun).astype(np.float32)


def write_latlong_exr(path: str | os.PathLike, image: np.ndarray, *, half: bool = True) -> Path:
    """Write ``image`` (H, W, 3) as an RGB OpenEXR (half float unless ``half=False``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.ascontiguousarray(image, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"latlong image must be (H, W, 3), not {img.shape}")
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, "half" if half else "float")
    spec.channelnames = ("R", "G", "B")
    spec.attribute("compression", "zip")
    # OpenImageIO stamps a DateTime unless it is set empty: keep bytes deterministic.
    spec.attribute("DateTime", "")
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), spec):
        raise OSError(f"cannot write {path}: {oiio.geterror()}")
    ok = out.write_image(img)
    out.close()
    if not ok:
        raise OSError(f"cannot write {path}: {out.geterror()}")
    return path


def rot_y(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rigid(R: np.ndarray, t: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, t
    return m
