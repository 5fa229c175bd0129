"""An instanced asset that a stage-scope bake can keep instanced: an open V trough, one copy above another.

A closed asset (a crate) reaches every mesh around it: its faces' half-spaces
cover all space outside it (:mod:`prtusd.geometry.reach`), so a stage-scope
bake opens every instance of it that has a neighbour. An open asset reaches
only the half-spaces its faces look into. :func:`trough_asset` is such an
asset, a V of two inward-facing quads (each sees the other: self-occlusion);
:func:`trough_set` puts one instance at the top, where no other mesh lies in
reach (a stage-scope bake keeps it instanced), a second under it, which sees
the first (opened), and a floor under both, which sees both.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from prtusd.testing.meshes import MeshData, plane, sky_image, write_latlong_exr
from prtusd.testing.stages import StageBuilder

#: The asset's root prim (defaultPrim, kind ``component``).
TROUGH = "/Trough"
#: (name, translation, rotation about Y in degrees) of the set's instanceable copies: the first, turned and
#: moved off the asset's own frame, has nothing in reach.
TROUGH_COPIES = (("Trough_1", (0.3, 0.0, 0.2), 30.0), ("Trough_2", (0.0, -3.0, 0.0), 0.0))


def _side(sign: float) -> MeshData:
    """One inward-facing side of the V: the quad from the crease (x = 0, y = 0) up to x = ±1,
    y = tan 30°, 30° above the horizontal (a crease of 120°: a right-angled one puts the ray origins of
    its edge texels exactly on the other side's plane, where Embree's float rounding decides)."""
    top = float(np.tan(np.radians(30.0)))
    if sign > 0:
        pts = [[0, 0, -1], [0, 0, 1], [1, top, 1], [1, top, -1]]     # normal (-sin 30°, cos 30°, 0)
    else:
        pts = [[0, 0, 1], [0, 0, -1], [-1, top, -1], [-1, top, 1]]   # normal (sin 30°, cos 30°, 0)
    st = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    return MeshData(np.array(pts, float), np.array([4]), np.array([0, 1, 2, 3]), st=st, st_interpolation="vertex")


def trough_sides() -> list[tuple[str, MeshData]]:
    """``[("Right", …), ("Left", …)]``: the two sides of the V (:func:`_side`)."""
    return [("Right", _side(1.0)), ("Left", _side(-1.0))]


def trough_asset(path: str | os.PathLike) -> Path:
    """``/Trough`` (kind ``component``) with ``/Trough/Geom/Left`` and ``/Trough/Geom/Right``; Y-up."""
    b = StageBuilder(path, root=TROUGH, kind="component")
    look = b.material("Clay", diffuse_color=(0.75, 0.6, 0.45), roughness=0.8)
    geom = b.xform("Geom")
    b.mesh("Right", _side(1.0), parent=geom, material=look)
    b.mesh("Left", _side(-1.0), parent=geom, material=look)
    return b.save()


def trough_set(path: str | os.PathLike, *, asset: str | os.PathLike) -> Path:
    """``/World`` with the instanceable copies :data:`TROUGH_COPIES` of ``asset``, ``/World/Floor`` at y = −5,
    a DomeLight with an off-axis sun (``<stem>_sky.exr`` beside the set) and the primary camera."""
    path = Path(path).absolute()
    sky = write_latlong_exr(path.with_name(f"{path.stem}_sky.exr"), sky_image(32, 64, sun_dir=(0.6, 0.7, 0.3)))
    b = StageBuilder(path, kind="assembly")
    floor = b.material("Floor", diffuse_color=(0.6, 0.6, 0.6), roughness=0.9)
    b.mesh("Floor", plane(3.5, center=(0.0, -5.0, 0.0)), material=floor)
    for name, translate, turn in TROUGH_COPIES:
        b.xform(name, translate=translate, rotate_xyz=(0.0, turn, 0.0), instanceable=True,
                references=[(asset, None)])
    b.dome(intensity=1.0, texture=sky)
    b.camera(eye=(0.0, 1.5, 9.0), target=(0.0, -1.8, 0.0))
    return b.save()
