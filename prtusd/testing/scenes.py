"""In-memory scenes (no USD) for the transfer estimator's tests, and the closed form they are held to.

Built directly as :class:`prtusd.usd.stage.Scene` data, so a test of the
estimator (:func:`prtusd.bake.transfer.transfer_tile`) and of the ray offsets
(:class:`prtusd.geometry.raytrace.Tracer`) depends on no stage reading:

- :func:`make_mesh`: a triangle :class:`prtusd.usd.mesh.Mesh` (one corner per
  triangle vertex; face normals unless per-point ``normals`` are given).
- :func:`plane`: a 2-triangle square floor at ``height``, face normal +Y
  (path ``/Floor``).
- :func:`sphere`: a latitude-longitude triangulated sphere, outward wound,
  with the exact sphere's normals at its points (path ``/Sphere``).
- :func:`make_scene`: those meshes with one default material and a constant
  unit dome, no camera.
- :func:`cap_transfer`: SH coefficients of ``1_cap(ω)·max(0, n·ω)`` for the
  spherical cap a sphere subtends from a point, by quadrature, and the
  per-ray variance of the bake's estimator of them: the reference the floor
  texels under a floating sphere are held to (T0 = c(n) − cap_transfer).

Used by ``tests/test_transfer.py``, ``tests/test_adaptive.py``,
``tests/test_bake.py`` and ``tests/test_interreflection.py``.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath import sampling, sh
from prtusd.shmath.vec import unit
from prtusd.usd.light import DomeLight
from prtusd.usd.material import Material
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene


def make_mesh(path, points, triangles, normals=None, uv=None, double_sided=False) -> Mesh:
    """A triangle mesh: ``points`` (P, 3), ``triangles`` (T, 3) point indices; ``normals`` (P, 3) per point
    (interpolated per corner) or None for each triangle's face normal (right-handed winding); ``uv`` (P, 2)
    per point, the ``st`` primvar, or None."""
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int32)
    fvi = triangles.reshape(-1).astype(np.int32)
    corners = np.arange(len(fvi), dtype=np.int32).reshape(-1, 3)
    if normals is None:
        p = points[triangles]
        fn = unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
        normals = np.repeat(fn, 3, axis=0)
    else:
        normals = np.asarray(normals, dtype=np.float64)[fvi]
    primvars = {} if uv is None else {"st": np.asarray(uv, np.float32)[fvi]}
    return Mesh(path=path, points=points, face_vertex_counts=np.full(len(triangles), 3, np.int32),
                face_vertex_indices=fvi, triangles=corners, tri_face=np.arange(len(triangles), dtype=np.int32),
                normals=normals.astype(np.float32), face_material=np.zeros(len(triangles), np.int32),
                primvars=primvars, double_sided=double_sided, normals64=np.asarray(normals, np.float64))


def plane(half, height=0.0) -> Mesh:
    """The square [−half, half]² in x, z at y = ``height``, two triangles, face normal +Y."""
    pts = [[-half, height, -half], [half, height, -half], [half, height, half], [-half, height, half]]
    # Wound so that the face normal is +Y.
    return make_mesh("/Floor", pts, [[0, 2, 1], [0, 3, 2]])


def sphere(center, radius, n_theta=48, n_phi=96) -> Mesh:
    """A sphere of ``n_theta`` rings × ``n_phi`` segments (degenerate pole triangles dropped), outward wound."""
    center = np.asarray(center, dtype=np.float64)
    th = np.linspace(0, np.pi, n_theta + 1)
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    dirs = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    pts = center + radius * dirs
    tris = []
    for i in range(n_theta):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            c, d = a + n_phi, b + n_phi
            tris += [[a, b, d], [a, d, c]]
    tris = np.array(tris)
    p3 = pts[tris]
    area = np.linalg.norm(np.cross(p3[:, 1] - p3[:, 0], p3[:, 2] - p3[:, 0]), axis=1)
    tris = tris[area > 1e-12]
    # Outward winding check: flip where the face normal points inward.
    p3 = pts[tris]
    fn = np.cross(p3[:, 1] - p3[:, 0], p3[:, 2] - p3[:, 0])
    inward = np.einsum("ij,ij->i", fn, p3.mean(1) - center) < 0
    tris[inward] = tris[inward][:, [0, 2, 1]]
    return make_mesh("/Sphere", pts, tris, normals=dirs)


def make_scene(*meshes, materials=(Material(path=None),), dome=None) -> Scene:
    """A scene of ``meshes`` (mesh g bound to material min(g, last)), by default one default material, a
    constant unit dome, no camera."""
    for g, m in enumerate(meshes):
        m.face_material[:] = min(g, len(materials) - 1)
    return Scene(stage_path="<memory>", meshes=list(meshes), materials=list(materials),
                 dome=dome or DomeLight(path=None, image=None, scale=np.ones(3)), cameras=[])


def cap_transfer(p, n, center, radius, bands, order=96) -> tuple[np.ndarray, np.ndarray]:
    """SH coefficients of 1_cap(w) max(0, n.w) and their per-ray variances.

    The cap is the sphere (``center``, ``radius``) seen from point ``p``;
    ``n`` the unit normal at ``p``. Gauss-Legendre over cos(theta') in
    [cos(alpha), 1] around the cap axis and a uniform rule over phi': the
    integrand is smooth there, so this is exact to float64 rounding for these
    orders (where the cap lies in n's hemisphere: the clamp then never bites).

    Returns
    -------
    mean : (bands²,) float64
        ∫_cap y_i(ω) max(0, n·ω) dω.
    variance : (bands²,) float64
        Var of one ray's term of the estimator X = π·1_cap·y_i with ω ~ cos/π:
        E[X²] − mean² = π ∫_cap y_i² cos − mean². The standard error of an
        N-ray iid estimate is sqrt(variance / N).
    """
    p, n, center = (np.asarray(a, dtype=np.float64) for a in (p, n, center))
    d = center - p
    dist = np.linalg.norm(d)
    axis = d / dist
    cos_a = np.sqrt(1 - (radius / dist) ** 2)
    x, w = np.polynomial.legendre.leggauss(order)
    ct = cos_a + (1 - cos_a) * (x + 1) / 2
    wt = w * (1 - cos_a) / 2
    phi = np.linspace(0, 2 * np.pi, 2 * order, endpoint=False)
    ct, phi = np.meshgrid(ct, phi, indexing="ij")
    weights = (np.broadcast_to(wt[:, None], ct.shape) * (2 * np.pi / phi.shape[1])).ravel()
    st = np.sqrt(1 - ct ** 2)
    t, s = sampling.orthonormal_frames(axis[None])
    dirs = (st * np.cos(phi))[..., None] * t[0] + (st * np.sin(phi))[..., None] * s[0] + ct[..., None] * axis
    dirs = dirs.reshape(-1, 3)
    cos_n = np.maximum(0, dirs @ n)
    y = sh.eval_basis(dirs, bands)
    mean = (weights * cos_n) @ y
    # Estimator X = pi * occluded * y_i with w ~ cos/pi: E[X^2] = pi * integral_cap y_i^2 cos.
    second = np.pi * (weights * cos_n) @ (y ** 2)
    return mean, second - mean ** 2
