"""Double-sided thin geometry (docs/materials.md, "Double-sided thin geometry").

- The rule: a ``doubleSided`` *open* mesh gets a back-face T0; a closed one (its back faces never show)
  and a single-sided one get none.
- A card whose front faces a wall and whose back is open to the dome: the bake writes the back T0
  (``prt:transfer:backFile``, the record's ``back`` file), ``check`` accepts it, a re-bake keeps it, and
  the renderer's back faces match the reference within 8 % relative RMSE, where reusing the front's
  T0 (the backFile cleared) is far off.
"""

from __future__ import annotations

import math

import numpy as np
from pxr import Sdf

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.bake.transfer import two_sided
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store.record import read_record
from prtusd.testing.meshes import box, plane
from prtusd.tools import check
from prtusd.usd import schema
from prtusd.usd.stage import open_stage, read_scene

KW = dict(width=80, height=60, background="black")


def _card_stage(b):
    """A double-sided card facing +z a little before a wall (its front mostly occluded), a floor, a
    double-sided closed box, a uniform dome; the camera on −z sees the card's back."""
    card = b.material("Card", diffuse_color=(0.8, 0.8, 0.8))
    grey = b.material("Grey", diffuse_color=(0.5, 0.5, 0.5))
    b.mesh("Floor", plane(2.0), material=grey)
    b.mesh("Card", plane(0.5, up_axis="Z", center=(0.0, 0.75, 0.0)), material=card, double_sided=True)
    b.mesh("Wall", box((0.9, 0.9, 0.05)), material=grey, translate=(0.0, 0.9, 0.2), double_sided=True)
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 0.8, -2.6), target=(0.0, 0.6, 0.0))
    return b.save()


def _rel_rmse(frame, ref, mask) -> tuple[float, float]:
    a = frame.color[..., :3].astype(np.float64)[mask]
    b = ref.color[..., :3].astype(np.float64)[mask]
    noise = math.sqrt(np.sum(ref.stderr.astype(np.float64)[mask] ** 2) / np.sum(b ** 2))
    return math.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2)), noise


def test_only_double_sided_open_meshes_get_a_back_face_transfer(stage_builder):
    path = _card_stage(stage_builder("rule.usda"))
    got = {m.path.rsplit("/", 1)[1]: two_sided(m) for m in read_scene(open_stage(str(path))).meshes}
    assert got == {"Floor": False, "Card": True, "Wall": False}      # single-sided; open; closed


def test_card_back_faces_match_the_reference(gl, stage_builder, stage_dir):
    path = _card_stage(stage_builder("card.usda"))
    out = stage_dir / "card_baked.usda"
    settings = bake.BakeSettings.fixed(resolution=32, samples=64, bands=5, jobs=2)
    pipeline.bake_stage(str(path), str(out), settings)
    stage = open_stage(str(out))
    records = {p: schema.read_transfer(stage.GetPrimAtPath(f"/World/{p}")) for p in ("Floor", "Card", "Wall")}
    assert records["Card"].back_file and all(not records[p].back_file for p in ("Floor", "Wall"))
    assert "back" in read_record(out).prims["/World/Card"].files
    again = pipeline.bake_stage(str(path), str(out), settings)
    assert not again.rebaked                                        # fresh: the back T0 is kept too
    assert check.check_stage(str(out)).ok

    ref = reference.render(path, reference.ReferenceSettings(spp=256, jobs=2, model="diffuse", **KW))
    with Renderer(out, RenderSettings(method="diffuse", **KW), None, gl=gl) as r:
        frame = r.render()
    reused = stage_dir / "card_front_only.usda"           # the same bake, the back faces reading T0
    layer = Sdf.Layer.FindOrOpen(str(out))
    layer.GetAttributeAtPath(f"/World/Card.{schema.TRANSFER_BACK_FILE}").default = Sdf.AssetPath("")
    layer.Export(str(reused))
    with Renderer(reused, RenderSettings(method="diffuse", **KW), None, gl=gl) as r:
        front_only = r.render()
    card = [m.path for m in read_scene(open_stage(str(path))).meshes].index("/World/Card")
    mask = frame.aovs["primId"][..., 0] == card
    assert mask.sum() > 500
    err, noise = _rel_rmse(frame, ref, mask)
    wrong, _ = _rel_rmse(front_only, ref, mask)
    assert noise < 0.05                                     # 256 spp: measured 0.040
    assert err < 0.08, (err, noise)
    assert wrong > 0.3, wrong                               # the wall-occluded front T0: far too dark
