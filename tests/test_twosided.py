"""Double-sided thin geometry (docs/materials.md, "Double-sided thin geometry").

- The rule: a ``doubleSided`` *open* mesh gets a back-face T0; a closed one (its back faces never show)
  and a single-sided one get none.
- A card whose front faces a wall and whose back is open to the dome: the bake writes the back T0
  (``prt:transfer:backFile``, the record's ``back`` file), ``check`` accepts it, a re-bake keeps it, and
  the renderer's back faces match the reference within 8 % relative RMSE, where reusing the front's
  T0 (the backFile cleared) is far off.
- Emission through the bounce: T1's emitted term (``prt:interreflection:emissionFile``) lights a floor
  beside an emissive box under a black dome as the reference's ``bounces=1`` does.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from pxr import Sdf

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.bake.transfer import two_sided
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store import provenance
from prtusd.store.record import read_record
from prtusd.testing import looks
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


# ------------------------------------------------------------------ emission through the bounce

def _glow_stage(b):
    """A grey floor around an emissive box (black diffuse), a black dome: all light is the box's."""
    grey = b.material("Grey", diffuse_color=(0.6, 0.6, 0.6))
    glow = b.material("Glow", diffuse_color=(0.0, 0.0, 0.0))
    looks.surface_input(b, glow, "emissiveColor", (4.0, 2.0, 1.0))
    b.mesh("Floor", plane(1.0), material=grey)
    b.mesh("Patch", box((0.15, 0.15, 0.15)), material=glow, translate=(0.0, 0.15, 0.0))
    b.dome(intensity=0.0)
    b.camera(eye=(0.0, 2.5, 1.2), target=(0.0, 0.0, 0.0))
    return b.save()


def test_emission_reaches_the_floor_through_the_bounce(gl, stage_builder, stage_dir):
    """The floor's light (rings around the box) matches the reference with ``bounces=1`` within the noise
    of both: per ring 3σ of the difference, σ² = σ_ref² + σ_bake², σ_bake ≈ 2σ_ref (64 bake rays per
    texel against 256 reference samples per pixel, about a texel a pixel). Without the emitted term
    the floor is black. A changed emissiveColor changes the hash T1 is judged by."""
    path = _glow_stage(stage_builder("glow.usda"))
    out = stage_dir / "glow_baked.usda"
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=32, samples=64, bands=3, jobs=2,
                                                                      bounces=1))
    baked = open_stage(str(out))
    rec = schema.read_transfer(baked.GetPrimAtPath("/World/Floor"))
    assert rec.emission_file and "emission" in read_record(out).prims["/World/Floor"].files
    assert check.check_stage(str(out)).ok
    kw = dict(KW, bounces=1)
    ref = reference.render(path, reference.ReferenceSettings(spp=256, jobs=2, model="diffuse", **kw))
    with Renderer(out, RenderSettings(method="diffuse", **kw), None, gl=gl) as r:
        frame = r.render()
    dark = stage_dir / "glow_no_emission.usda"
    layer = Sdf.Layer.FindOrOpen(str(out))
    layer.GetAttributeAtPath(f"/World/Floor.{schema.INTERREFLECTION_EMISSION_FILE}").default = Sdf.AssetPath("")
    layer.Export(str(dark))
    with Renderer(dark, RenderSettings(method="diffuse", **kw), None, gl=gl) as r:
        unlit = r.render()
    scene = read_scene(open_stage(str(path)))
    ids = [m.path for m in scene.meshes]
    prim = frame.aovs["primId"][..., 0]
    floor = prim == ids.index("/World/Floor")
    centre = np.argwhere(prim == ids.index("/World/Patch")).mean(axis=0)
    dist = np.linalg.norm(np.argwhere(floor) - centre, axis=1)
    got, want = frame.color[..., :3].astype(np.float64)[floor], ref.color[..., :3].astype(np.float64)[floor]
    se = ref.stderr.astype(np.float64)[floor]
    for lo, hi in ((0, 12), (12, 20), (20, 200)):
        ring = (dist >= lo) & (dist < hi)
        assert ring.sum() > 200
        sigma = math.sqrt(5.0) * math.sqrt(np.sum(se[ring] ** 2)) / ring.sum()
        assert abs(got[ring].mean() - want[ring].mean()) < 3 * sigma, (lo, got[ring].mean(), want[ring].mean(), sigma)
    assert float(unlit.color[..., :3][floor].max()) == 0.0
    brighter = replace(scene, materials=[replace(m, emissive_color=np.array([5.0, 2.0, 1.0]))
                                         if np.any(m.emissive_color) else m for m in scene.materials])
    assert provenance.materials_hash(brighter) != provenance.materials_hash(scene)
