"""The prim's own frame, for the hashes: frame-relative reach, the prim's ray offset, what changed.

A mesh's frame is ``(R, S, t)`` (:func:`mesh_frame`; R from
:func:`prtusd.usd.xform.prim_frame`); a world point p is ``Rᵀ(p − t)`` in it
(:func:`prim_points`, which keeps S: scale and mirror). Hashes read
frame-relative coordinates through :func:`quantized`, so the float rounding
of a rigid motion does not change them. :class:`FrameReach` is the
geometric half of :class:`prtusd.store.provenance.OcclusionIndex`: which
meshes a prim's rays can reach, tested in the prim's frame on each other
mesh's own-frame box (so moving a prim together with its reach set changes
nothing), and the prim's ray offset ε, relative to its own box and its
reach set's (far-away geometry changes nothing). :func:`transfer_reasons`
says what changed since a bake. Hashing itself stays in
:mod:`prtusd.store.provenance`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from prtusd.geometry import reach
from prtusd.geometry.raytrace import RAY_OFFSET, ULP_FACTOR
from prtusd.usd.mesh import Mesh
from prtusd.usd.stage import Scene
from prtusd.usd.xform import prim_frame

#: Significant bits kept by :func:`quantized` (positions, relative to their largest magnitude).
QUANTUM_BITS = 20
#: The quantum of unit vectors and of S in hashes.
NORMAL_QUANTUM = 2.0 ** -20
#: Where :func:`quantized` puts the cell edges of positions: at ``(n + 1 − QUANTUM_PHASE)·quantum``, a
#: non-dyadic fraction. USD's float32 points lie on a dyadic grid that holds the half-quantum points
#: ``(n + ½)·quantum`` (one float32 coordinate in 16 in the top binade): plain rounding put those exactly on
#: an edge, and the 1e-16 rounding of a rigid motion flipped them (every rotated copy of a 2,000-vertex
#: sphere read stale). No float32 coordinate sits within 2⁻²⁸ quanta of these edges.
QUANTUM_PHASE = 1.0 / 3.0

#: The reason when a prim moved and not everything within its reach moved with it.
MOVED = "it moved relative to what its rays reach"
#: The reason when a prim's S (scale, shear, mirror) changed: transfer is stored in its frame, S is baked in.
SCALE_CHANGED = "its scale/mirroring changed: re-bake"
#: The reason when the hash differs and no bake record tells why.
T0_DIFFERS = "input hash differs: geometry, transforms, an occluder, the UVs or the settings changed since the bake"


def mesh_frame(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(R, S, t)`` of a mesh's ``local_to_world``: its own frame R (:func:`prtusd.usd.xform.prim_frame`),
    the rest S (scale, mirror) and the translation t. A world point p is ``Rᵀ(p − t)`` in the prim frame."""
    m = np.asarray(mesh.local_to_world, dtype=np.float64)
    r, s = prim_frame(m[:3, :3])
    return r, s, m[:3, 3].copy()


def quantized(values: np.ndarray, quantum: float | None = None, *, phase: float | None = None) -> np.ndarray:
    """``values`` as int64 multiples of a power-of-two ``quantum`` (default ``2^-20`` of their largest
    magnitude, rounded to a power of two): what every frame-relative hash reads, so that the float
    rounding of a rigid motion (about 1e-16 relative) does not change a hash.

    The default (positions: float64 world points of float32 data) puts its cell edges off the dyadic
    grid (:data:`QUANTUM_PHASE`), and so does ``phase`` (the geometry hash's normals, float64
    :attr:`prtusd.usd.mesh.Mesh.normals64`: float32 normals' rounding, up to 0.05 quantum after a generic
    turn, would cross some edge wherever edges are put); otherwise an explicit ``quantum`` (frames, S)
    rounds to the nearest multiple."""
    values = np.asarray(values, dtype=np.float64)
    if quantum is None:
        top = float(np.abs(values).max()) if values.size else 0.0
        quantum = 2.0 ** (round(np.log2(top)) - QUANTUM_BITS) if top > 0 else 1.0
        phase = QUANTUM_PHASE if phase is None else phase
    if phase is not None:
        return np.floor(values / quantum + phase).astype(np.int64)
    return np.rint(values / quantum).astype(np.int64)


def prim_points(mesh: Mesh, frame: tuple | None = None) -> np.ndarray:
    """(P, 3) the mesh's points in a prim frame ``Rᵀ(p − t)`` (its own by default; ``frame`` = (R, t))."""
    r, t = (mesh_frame(mesh)[0::2] if frame is None else frame)
    return (np.asarray(mesh.points, dtype=np.float64) - t) @ r


def box(points: np.ndarray) -> np.ndarray:
    """(2, 3) box of points ((0, 0) for none)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return np.stack([points.min(0), points.max(0)]) if len(points) else np.zeros((2, 3))


CORNERS = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=bool)


def ulp_floor(mesh: Mesh) -> float:
    """64 float32 ulps of the mesh's largest world coordinate (0 for no triangles)."""
    if not mesh.triangle_count:
        return 0.0
    top = float(np.abs(mesh.triangle_positions().astype(np.float32)).max())
    return ULP_FACTOR * float(np.spacing(np.float32(top)))


class FrameReach:
    """Reach sets and ray offsets in each prim's own frame, for one scene (module docs)."""

    def __init__(self, scene: Scene, previous: FrameReach | None = None, changed: set[str] | None = None) -> None:
        self._meshes = {m.path: m for m in scene.meshes}
        self.paths = [m.path for m in scene.meshes]
        # a sequence's next frame (prtusd.store.sequence): what the meshes that did not change had is theirs still
        same = previous is not None and changed is not None and previous.paths == self.paths
        self._prev = previous if same else None
        self.carried = set(self.paths) - set(changed) if same else set()
        self._frames = {m.path: previous._frames[m.path] if m.path in self.carried else mesh_frame(m)[0::2]
                        for m in scene.meshes}
        self._own_box = {m.path: previous._own_box[m.path] if m.path in self.carried else box(prim_points(m))
                         for m in scene.meshes}
        # (M, 8, 3) world corners of every mesh's own-frame box
        self._corners = np.stack([np.where(CORNERS, self._own_box[p][1], self._own_box[p][0]) @ self._frames[p][0].T
                                  + self._frames[p][1] for p in self.paths]) if self.paths else np.zeros((0, 8, 3))
        self._reach: dict[str, list[str]] = {}
        self._eps: dict[str, float] = {}

    def _others_in(self, mesh: Mesh) -> tuple[list[str], np.ndarray]:
        """The other meshes' own-frame boxes as boxes in ``mesh``'s frame: (paths, (M, 2, 3))."""
        r, t = mesh_frame(mesh)[0::2]
        keep = np.array([p != mesh.path for p in self.paths], dtype=bool)
        local = (self._corners[keep] - t) @ r                          # (M', 8, 3) in mesh's frame
        return [p for p in self.paths if p != mesh.path], np.stack([local.min(1), local.max(1)], axis=1)

    def relative_frames(self, mesh: Mesh) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(paths in reach, (K, 9) ``R_mᵀ R_o``, (K, 3) ``R_mᵀ(t_o − t_m)``), quantized (the latter to
        2⁻²⁰ of the prim's extent): where each mesh in reach sits relative to ``mesh``."""
        paths = self.reach(mesh)
        cached = self._meshes.get(mesh.path) is mesh
        rm, tm = self._frames[mesh.path] if cached else mesh_frame(mesh)[0::2]
        own = self._own_box[mesh.path] if cached else box(prim_points(mesh))
        quantum = 2.0 ** (round(np.log2(max(float(np.abs(own).max()), 1e-300))) - QUANTUM_BITS)
        ro = np.array([self._frames[p][0] for p in paths]).reshape(-1, 3, 3)
        to = np.array([self._frames[p][1] for p in paths]).reshape(-1, 3)
        rel_r = quantized(np.einsum("ji,kjl->kil", rm, ro), NORMAL_QUANTUM).reshape(-1, 9)
        return paths, rel_r, quantized((to - tm) @ rm, quantum)

    def _local_mesh(self, mesh: Mesh) -> Mesh:
        r = mesh_frame(mesh)[0]
        return replace(mesh, points=prim_points(mesh), normals=(np.asarray(mesh.normals, np.float64) @ r),
                       normals64=None)

    def _own_margin(self, mesh: Mesh) -> float:
        lo, hi = box(prim_points(mesh))
        return reach.REACH_MARGIN_OFFSETS * max(RAY_OFFSET * float(np.linalg.norm(hi - lo)), ulp_floor(mesh))

    def reach(self, mesh: Mesh) -> list[str]:
        """Paths of the other meshes (scene order) whose boxes ``mesh``'s rays can reach, tested in its frame."""
        cached = self._meshes.get(mesh.path) is mesh
        if cached and mesh.path in self._reach:
            return self._reach[mesh.path]
        paths, boxes = self._others_in(mesh)
        before = self._prev._reach.get(mesh.path) if cached and self._prev and mesh.path in self.carried else None
        if before is not None:       # only the pairs with a changed mesh can answer otherwise
            test = [i for i, p in enumerate(paths) if p not in self.carried]
            mask = np.zeros(len(paths), bool)
            if test:
                mask[test] = reach.reach_mask(self._local_mesh(mesh), boxes[test], self._own_margin(mesh))
            kept = set(before)
            mask |= np.array([p in kept and p in self.carried for p in paths], bool)
        else:
            mask = reach.reach_mask(self._local_mesh(mesh), boxes, self._own_margin(mesh))
        found = [p for p, hit in zip(paths, mask) if hit]
        if cached:
            self._reach[mesh.path] = found
        return found

    def epsilon_of(self, mesh: Mesh) -> float:
        """The prim's hashed ray offset: ``RAY_OFFSET ·`` the diagonal of its own box and its reach set's
        boxes, in its frame (far-away geometry changes nothing). :meth:`ray_offset` adds the float floor."""
        cached = self._meshes.get(mesh.path) is mesh
        if cached and mesh.path in self._eps:
            return self._eps[mesh.path]
        reached = set(self.reach(mesh))
        paths, boxes = self._others_in(mesh)
        parts = [box(prim_points(mesh))] + [b for p, b in zip(paths, boxes) if p in reached]
        lo, hi = np.min([b[0] for b in parts], axis=0), np.max([b[1] for b in parts], axis=0)
        diag = float(np.linalg.norm(hi - lo))
        # Rounded to 24 bits: a rigid motion's float rounding must not change the hash that holds it.
        eps = float(np.float32(RAY_OFFSET * (diag if diag > 0 else 1.0)))
        if cached:
            self._eps[mesh.path] = eps
        return eps

    def ray_offset(self, mesh: Mesh) -> float:
        """The ε the prim's rays use: ``max(epsilon_of, 64 float32 ulps of its largest world coordinate)``
        (the floor guards Embree's float32 rounding; it is not hashed: it only acts far from the origin)."""
        return max(self.epsilon_of(mesh), ulp_floor(mesh))


def transfer_reasons(record, mesh: Mesh, index, uv_digest: str, settings, previous) -> list[str]:
    """What changed since a T0 bake, as far as the record and the bake record (``previous``) tell;
    ``index`` is the scene's :class:`prtusd.store.provenance.OcclusionIndex`, ``uv_digest`` the UVs' hash now."""
    try:
        before = record.settings_dict
    except ValueError:
        before = {}
    now = dict(before if settings is None else settings)
    reasons = []
    changed = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    if changed:
        reasons.append("settings changed: " + ", ".join(f"{k} {before.get(k)!r} -> {now.get(k)!r}"
                                                       for k in changed))
    prev = previous.prims.get(mesh.path) if previous is not None else None
    if prev is None and previous is not None:
        return reasons or baked_elsewhere_reasons(record, mesh, index, uv_digest, previous)
    if prev is None or prev.record.get("input_hash") != record.input_hash:
        return reasons or [T0_DIFFERS]
    geo_now = index.geometry_of(mesh)
    own = geo_now != prev.geometry
    if own and "." not in prev.geometry:
        reasons.append("baked in the world frame by an older prtusd")
    elif own and geo_now.split(".")[-1] != prev.geometry.split(".")[-1]:
        reasons.append(SCALE_CHANGED)
    elif own:
        reasons.append("its geometry changed")
    if not own and not np.allclose(reach.mesh_bounds(mesh), prev.bounds, rtol=0.0, atol=1e-9):
        reasons.append(MOVED)
    if uv_digest != prev.uv_hash:
        reasons.append("its UVs changed")
    new_reach = set(index.reach(mesh))
    box_now = dict(zip(index.paths, index.bounds))
    old_reach = set()
    if not own:
        others = [p for p in (*previous.prims, *previous.occluders) if p != mesh.path]
        if others:
            boxes = np.stack([previous.bounds_of(p) for p in others])
            mask = reach.reach_mask(mesh, boxes, reach.REACH_MARGIN_OFFSETS * previous.epsilon)
            old_reach = {p for p, hit in zip(others, mask) if hit}
    for p in sorted(new_reach | old_reach):
        then = previous.geometry_of(p)
        now_geo = index.geometry.get(p)
        if then != now_geo:
            what = "appeared" if then is None else "was removed" if now_geo is None else "changed"
            reasons.append(f"occluder {p} {what}")
        elif p in new_reach and p not in old_reach:
            reasons.append(f"{p} came within reach")
        elif p in box_now and previous.bounds_of(p) is not None and not np.allclose(
                box_now[p], previous.bounds_of(p), rtol=0.0, atol=1e-9):
            reasons.append(f"occluder {p} moved")
    return reasons or [T0_DIFFERS]


def baked_elsewhere_reasons(record, mesh: Mesh, index, uv_digest: str, previous) -> list[str]:
    """The reasons for a texture baked at another path (a referenced asset: its bake record names the
    asset's path, not the prim's). World boxes of another stage say nothing about this one, so only what
    is frame-free is compared: its own-frame geometry, its UVs and, when the bake saw no other mesh (the
    asset alone), its reach set, all of which then came within reach."""
    src = next((p for p in previous.prims.values() if p.record.get("input_hash") == record.input_hash), None)
    if src is None:
        return [T0_DIFFERS]
    reasons = []
    geo_now = index.geometry_of(mesh)
    if geo_now != src.geometry:
        reasons.append(SCALE_CHANGED if geo_now.split(".")[-1] != src.geometry.split(".")[-1]
                       else "its geometry changed")
    if uv_digest != src.uv_hash:
        reasons.append("its UVs changed")
    alone = len(previous.prims) == 1 and not previous.occluders
    if alone:
        reasons += [f"{p} came within reach (baked alone at {src.path})" for p in sorted(index.reach(mesh))]
    return reasons or [T0_DIFFERS]
