"""Texels on a right-angled concave crease see half their hemisphere, not none.

A V of two quads meeting at 90°: the texels of one side along the crease
have their surface point on the shared edge. Lifted along that side's
normal, which lies in the other side's plane, a ray origin would land on
the other face, and every ray would hit it at t = 0 (AO 0: a black row, as
it was). The G-buffer moves such edge points just inside their triangle
(:data:`prtusd.geometry.gbuffer.EDGE_INSET`), so the other side blocks
exactly half of the hemisphere (its plane holds the normal: by symmetry of
the clamped cosine, AO = 1/2, a little more as the sides are finite). A box
on a floor, whose side faces meet the floor at the same angle, gets the same.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
from pxr import Usd

from prtusd.geometry.gbuffer import rasterize
from prtusd.store.textures import read_sh_texture
from prtusd.testing.meshes import MeshData, box, plane
from prtusd.testing.stages import StageBuilder
from prtusd.usd.stage import read_scene

PRTUSD = [sys.executable, "-m", "prtusd"]


def _v_side(sign: float) -> MeshData:
    """A 2 × 2 quad from the crease (x = 0, y = 0) up to x = ±1, y = 1, facing into the V."""
    pts = [[0, 0, -1], [0, 0, 1], [1, 1, 1], [1, 1, -1]] if sign > 0 else \
        [[0, 0, 1], [0, 0, -1], [-1, 1, -1], [-1, 1, 1]]
    return MeshData(np.array(pts, float), np.array([4]), np.array([0, 1, 2, 3]))


def _ao_at(tmp_path, name, meshes, path, select):
    b = StageBuilder(tmp_path / f"{name}.usda")
    for mesh_name, data, translate in meshes:
        b.mesh(mesh_name, data, translate=translate)
    b.dome(intensity=1.0)
    b.save()
    out = tmp_path / f"{name}_baked.usda"
    got = subprocess.run([*PRTUSD, "bake", tmp_path / f"{name}.usda", "-o", out, "--resolution", "64",
                          "--samples", "256", "--bands", "2", "--no-analytic"], capture_output=True, text=True)
    assert got.returncode == 0, got.stderr
    stage = Usd.Stage.Open(str(out))
    mesh = next(m for m in read_scene(stage).meshes if m.path == path)
    texture = read_sh_texture(stage.GetPrimAtPath(path).GetAttribute("prt:transfer:file").Get().resolvedPath)
    gbuf = rasterize(mesh, mesh.primvars["prtUV"], texture.width)
    ao = texture.data[..., 0] / (math.sqrt(math.pi) / 2)
    crease, away = select(gbuf)
    assert crease.sum() >= 8 and away.sum() >= 8
    return ao[crease], ao[away]


def test_texels_on_a_right_angled_crease_see_half_the_sky(tmp_path):
    crease, away = _ao_at(tmp_path, "v", [("Right", _v_side(1.0), None), ("Left", _v_side(-1.0), None)],
                          "/World/Left", lambda g: (g.mask & (g.position[..., 1] < 1e-3),
                                                    g.mask & (g.position[..., 1] > 0.95)))
    assert crease.min() > 0.3, crease.min()                         # no black texel on the crease
    assert 0.45 < np.median(crease) < 0.65, np.median(crease)
    assert np.median(away) > np.median(crease)                      # near the rim, more of the sky


def test_contact_texels_of_a_box_on_a_floor_see_half_the_sky(tmp_path):
    crease, away = _ao_at(tmp_path, "box", [("Floor", plane(4.0), None), ("Box", box(0.3), (0.0, 0.3, 0.0))],
                          "/World/Box", lambda g: (g.mask & (np.abs(g.geo_normal[..., 1]) < 0.1)
                                                   & (g.position[..., 1] < 1e-3),
                                                   g.mask & (np.abs(g.geo_normal[..., 1]) < 0.1)
                                                   & (np.abs(g.position[..., 1] - 0.3) < 0.05)))
    assert crease.min() > 0.2 and 0.35 < np.median(crease) < 0.55, (crease.min(), np.median(crease))
    assert np.median(away) > np.median(crease)
