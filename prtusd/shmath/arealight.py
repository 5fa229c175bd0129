r"""Area lights (Sphere, Disk, Rect, Cylinder, mesh) as seen from a point: their surface and their SH there.

An area light is read duck-typed (:class:`prtusd.usd.arealights.AreaLight`):
``shape`` (``"sphere"``, ``"disk"``, ``"rect"``, ``"cylinder"``, ``"mesh"``),
``to_world`` ((4, 4) column-vector light → world), the local sizes
``radius``, ``width``, ``height``, ``length``, for a mesh ``triangles``
((T, 3, 3) world corners, counter-clockwise about the emitting normal) and
``two_sided``, and :meth:`radiance` ((3,) the surface's uniform radiance).

The surface (UsdLux)
--------------------
- **rect**: ``width × height`` in the light's XY plane, centred, emitting
  along **−Z** only (one-sided); **disk**: radius ``radius`` in XY, along −Z;
  **sphere**: radius ``radius``, emitting outward; **cylinder**: along the
  light's **X** axis, ``length`` long, radius ``radius``, emitting outward
  from its side (not its end caps); **mesh**: its triangles, along their
  normals (both sides when ``two_sided``).
- :func:`emitter_points` maps uniforms ``u`` (M, 2) in [0, 1)² to points
  on the world surface, their emitting unit normals and area weights ``w``
  with ``mean(w·f(q)) → ∫ f dA`` (uniform in the shape's local parameters;
  the weight carries the transform's area scaling
  ``|det A|·|A^{-T} n|``), so a midpoint grid of ``u`` is a quadrature
  (:func:`emitter_quadrature`, what the SH projection uses) and random ``u``
  an unbiased area sampler (the reference's next-event estimation).
- :func:`emitter_area` is the world emitting area (what ``normalize``
  divides by).

SH at a point
-------------
:func:`area_coefficients` projects the radiance reaching ``point`` from the
light: ``L_i = Σ_q L·w_q·max(0, n_q·(p − q)/|p − q|)/|p − q|²·y_i(ω_q)``, the
solid angle of each element times its radiance (the midpoint rule over the
surface). A sphere with a uniform scale is exact instead: seen from outside
it is a disk of uniform radiance and half-angle ``asin(r/d)``
(:func:`prtusd.shmath.cap.distant_coefficients`); from inside, nothing (one-sided).
This is the PRT approximation of an area light: its light as seen from one
point (the prim's bounding-box centre), treated as distant over the prim.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd.shmath.cap import cap_zonal, distant_coefficients
from prtusd.shmath.sh import eval_basis
from prtusd.shmath.vec import unit
from prtusd.shmath.zonal import rotate_zonal

#: Midpoint-grid size per side of :func:`emitter_quadrature` (64² = 4,096 surface elements).
QUADRATURE_SIDE = 64

#: :func:`area_coefficients_at` takes a coarser grid where a light looks small: the side is
#: ``QUADRATURE_SIDE · (angular radius)/(π/4)``, at least this (a light under 5.6° gets 8² elements).
MIN_SIDE = 8

#: Directions per batch of :func:`area_coefficients_at` (bounds its memory: this × k float64).
_BATCH = 1 << 17

_LOCAL_NORMAL_RECT = np.array([0.0, 0.0, -1.0])


def _affine(light) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(light.to_world, dtype=np.float64)
    return m[:3, :3], m[:3, 3]


def _local(light, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Local points, local unit normals and the local area of a parametric shape."""
    u = np.asarray(u, dtype=np.float64)
    a, b = u[:, 0], u[:, 1]
    n = len(u)
    if light.shape == "rect":
        w, h = float(light.width), float(light.height)
        pts = np.stack([(a - 0.5) * w, (b - 0.5) * h, np.zeros(n)], 1)
        return pts, np.broadcast_to(_LOCAL_NORMAL_RECT, (n, 3)), w * h
    if light.shape == "disk":
        r = float(light.radius) * np.sqrt(a)
        phi = 2.0 * math.pi * b
        pts = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(n)], 1)
        return pts, np.broadcast_to(_LOCAL_NORMAL_RECT, (n, 3)), math.pi * float(light.radius) ** 2
    if light.shape == "sphere":
        z = 1.0 - 2.0 * a
        s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        phi = 2.0 * math.pi * b
        nrm = np.stack([s * np.cos(phi), s * np.sin(phi), z], 1)
        return float(light.radius) * nrm, nrm, 4.0 * math.pi * float(light.radius) ** 2
    if light.shape == "cylinder":
        r, length = float(light.radius), float(light.length)
        phi = 2.0 * math.pi * b
        nrm = np.stack([np.zeros(n), np.cos(phi), np.sin(phi)], 1)
        pts = nrm * r
        pts[:, 0] = (a - 0.5) * length
        return pts, nrm, 2.0 * math.pi * r * length
    raise ValueError(f"unknown area light shape {light.shape!r}")


def _mesh_tables(light) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tri = np.asarray(light.triangles, dtype=np.float64).reshape(-1, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    return tri, unit(cross), area


def emitter_area(light) -> float:
    """The world emitting area (a mesh: its triangles; a shape: through its transform)."""
    if light.shape == "mesh":
        return float(_mesh_tables(light)[2].sum())
    grid = _grid(QUADRATURE_SIDE)
    return float(emitter_points(light, grid)[2].mean())


def emitter_points(light, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, 3) world points, (M, 3) unit emitting normals, (M,) area weights for uniforms ``u`` (module docs)."""
    u = np.asarray(u, dtype=np.float64).reshape(-1, 2)
    if light.shape == "mesh":
        tri, normal, area = _mesh_tables(light)
        total = float(area.sum())
        if total <= 0.0:
            return np.zeros((len(u), 3)), np.zeros((len(u), 3)), np.zeros(len(u))
        cdf = np.cumsum(area) / total
        pick = np.minimum(np.searchsorted(cdf, u[:, 0], side="right"), len(area) - 1)
        lo = np.where(pick > 0, cdf[np.maximum(pick - 1, 0)], 0.0)
        a = np.clip((u[:, 0] - lo) / np.maximum(cdf[pick] - lo, 1e-300), 0.0, 1.0)
        sa = np.sqrt(a)
        b0, b1 = 1.0 - sa, sa * (1.0 - u[:, 1])
        t = tri[pick]
        pts = b0[:, None] * t[:, 0] + b1[:, None] * t[:, 1] + (1.0 - b0 - b1)[:, None] * t[:, 2]
        return pts, normal[pick], np.full(len(u), total)
    A, c = _affine(light)
    pts, nrm, local_area = _local(light, u)
    inv_t = np.linalg.inv(A).T
    scaled = nrm @ inv_t.T                                   # A^{-T} n per row
    weight = local_area * abs(np.linalg.det(A)) * np.linalg.norm(scaled, axis=1)
    return pts @ A.T + c, unit(scaled), weight


def _grid(side: int) -> np.ndarray:
    g = (np.arange(side) + 0.5) / side
    a, b = np.meshgrid(g, g, indexing="ij")
    return np.stack([a.ravel(), b.ravel()], 1)


def emitter_quadrature(light, side: int = QUADRATURE_SIDE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`emitter_points` on a ``side × side`` midpoint grid; the weights sum to the area."""
    pts, nrm, w = emitter_points(light, _grid(side))
    return pts, nrm, w / len(w)


def _uniform_sphere(light) -> tuple[np.ndarray, float] | None:
    """(centre, world radius) of a sphere light under a uniform scale, else None."""
    if light.shape != "sphere":
        return None
    A, c = _affine(light)
    s = np.linalg.svd(A, compute_uv=False)
    if s.max() - s.min() > 1e-9 * max(s.max(), 1e-300):
        return None
    return c, float(light.radius) * float(s[0])


def _half_angle(radius: float, distance: float) -> float:
    """The half-angle of a sphere of ``radius`` seen from ``distance`` > radius: arcsin(r/d), as arccos."""
    return math.acos(math.sqrt(max(0.0, 1.0 - (radius / distance) ** 2)))


def solid_angle(light, point) -> float:
    """The light's solid angle seen from ``point`` (its emitting side; the quadrature's, exact for a sphere)."""
    p = np.asarray(point, dtype=np.float64)
    sphere = _uniform_sphere(light)
    if sphere is not None:
        d = float(np.linalg.norm(sphere[0] - p))
        return 0.0 if d <= sphere[1] else 2.0 * math.pi * (1.0 - math.sqrt(1.0 - (sphere[1] / d) ** 2))
    return float(element_solid_angles(light, p)[1].sum())


def element_solid_angles(light, point, quadrature=None) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) unit directions from ``point`` to the quadrature's elements and (M,) their solid angles."""
    p = np.asarray(point, dtype=np.float64)
    pts, nrm, w = emitter_quadrature(light) if quadrature is None else quadrature
    v = pts - p
    d2 = np.einsum("ij,ij->i", v, v)
    omega = unit(v)
    cos_l = -np.einsum("ij,ij->i", nrm, omega)
    if getattr(light, "two_sided", False):
        cos_l = np.abs(cos_l)
    return omega, w * np.maximum(cos_l, 0.0) / np.maximum(d2, 1e-300)


def area_coefficients(light, point, bands: int) -> np.ndarray:
    """(k,) world SH of the light's radiance reaching ``point``, per unit radiance (module docs)."""
    p = np.asarray(point, dtype=np.float64)
    sphere = _uniform_sphere(light)
    if sphere is not None:
        v = sphere[0] - p
        d = float(np.linalg.norm(v))
        if d <= sphere[1]:
            return np.zeros(bands * bands)
        return distant_coefficients(unit(v[None])[0], _half_angle(sphere[1], d), bands)
    omega, dw = element_solid_angles(light, p)
    keep = dw > 0.0
    if not keep.any():
        return np.zeros(bands * bands)
    return eval_basis(omega[keep], bands).T @ dw[keep]


def area_coefficients_at(light, points, bands: int) -> np.ndarray:
    """(N, k) :func:`area_coefficients` at each of ``points`` (N, 3), in batches.

    The grid's side follows the light's angular radius from each point
    (:data:`MIN_SIDE` … :data:`QUADRATURE_SIDE`: a light looking small gets
    fewer elements); a uniformly scaled sphere is its exact cap at each point.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    k = bands * bands
    out = np.zeros((len(points), k))
    sphere = _uniform_sphere(light)
    if sphere is not None:
        v = sphere[0] - points
        dist = np.linalg.norm(v, axis=1)
        dirs = unit(v)
        for i in np.flatnonzero(dist > sphere[1]):
            out[i] = rotate_zonal(cap_zonal(_half_angle(sphere[1], float(dist[i])), bands), dirs[i][None])[0]
        return out
    pts16 = emitter_quadrature(light, side=16)[0]
    centre = 0.5 * (pts16.min(0) + pts16.max(0))
    radius = float(np.linalg.norm(pts16 - centre, axis=1).max())
    gap = np.maximum(np.linalg.norm(points - centre, axis=1) - radius, 1e-300)
    sides = np.clip(np.ceil(QUADRATURE_SIDE * np.arctan(radius / gap) / (0.25 * math.pi)), MIN_SIDE,
                    QUADRATURE_SIDE).astype(int)
    for side in np.unique(sides):
        idx = np.flatnonzero(sides == side)
        quad = emitter_quadrature(light, side=int(side))
        per = max(1, _BATCH // len(quad[2]))
        for start in range(0, len(idx), per):
            chunk = idx[start:start + per]
            omega, dw = zip(*(element_solid_angles(light, points[i], quad) for i in chunk))
            y = eval_basis(np.concatenate(omega), bands).reshape(len(chunk), -1, k)
            out[chunk] = np.einsum("nmk,nm->nk", y, np.stack(dw))
    return out
