"""T1's materials hash covers every material input T1 reads on the hit surfaces (docs/materials.md).

T1's secondary surfaces (:mod:`prtusd.bake.interreflection`) read the albedo and metallic textures
and a ``UsdPrimvarReader`` diffuseColor per hit, so changing any of them changes
:func:`prtusd.store.provenance.materials_hash` (the T1 hash's materials part), and a material with
none of them hashes as it did before they were read.
"""

from __future__ import annotations

import numpy as np
import pytest
import OpenImageIO as oiio

from prtusd.store.provenance import materials_hash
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
    from pxr import Sdf, UsdShade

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
