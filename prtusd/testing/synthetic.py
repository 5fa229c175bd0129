"""Hand-made baked stages: transfer textures from closed forms, for tests and benchmarks.

The renderer must be testable without the bake (and against something
independent of it): :func:`write_overlay` writes an overlay layer exactly as
``prtusd bake`` lays it out (docs/conventions.md, "Stage layout after a bake": a UV
primvar named by ``prt:uvPrimvar``, ``PrtTransferAPI``, an EXR with
channels ``sh00…``) whose textures come from a Python function of the
texels' world positions and normals.

Conventions
-----------
- UVs: an existing primvar of the mesh (``st`` by default) is copied to the
  transfer UV primvar, one value per corner; the mesh must not overlap
  itself in that UV space.
- Texel (row ``r``, column ``c``) of an ``R × R`` texture (row 0 = top, as
  OpenImageIO stores it) has its centre at ``u = (c + ½)/R``,
  ``v = 1 − (r + ½)/R``. Covered texels get the surface point whose UV is
  the centre (barycentric interpolation of world positions and normals);
  the others are filled from the nearest covered texel (a dilation to the
  whole texture), so bilinear fetches near chart edges read surface data.
- Transfer functions (:func:`unshadowed`, :func:`sphere_occluded`) follow
  docs/conventions.md's T0: SH of ``V(ω)·max(0, n·ω)``, no albedo, no 1/π.
- Inter-reflection functions (:func:`constant_indirect`, :func:`no_indirect`)
  follow docs/conventions.md's T1: per colour channel the SH of
  ``L_ind(ω)·max(0, n·ω)``, per unit light scale, shape ``(N, k, 3)``;
  ``write_overlay(..., interreflections=...)`` writes them as
  ``<mesh name>.interreflection.exr`` and authors ``prt:interreflection:file``.
- :func:`glossy_figure2` builds the glossy test and benchmark scene (the
  paper's Figure 2 setup): a metallic sphere over a 2-triangle glossy floor
  whose transfer texture holds the sphere's exact shadow.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np
from pxr import Gf, UsdShade

from prtusd.core.errors import PrtError
from prtusd.shmath import sh
from prtusd.shmath.vec import unit
from prtusd.shmath.zonal import clamped_cosine_zonal, rotate_zonal
from prtusd.store import provenance
from prtusd.store.textures import write_sh_texture
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.usd import schema
from prtusd.usd.overlay import author_transfer, author_uv_primvar, create_overlay
from prtusd.usd.stage import open_stage, read_scene
from prtusd.usd.xform import prim_frame

TransferFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``f(positions (N, 3), normals (N, 3)) -> (N, k)`` transfer coefficients."""

InterreflectionFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``f(positions (N, 3), normals (N, 3)) -> (N, k, 3)`` T1 coefficients per unit light scale."""


def unshadowed(bands: int) -> TransferFunction:
    """Transfer of a surface nothing occludes: the clamped cosine rotated to n (exact)."""
    zonal = clamped_cosine_zonal(bands)

    def f(positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
        return rotate_zonal(zonal, normals)

    return f


def constant_indirect(radiance, bands: int) -> InterreflectionFunction:
    """T1 of a constant indirect radiance ``radiance`` (RGB) from every direction (exact).

    ``T1_{·,c} = radiance_c ·`` the clamped cosine rotated to n, so the diffuse
    indirect irradiance ``√(4π)·T1_00`` is ``π·radiance``.
    """
    zonal = clamped_cosine_zonal(bands)
    rgb = np.broadcast_to(np.asarray(radiance, dtype=np.float64), (3,))

    def f(positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
        return rotate_zonal(zonal, normals)[:, :, None] * rgb[None, None, :]

    return f


def no_indirect(bands: int) -> InterreflectionFunction:
    """T1 = 0: nothing is inter-reflected (the 0-bounce frame exactly)."""
    def f(positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
        return np.zeros((positions.shape[0], bands * bands, 3))

    return f


def sphere_occluded(centre, radius: float, bands: int, order: int = 120) -> TransferFunction:
    """Transfer of a surface shadowed by one sphere, by quadrature.

    ``T_i = Σ_q w_q V(ω_q) max(0, n·ω_q) y_i(ω_q)`` over the product
    quadrature of :func:`prtusd.shmath.sh.quadrature` (``order`` high enough that
    the visibility edge is resolved to well under a percent: the
    quadrature's nodes are ≈ π/order apart), V from an exact ray–sphere test.
    """
    centre = np.asarray(centre, dtype=np.float64)
    dirs, weights = sh.quadrature(order)
    basis = sh.eval_basis(dirs, bands)

    def f(positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
        out = np.empty((positions.shape[0], bands * bands))
        for s in range(0, positions.shape[0], 256):
            p = positions[s:s + 256]
            n = normals[s:s + 256]
            oc = centre[None, :] - p                              # (n, 3)
            b = oc @ dirs.T                                       # (n, Q) projection on the ray
            c = np.sum(oc * oc, axis=1, keepdims=True) - radius * radius
            hit = (b > 0) & (b * b - c > 0)
            cos = np.maximum(n @ dirs.T, 0.0)
            out[s:s + 256] = (cos * (~hit) * weights[None, :]) @ basis
        return out

    return f


def sphere_cap_fraction(distance: float, radius: float) -> float:
    """Cosine-weighted share of the hemisphere a sphere straight above hides: ``(r/d)²``."""
    return (radius / distance) ** 2


def rasterize_uv(uv: np.ndarray, triangles: np.ndarray, positions: np.ndarray, normals: np.ndarray,
                 resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface points at the texel centres of a UV layout (image row order).

    Parameters
    ----------
    uv : (C, 2) float
        Per-corner UVs.
    triangles : (T, 3) int
        Corner indices.
    positions, normals : (C, 3) float
        Per-corner world positions and normals.
    resolution : int

    Returns
    -------
    positions : (R, R, 3) float64
    normals : (R, R, 3) float64, unit
    covered : (R, R) bool
        Texels whose centre lies in a triangle (the rest are dilated).
    """
    r = int(resolution)
    cols, rows = np.meshgrid(np.arange(r), np.arange(r))
    centres = np.stack([(cols + 0.5) / r, 1.0 - (rows + 0.5) / r], axis=-1).reshape(-1, 2)
    pos = np.zeros((r * r, 3))
    nrm = np.zeros((r * r, 3))
    covered = np.zeros(r * r, dtype=bool)
    for tri in np.asarray(triangles):
        a, b, c = uv[tri]
        m = np.array([[b[0] - a[0], c[0] - a[0]], [b[1] - a[1], c[1] - a[1]]])
        det = np.linalg.det(m)
        if abs(det) < 1e-14:
            continue
        lo = np.minimum(np.minimum(a, b), c)
        hi = np.maximum(np.maximum(a, b), c)
        cand = np.nonzero(np.all((centres >= lo - 1e-9) & (centres <= hi + 1e-9), axis=1) & ~covered)[0]
        if cand.size == 0:
            continue
        w12 = np.linalg.solve(m, (centres[cand] - a).T).T
        w = np.column_stack([1.0 - w12.sum(axis=1), w12])
        inside = np.all(w >= -1e-9, axis=1)
        idx = cand[inside]
        w = w[inside]
        pos[idx] = w @ positions[tri]
        nrm[idx] = w @ normals[tri]
        covered[idx] = True
    if not covered.any():
        raise PrtError("the UV layout covers no texel centre")
    grid = covered.reshape(r, r)
    src = _dilate_sources(grid)
    pos, nrm = pos[src], nrm[src]
    nrm = unit(nrm)
    return pos.reshape(r, r, 3), nrm.reshape(r, r, 3), grid


def _dilate_sources(covered: np.ndarray) -> np.ndarray:
    """(R·R,) index of the covered texel each texel copies: itself, else a neighbour's, ring by ring."""
    r = covered.shape[0]
    src = np.where(covered.reshape(-1), np.arange(r * r), -1).reshape(r, r)
    while (src < 0).any():
        grown = src.copy()
        for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            shifted = np.full_like(src, -1)
            ys = slice(max(dy, 0), r + min(dy, 0))
            yd = slice(max(-dy, 0), r + min(-dy, 0))
            xs = slice(max(dx, 0), r + min(dx, 0))
            xd = slice(max(-dx, 0), r + min(-dx, 0))
            shifted[yd, xd] = src[ys, xs]
            take = (grown < 0) & (shifted >= 0)
            grown[take] = shifted[take]
        src = grown
    return src.reshape(-1)


def write_overlay(source: str | os.PathLike, out: str | os.PathLike, transfers: dict[str, TransferFunction],
                  *, bands: int, resolution: int = 64, uv_source: str = "st", uv_primvar: str = "prtUV",
                  precision: str = "float",
                  interreflections: dict[str, InterreflectionFunction] | None = None,
                  frame: str = "world") -> Path:
    """Write a baked-looking overlay of ``source`` with hand-made transfer textures.

    Parameters
    ----------
    source, out : path
        The stage and the overlay layer to write beside its textures
        (``<out stem>.textures/<mesh name>.exr``).
    transfers : dict
        Mesh prim path → transfer function; other meshes stay unbaked.
    bands, resolution : int
    uv_source : str
        Primvar of each mesh whose per-corner values become the transfer UVs.
    uv_primvar : str
        Name of the transfer UV primvar written (``prt:uvPrimvar``).
    precision : {"float", "half"}
    interreflections : dict, optional
        Mesh prim path (one of ``transfers``) → T1 function, written as the
        mesh's inter-reflection texture.
    frame : {"world", "object"}
        The frame the textures are stored in (``prt:transfer:frame``): the
        functions give world-frame SH, which ``"object"`` rotates into each
        prim's own frame R (:func:`prtusd.usd.xform.prim_frame`), ``D(Rᵀ)·T``.

    Returns
    -------
    Path
        ``out``.

    The records carry the input hashes a bake of these meshes would record
    (settings ``{}``), so every reader judges the hand-made textures fresh
    until the stage changes.
    """
    out = Path(out)
    scene = read_scene(source)
    by_path = {m.path: m for m in scene.meshes}
    overlay = create_overlay(source, out)
    folder = out.parent / f"{out.stem}.textures"
    index = provenance.OcclusionIndex(scene)
    t0_hashes = {}
    for path in transfers:
        mesh = by_path.get(path)
        uv = mesh.primvars.get(uv_source) if mesh is not None else None
        if uv is not None:
            t0_hashes[path] = provenance.transfer_input_hash(index, mesh, np.asarray(uv[:, :2], np.float32), {},
                                                             frame)
    light, materials = provenance.light_distribution_hash(scene.lights), provenance.materials_hash(scene)
    unknown = sorted(set(interreflections or {}) - set(transfers))
    if unknown:
        raise PrtError(f"{unknown[0]} has an inter-reflection function but no transfer function")
    for path, fn in transfers.items():
        mesh = by_path.get(path)
        if mesh is None:
            raise PrtError(f"{path} is not a mesh of {source}")
        uv = mesh.primvars.get(uv_source)
        if uv is None:
            raise PrtError(f"{path} has no primvar {uv_source!r} to take transfer UVs from")
        uv = np.asarray(uv[:, :2], dtype=np.float64)
        pos, nrm, _ = rasterize_uv(uv, mesh.triangles, mesh.corner_points, mesh.normals.astype(np.float64),
                                   resolution)
        to_frame = sh.rotation_matrix(prim_frame(mesh.local_to_world[:3, :3])[0].T, bands) \
            if frame == "object" else np.eye(bands * bands)
        data = fn(pos.reshape(-1, 3), nrm.reshape(-1, 3)) @ to_frame.T
        data = data.reshape(resolution, resolution, bands * bands)
        stem = path.strip('/').replace('/', '_')
        tex_path = folder / f"{stem}.exr"
        write_sh_texture(tex_path, data.astype(np.float32), bands=bands, precision=precision)
        t1_path = ""
        t1_fn = (interreflections or {}).get(path)
        if t1_fn is not None:
            t1 = np.einsum("ij,njc->nic", to_frame, t1_fn(pos.reshape(-1, 3), nrm.reshape(-1, 3)))
            t1 = t1.reshape(resolution, resolution, bands * bands, 3)
            t1_path = folder / f"{stem}.interreflection.exr"
            write_sh_texture(t1_path, t1.astype(np.float32), bands=bands, kind="interreflection",
                             precision=precision)
        author_uv_primvar(overlay, path, uv_primvar, uv.astype(np.float32), resolution=resolution, padding=0)
        seen = [t0_hashes.get(p) for p in (path, *index.reach(mesh))]
        t1_hash = provenance.interreflection_input_hash(t0_hashes[path], seen, light, materials, {}) if t1_path else ""
        author_transfer(overlay, path, schema.TransferRecord(
            file=str(tex_path), bands=bands, uv_primvar=uv_primvar, samples=1, seed=0,
            input_hash=t0_hashes[path], precision=precision, settings="{}", interreflection_file=str(t1_path),
            interreflection_input_hash=t1_hash, frame=frame))
    return overlay.save()


FIGURE2_SUN = (0.3, 0.5, -0.8)
"""Sun direction of :func:`glossy_figure2`'s sky (light frame = world, +Y up):
behind the sphere as the camera sees it, so the floor mirrors it into view."""


def glossy_figure2(folder: str | os.PathLike, *, bands: int = 5, resolution: int = 64, order: int = 64,
                   sphere_roughness: float = 0.4, sphere_metallic: float = 1.0,
                   floor_roughness: float = 0.35, floor_metallic: float = 1.0,
                   sky_size: tuple[int, int] = (32, 64), sun_radiance: float = 30.0) -> Path:
    """The glossy scene of tests/test_glossy.py and benchmarks/glossy.py, baked synthetically.

    A sphere (radius 0.5, centre 1 above the floor; ``sphere_*`` material,
    gold-coloured, unbaked: unshadowed fallback) over the 2-triangle floor of
    :func:`prtusd.testing.stages.sphere_over_plane` (half-size 2; ``floor_*``
    material, light grey) whose transfer texture (``resolution``², ``bands``)
    is :func:`sphere_occluded` by quadrature of ``order``; lit by a
    procedural sky (:func:`prtusd.testing.meshes.sky_image`, ``sky_size``) whose sun
    (radiance ``sun_radiance`` over a 6° disc) is at :data:`FIGURE2_SUN`; the
    camera of ``sphere_over_plane``.

    Returns
    -------
    Path
        The baked overlay ``folder/figure2_baked.usda``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sky = meshes.write_latlong_exr(folder / "figure2_sky.exr",
                                     meshes.sky_image(*sky_size, sun_dir=FIGURE2_SUN, sun_radiance=sun_radiance,
                                                        sun_angle_deg=6.0))
    stage_path = stagegen.sphere_over_plane(folder / "figure2.usda", environment=sky, roughness=sphere_roughness,
                                            metallic=sphere_metallic, sphere_color=(1.0, 0.78, 0.34),
                                            floor_color=(0.8, 0.8, 0.8))
    stage = open_stage(stage_path)
    floor = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/FloorMat/PreviewSurface"))
    floor.GetInput("roughness").Set(float(floor_roughness))
    floor.GetInput("metallic").Set(float(floor_metallic))
    floor.GetInput("diffuseColor").Set(Gf.Vec3f(0.8, 0.8, 0.8))
    stage.GetRootLayer().Save()
    transfer = sphere_occluded([0.0, 1.0, 0.0], 0.5, bands=bands, order=order)
    return write_overlay(stage_path, folder / "figure2_baked.usda", {"/World/Floor": transfer}, bands=bands,
                         resolution=resolution)
