"""Material inputs reach every hash and fingerprint that depends on them (docs/materials.md).

T1's secondary surfaces (:mod:`prtusd.bake.interreflection`) read the albedo and metallic textures
and a ``UsdPrimvarReader`` diffuseColor per hit, so changing any of them changes
:func:`prtusd.store.provenance.materials_hash` (the T1 hash's materials part), and a material with
none of them hashes as it did before they were read. Time-sampled inputs are read at the scene's
time, and a sequence re-judges (and the renderer re-syncs materials) when a cut material animates.
"""

from __future__ import annotations

import numpy as np
import pytest
import OpenImageIO as oiio
from pxr import Sdf, Usd, UsdGeom, UsdShade

from prtusd.bake import BakeSettings, bake_stage
from prtusd.render.sceneindex import SceneIndex
from prtusd.store.provenance import OcclusionIndex, StageInputs, materials_hash
from prtusd.testing import looks
from prtusd.testing.meshes import plane
from prtusd.usd.stage import open_stage, read_scene


def _png(path, value: float) -> str:
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(2, 2, 3, "uint8"))
    out.write_image(np.full((2, 2, 3), round(value * 255), np.uint8))
    out.close()
    return str(path)


def _hash(b) -> str:
    return materials_hash(read_scene(open_stage(str(b.save()))))


def test_a_metallic_texture_changes_the_materials_hash(stage_builder, stage_dir):
    hashes = []
    for name, value in (("a", 0.0), ("b", 1.0)):
        b = stage_builder(f"{name}.usda")
        mat = b.material("Wall", diffuse_color=(0.5, 0.5, 0.5))
        looks.texture_input(b, mat, "metallic", _png(stage_dir / f"m_{name}.png", value), output="r")
        b.mesh("Wall", plane(1.0), material=mat)
        b.dome(intensity=1.0)
        hashes.append(_hash(b))
    assert hashes[0] != hashes[1]


def test_a_primvar_reader_colour_changes_the_materials_hash(stage_builder):
    hashes = []
    for name, color in (("a", (0.9, 0.1, 0.1)), ("b", (0.1, 0.9, 0.1))):
        b = stage_builder(f"{name}.usda")
        mat = b.material("Box")
        looks.primvar_color(b, mat)
        b.mesh("Box", plane(1.0), material=mat, display_color=color)
        b.dome(intensity=1.0)
        hashes.append(_hash(b))
    assert hashes[0] != hashes[1]


def test_time_sampled_material_inputs_are_read_at_the_scene_time(stage_builder):
    b = stage_builder("animated.usda")
    mat = b.material("Card", diffuse_color=(0.8, 0.8, 0.8), opacity=0.6)
    b.mesh("Card", plane(1.0), material=mat)
    b.dome(intensity=1.0)
    sh = UsdShade.Shader(b.stage.GetPrimAtPath(f"{mat}/PreviewSurface"))
    for name, (v1, v2) in {"opacityThreshold": (0.5, 0.7), "roughness": (0.2, 0.9)}.items():
        attr = sh.GetInput(name) or sh.CreateInput(name, Sdf.ValueTypeNames.Float)
        attr.GetAttr().Set(v1, 1.0)
        attr.GetAttr().Set(v2, 2.0)
    stage = open_stage(str(b.save()))
    for time, (threshold, roughness) in ((1.0, (0.5, 0.2)), (2.0, (0.7, 0.9))):
        card = read_scene(stage, time=time).materials[0]
        assert (card.opacity_threshold, card.roughness) == pytest.approx((threshold, roughness)), time


def test_an_animated_cutout_in_a_sequence_is_judged_as_afresh_and_marks_materials_dirty(stage_builder, tmp_path):
    """A card over the floor, opacity 0.6, its opacityThreshold 0.5 (opaque) at 1 and 0.7 (all cut) at 2:
    frame by frame (judgements carried while materials are unchanged) the floor is stale at 2 as judged
    afresh, and the renderer is told the materials changed."""
    b = stage_builder("cut.usda")
    mat = b.material("Card", diffuse_color=(0.8, 0.8, 0.8), opacity=0.6)
    b.mesh("Floor", plane(2.0), material=b.material("Floor"))
    b.mesh("Card", plane(0.5, up_axis="Z", center=(0.0, 0.75, 0.0)), material=mat)
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 0.8, 2.6), target=(0.0, 0.6, 0.0))
    attr = UsdShade.Shader(b.stage.GetPrimAtPath(f"{mat}/PreviewSurface")).CreateInput(
        "opacityThreshold", Sdf.ValueTypeNames.Float).GetAttr()
    attr.Set(0.5, 1.0)
    attr.Set(0.7, 2.0)
    out = tmp_path / "cut_baked.usda"
    bake_stage(str(b.save()), str(out), BakeSettings(resolution=32, samples=8, bands=2, time=1.0))
    stage = Usd.Stage.Open(str(out))
    index = SceneIndex(stage)
    for time in (1.0, 2.0):
        scene, dirty = index.sync(time)
        inputs = StageInputs(stage)
        afresh = inputs.transfer("/World/Floor", inputs.record("/World/Floor"), time).state == "stale"
        floor = next(m for m in scene.meshes if m.path == "/World/Floor")
        assert floor.stale == afresh == (time == 2.0), time
        assert dirty.materials, time
    index.close()


def test_a_cut_meshs_hash_holds_the_st_the_tracer_falls_back_to(stage_builder, stage_dir):
    """The opacity texture reads a primvar ``uv`` the card lacks: the tracer samples ``st`` instead, so
    the card's occlusion-index hash changes with its ``st``, here halved (a power of two, which a
    quantum relative to the values' magnitude, as positions have, would not see)."""
    png = _png(stage_dir / "half.png", 1.0)
    hashes = []
    for name, factor in (("a", 1.0), ("b", 0.5)):
        b = stage_builder(f"{name}.usda")
        mat = b.material("Card")
        looks.texture_input(b, mat, "opacity", png, output="r", st_primvar="uv")
        looks.surface_input(b, mat, "opacityThreshold", 0.5)
        card = b.mesh("Card", plane(0.5, up_axis="Z", center=(0.0, 0.75, 0.0)), material=mat)
        st = UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(card)).GetPrimvar("st")
        st.Set([v * factor for v in st.Get()])
        b.mesh("Floor", plane(2.0))
        b.dome(intensity=1.0)
        index = OcclusionIndex(read_scene(open_stage(str(b.save()))))
        hashes.append(index.geometry["/World/Card"])
    assert hashes[0] != hashes[1]


def test_an_animated_cut_subset_in_a_sequence_is_judged_as_afresh(stage_builder, tmp_path):
    """The card's cut material moves between its faces (GeomSubset indices [0, 1] at 1, [] at 2): the
    floor is stale at 2 frame by frame as judged afresh (no mesh moved, the cut faces did)."""
    b = stage_builder("sub.usda")
    cut = b.material("Cut", opacity=0.2)
    looks.surface_input(b, cut, "opacityThreshold", 0.5)
    b.mesh("Floor", plane(2.0), material=b.material("Floor"))
    card = b.mesh("Card", plane(0.5, up_axis="Z", center=(0.0, 0.75, 0.0)), material=b.material("Opaque"),
                  subsets=[("Cut", [0, 1], cut)])
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 0.8, 2.6), target=(0.0, 0.6, 0.0))
    indices = UsdGeom.Subset(b.stage.GetPrimAtPath(f"{card}/Cut")).GetIndicesAttr()
    indices.Set([0, 1], 1.0)
    indices.Set([], 2.0)
    out = tmp_path / "sub_baked.usda"
    bake_stage(str(b.save()), str(out), BakeSettings(resolution=32, samples=8, bands=2, time=1.0))
    stage = Usd.Stage.Open(str(out))
    index = SceneIndex(stage)
    for time in (1.0, 2.0):
        scene, _ = index.sync(time)
        inputs = StageInputs(stage)
        afresh = inputs.transfer("/World/Floor", inputs.record("/World/Floor"), time).state == "stale"
        floor = next(m for m in scene.meshes if m.path == "/World/Floor")
        assert (floor.stale, afresh) == (time == 2.0, time == 2.0), time
    index.close()
