"""GPU resources of one render mesh: its vertex buffers, its index buffer ordered by material, its draws.

:func:`mesh_buffers` uploads a mesh's corners (positions, normals, transfer
UVs, material ``st``, primvar colours; one vertex per face-vertex corner, as
``glsl/mesh.vert`` reads them) and its triangles sorted by material (stable),
so each material is one :class:`Draw`: a contiguous range of the index
buffer. :class:`MeshResource` holds them with the mesh's transfer textures
(:mod:`prtusd.render.delegate` fills those) and one vertex array per program.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from prtusd.render.sceneindex import RenderMesh
from prtusd.render.uploads import TransferTexture


@dataclass
class Draw:
    material: int
    first: int       # first index in the index buffer
    count: int       # number of indices


@dataclass
class MeshResource:
    rmesh: RenderMesh
    buffers: dict
    index_buffer: object
    draws: list[Draw]
    transfer: TransferTexture | None
    corner_transfer: object | None = None
    transfer_back: TransferTexture | None = None     # a two-sided open mesh's back-face T0
    emission_bounce: TransferTexture | None = None   # T1's emitted term (bounces=1 only)
    interreflection: TransferTexture | None = None   # T1 (bounces=1 only)
    corner_interreflection: object | None = None     # vertex shading's per-corner T1
    vaos: dict = field(default_factory=dict)

    def vao(self, ctx, prog):
        """The vertex array of this mesh for ``prog`` (attributes it lacks are left out)."""
        key = prog.glo
        if key not in self.vaos:
            content = [(buf, fmt, name) for name, (buf, fmt) in self.buffers.items() if name in prog]
            self.vaos[key] = ctx.vertex_array(prog, content, index_buffer=self.index_buffer,
                                              index_element_size=4)
        return self.vaos[key]

    def release(self) -> None:
        for vao in self.vaos.values():
            vao.release()
        for buf, _ in self.buffers.values():
            buf.release()
        self.index_buffer.release()
        for buf in (self.corner_transfer, self.corner_interreflection):
            if buf is not None:
                buf.release()
        if self.emission_bounce is not None:          # not cached: this mesh's own
            self.emission_bounce.texture.release()


def mesh_buffers(ctx, mesh, pos: np.ndarray, nrm: np.ndarray, uv: np.ndarray, st: np.ndarray,
                 colors: np.ndarray) -> tuple[dict, object, list[Draw]]:
    """(attribute name → (buffer, format), index buffer, draws) of ``mesh`` (module docs); the corner arrays
    are (corners, 3) positions and normals, (corners, 2) transfer UVs and ``st``, (corners, 3) colours."""
    buffers = {
        "a_position": (ctx.buffer(np.ascontiguousarray(pos, np.float32).tobytes()), "3f"),
        "a_normal": (ctx.buffer(np.ascontiguousarray(nrm, np.float32).tobytes()), "3f"),
        "a_transfer_uv": (ctx.buffer(np.ascontiguousarray(uv, np.float32).tobytes()), "2f"),
        "a_st": (ctx.buffer(np.ascontiguousarray(st, np.float32).tobytes()), "2f"),
        "a_color": (ctx.buffer(np.ascontiguousarray(colors, np.float32).tobytes()), "3f"),
    }
    tri_mat = mesh.face_material[mesh.tri_face] if mesh.triangle_count else np.zeros(0, np.int32)
    order = np.argsort(tri_mat, kind="stable")
    tris = np.ascontiguousarray(mesh.triangles[order], dtype=np.int32)
    draws = []
    if tris.size:
        mats, starts, counts = np.unique(tri_mat[order], return_index=True, return_counts=True)
        draws = [Draw(int(m), int(s) * 3, int(c) * 3) for m, s, c in zip(mats, starts, counts)]
    index_buffer = ctx.buffer(tris.tobytes() if tris.size else np.zeros(3, np.int32).tobytes())
    return buffers, index_buffer, draws
