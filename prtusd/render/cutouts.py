"""The depth draws of cut and translucent materials (docs/materials.md): which draws, which program.

:func:`masked` says whether a draw's material cuts (``opacityThreshold > 0``) or lets light through
(threshold 0, opacity below 1); :func:`cut_depth_program` is the depth program those draws use
(``glsl/depth_cut.frag`` on the pre-pass's ``mesh.vert`` or the suns' ``sun_depth.vert``), cached
with the delegate's programs. The depth pre-pass and the sun's shadow maps draw every other draw
first with the empty ``depth.frag``, so their depth tests stay early.
"""

from __future__ import annotations


def masked(delegate, index: int) -> bool:
    """Does material ``index`` of ``delegate`` cut or let light through (its depth draws discard)?"""
    mat = delegate.materials[index].material if 0 <= index < len(delegate.materials) else None
    return mat is not None and (mat.cutout or mat.translucent)


def cut_depth_program(delegate, vertex: str = "mesh.vert", aux: bool = True):
    """The depth program of cut and translucent draws (glsl/depth_cut.frag) on ``vertex``."""
    key = ("cut depth", vertex, aux, delegate.shading, delegate.bands, delegate.bounces)
    if key not in delegate._programs:
        defines = dict(delegate.defines, WRITE_AUX=int(aux)) if vertex == "mesh.vert" else {}
        delegate._programs[key] = (delegate.gl.program(vertex, "depth_cut.frag", defines),)
    return delegate._programs[key][0]
