"""T1's light hashes hold where the bake sees the area lights from (the scene's box centre, docs/lights.md).

A far mesh that no prim reaches moves the scene's centre and so the area light's SH the bake's T1 is
baked against: the floor's T1 light hashes (object and world frame) change with it, and a stage
without area lights hashes as before whatever the centre.
"""

from __future__ import annotations

import numpy as np

from prtusd.shmath.lighting import light_coefficients
from prtusd.store.provenance import t1_light_inputs
from prtusd.testing.arealights import area_light
from prtusd.testing.meshes import box, plane
from prtusd.usd import schema
from prtusd.usd.stage import open_stage, read_scene


def _scene(stage_builder, name: str, far: float | None, rect: bool = True):
    b = stage_builder(f"{name}.usda")
    b.mesh("Floor", plane(1.0))
    b.mesh("Box", box(0.2), translate=(0.0, 0.2, 0.0))
    if far is not None:
        b.mesh("Far", box(0.05), translate=(far, 0.0, 0.0))
    if rect:
        area_light(b, "RectLight", "Rect", translate=(0.0, 2.0, 0.0), facing=(0.0, -1.0, 0.0), width=1.0, height=1.0)
    else:
        b.dome(intensity=1.0)
    return read_scene(open_stage(str(b.save())))


def _hashes(scene):
    floor = next(m for m in scene.meshes if m.path == "/World/Floor")
    deps = ["/World/Floor", "/World/Box"]
    return [t1_light_inputs(scene, floor, deps, frame) for frame in (schema.FRAME_OBJECT, schema.FRAME_WORLD)]


def test_a_far_mesh_that_moves_the_scene_centre_changes_the_t1_light_hashes(stage_builder):
    near, far = _scene(stage_builder, "near", 5.0), _scene(stage_builder, "far", 50.0)
    assert not np.allclose(near.lights.centre, far.lights.centre)
    # what T1 is baked against differs ...
    assert np.abs(light_coefficients(near.lights, 3, unit=True) - light_coefficients(far.lights, 3, unit=True)).max() > 1e-3
    # ... and so do its hashes (the materials part, of the floor's reach, does not)
    (obj_a, world_a), (obj_b, world_b) = _hashes(near), _hashes(far)
    assert obj_a[1] == obj_b[1]
    assert (obj_a[0], obj_a[2]) != (obj_b[0], obj_b[2])
    assert world_a[0] != world_b[0]


def test_without_area_lights_the_centre_changes_nothing(stage_builder):
    assert _hashes(_scene(stage_builder, "d5", 5.0, rect=False)) == _hashes(_scene(stage_builder, "d50", 50.0, rect=False))
