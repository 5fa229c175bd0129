"""Double-sided thin geometry (docs/materials.md, "Double-sided thin geometry").

- The rule: a ``doubleSided`` *open* mesh gets a back-face T0; a closed one (its back faces never show)
  and a single-sided one get none.
- A card whose front faces a wall and whose back is open to the dome: the bake writes the back T0
  (``prt:transfer:backFile``, the record's ``back`` file), ``check`` accepts it, a re-bake keeps it, and
  the renderer's back faces match the reference within 8 % relative RMSE, where reusing the front's
  T0 (the backFile cleared) is far off.
- Emission through the bounce: T1's emitted term (``prt:interreflection:emissionFile``) lights a floor
  beside an emissive box under a black dome as the reference's ``bounces=1`` does.
- The bake's cosine through a normal map: an unoccluded floor's T0 is the clamped cosine about the
  mapped normal.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import OpenImageIO as oiio
from pxr import Sdf

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.bake.interreflection import SecondarySurfaces
from prtusd.bake.transfer import two_sided
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath import sh
from prtusd.store import provenance
from prtusd.store.record import read_record
from prtusd.store.textures import read_sh_texture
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
    with Renderer(out, RenderSettings(method="tpfl", **KW), None, gl=gl) as r:
        tpfl = r.render().color
    with Renderer(out, RenderSettings(method="tpfl-texture", **KW), None, gl=gl) as r:   # the card per fragment
        texture_space = r.render().color
        assert "second T0" in dict(r.delegate.texture_space.per_fragment)["/World/Card"]
    np.testing.assert_allclose(texture_space, tpfl, rtol=1e-5, atol=1e-6)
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


# ------------------------------------------------------------------ the bake's cosine through a normal map

def _tilt_png(path, x: float = 0.6) -> str:
    """A constant tangent-space normal (x, 0, √(1 − x²)), 8-bit, encoded (n + 1)/2."""
    px = np.empty((4, 4, 3), np.uint8)
    px[...] = np.round((np.array([x, 0.0, math.sqrt(1.0 - x * x)]) + 1.0) * 127.5).astype(np.uint8)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(4, 4, 3, "uint8"))
    out.write_image(px)
    out.close()
    return str(path)


def _upper_cosine(n: np.ndarray, bands: int, order: int = 400) -> np.ndarray:
    """∫ over the upper hemisphere (y > 0: the floor occludes the rest) of max(n·ω, 0) y_i(ω) dω, by a
    midpoint rule in (cos θ, φ)."""
    c = (np.arange(order) + 0.5) / order
    phi = (np.arange(2 * order) + 0.5) / (2 * order) * 2.0 * np.pi
    cc, pp = np.meshgrid(c, phi, indexing="ij")
    s = np.sqrt(1.0 - cc ** 2)
    dirs = np.stack([s * np.cos(pp), cc, s * np.sin(pp)], axis=-1).reshape(-1, 3)
    w = np.maximum(dirs @ n, 0.0) * (1.0 / order) * (2.0 * np.pi / (2 * order))
    return (sh.eval_basis(dirs, bands) * w[:, None]).sum(axis=0)


def test_the_bake_cosine_follows_the_normal_map(stage_builder, stage_dir):
    """A lone floor whose map tilts every normal 37° toward +x (∂p/∂s): its T0 is the cosine about the
    mapped normal clipped by the floor's own plane (rays below it hit the floor), by quadrature, not
    the cosine about the geometric +y (0.2 away) or the unclipped one (0.09 on T_00). Tolerance 0.03 on
    the texels' mean (64 texels × 256 rays: noise ≈ 0.002): grazing rays below the plane leave from
    the ray offset above it and some escape, which the quadrature does not model (measured 0.018).
    A changed map makes T0 stale (its input hash folds the map in): the re-bake traces it again."""
    b = stage_builder("tilt.usda")
    mat = b.material("Tilt", diffuse_color=(0.5, 0.5, 0.5))
    looks.texture_input(b, mat, "normal", _tilt_png(stage_dir / "tilt.png"), source_color_space="raw",
                        scale=(2, 2, 2, 1), bias=(-1, -1, -1, 0))
    b.mesh("Floor", plane(1.0), material=mat)
    b.dome(intensity=1.0)
    path = b.save()
    out = stage_dir / "tilt_baked.usda"
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=8, samples=256, bands=3, jobs=2))
    baked = open_stage(str(out))
    rec = schema.read_transfer(baked.GetPrimAtPath("/World/Floor"))
    t0 = read_sh_texture(rec.file, expect_kind="transfer").data.reshape(-1, 9)
    got = t0[np.any(t0 != 0.0, axis=1)].mean(axis=0)
    code = np.round((np.array([0.6, 0.0, 0.8]) + 1.0) * 127.5) / 255.0 * 2.0 - 1.0      # what the PNG holds
    tilted = np.array([code[0], code[2], 0.0]) / math.hypot(code[0], code[2])         # x T + z n, T = +x
    want = _upper_cosine(tilted, 3)
    flat = _upper_cosine(np.array([0.0, 1.0, 0.0]), 3)
    assert np.abs(got - want).max() < 0.03, (got, want)                # measured 0.018 (T_11)
    assert np.abs(flat - want).max() > 0.2
    settings = bake.BakeSettings.fixed(resolution=8, samples=256, bands=3, jobs=2)
    assert not pipeline.bake_stage(str(path), str(out), settings).rebaked                   # fresh
    _tilt_png(stage_dir / "tilt.png", 0.5)
    assert pipeline.bake_stage(str(path), str(out), settings).rebaked                       # the map changed


def test_secondary_back_hits_shade_with_the_back_face_transfer(stage_builder):
    """T1's secondary surfaces: a ray meeting the card's back (ω·Ng > 0) shades q with the back-face T0,
    the front with T0 (constant textures 0.2 and 0.9 in T_00 under a unit constant light)."""
    scene = read_scene(open_stage(str(_card_stage(stage_builder("secondary.usda")))))
    g = [m.path for m in scene.meshes].index("/World/Card")
    k, n = 9, len(scene.meshes)
    front, back = np.zeros((4, 4, k), np.float32), np.zeros((4, 4, k), np.float32)
    front[..., 0], back[..., 0] = 0.2, 0.9
    uvs = [None] * n
    uvs[g] = np.full((len(scene.meshes[g].face_vertex_indices), 2), 0.5)
    light = np.zeros((k, 3))
    light[0] = 1.0
    tex, backs = [None] * n, [None] * n
    tex[g], backs[g] = front, back
    surfaces = SecondarySurfaces(scene, tex, uvs, light, 3, back_textures=backs)
    plain = SecondarySurfaces(scene, tex, uvs, light, 3)
    hit = dict(geom=np.array([g, g]), prim=np.array([0, 0]), bary_u=np.array([0.3, 0.3]), bary_v=np.array([0.3, 0.3]),
               ng=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]), dirs=np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    got, old = surfaces.radiance(**hit), plain.radiance(**hit)     # row 0 meets the front, row 1 the back
    assert np.allclose(got[0], old[0]) and np.allclose(got[1] / got[0], 0.9 / 0.2, rtol=0.05), (got, old)
    assert np.allclose(old[1], old[0], rtol=0.05)
