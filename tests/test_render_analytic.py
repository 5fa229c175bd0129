"""The renderer on analytic prims (``prt:transfer:mode = "analytic"``).

An analytic prim has no texture because nothing occludes it: the renderer
shades it with the unshadowed clamped cosine, exactly as a mesh without
``PrtTransferAPI``, but reports it neither as a fallback ("no transfer
texture") nor, with ``bounces=1``, as lacking an inter-reflection texture.
The frames are compared bit for bit: the same program, the same uniforms and
the same (absent) texture give the same pixels, so no tolerance is needed.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, Vt

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store import provenance
from prtusd.testing import synthetic
from prtusd.usd import schema
from prtusd.usd.stage import read_scene

FLOOR, SPHERE = "/World/Floor", "/World/Sphere"
BANDS = 3


pytestmark = pytest.mark.usefixtures("no_gl_error")


def _overlays(sphere_over_plane, stage_dir):
    """(sphere without PrtTransferAPI, sphere analytic): the floor textured in both.

    The analytic sphere keeps the UVs and input hash of a fresh record (the
    same rule judges it as a texture), but names no texture.
    """
    src = sphere_over_plane(segments=12, rings=6, radiance=[0.7, 1.1, 1.6])
    plain = synthetic.write_overlay(src, stage_dir / "plain" / "baked.usda", {FLOOR: synthetic.unshadowed(BANDS)},
                                    bands=BANDS, resolution=16)
    analytic = synthetic.write_overlay(src, stage_dir / "analytic" / "baked.usda",
                                       {FLOOR: synthetic.unshadowed(BANDS)}, bands=BANDS, resolution=16)
    stage = Usd.Stage.Open(str(analytic))
    scene = read_scene(stage)
    sphere = next(m for m in scene.meshes if m.path == SPHERE)
    uv = np.zeros((len(sphere.face_vertex_indices), 2), np.float32)     # an analytic prim samples no texture
    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(SPHERE)).CreatePrimvar(
        "prtUV", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    pv.Set(Vt.Vec2fArray.FromNumpy(uv))
    input_hash = provenance.transfer_input_hash(provenance.OcclusionIndex(scene), sphere, uv, {})
    # fewer bands than the floor's texture: an analytic prim must not set the render's band count
    schema.apply_transfer(stage.GetPrimAtPath(SPHERE), file="", bands=2, uv_primvar="prtUV", samples=8, seed=0,
                          input_hash=input_hash, precision="half", settings={}, mode="analytic",
                          decisions={"mode": {"value": "analytic", "reason": "nothing occludes it"}})
    stage.GetRootLayer().Save()
    return plain, analytic


def _render(path, gl, recorder, **kw):
    with Renderer(path, RenderSettings(width=48, **kw), recorder, gl=gl) as r:
        frame = r.render()
        scene = r.index.current
        return frame, scene.analytic_prims, r.delegate.bands


@pytest.mark.parametrize("bounces", [0, 1])
def test_analytic_prim_renders_as_unbaked_without_a_warning(gl, sphere_over_plane, stage_dir, recorder, bounces):
    from prtusd.core.progress import RecordingReporter

    plain, analytic = _overlays(sphere_over_plane, stage_dir)
    want, no_analytic, bands_plain = _render(plain, gl, RecordingReporter(), bounces=bounces)
    got, analytic_prims, bands = _render(analytic, gl, recorder, bounces=bounces)

    assert no_analytic == [] and analytic_prims == [SPHERE]
    assert want.fallback_prims == [SPHERE] and got.fallback_prims == []
    assert not any(SPHERE in w for w in recorder.warnings), recorder.warnings
    if not bounces:
        assert recorder.warnings == []  # textured floor, analytic sphere: nothing to report
    if bounces:
        assert want.unbounced_prims == [FLOOR, SPHERE] and got.unbounced_prims == [FLOOR]
    assert bands == bands_plain == BANDS
    covered = got.aovs["primId"][..., 0] == 1  # the sphere is the second mesh in traversal order
    assert covered.sum() > 30 and np.all(got.color[covered][:, :3] > 0), "the sphere is in view, lit"
    np.testing.assert_array_equal(got.color, want.color)


def test_analytic_prim_is_judged_stale_by_its_input_hash(sphere_over_plane, stage_dir):
    """No GL: the scene index alone. The hash covers the occluders, so moving the sphere makes the
    analytic floor stale (the renderer reports it; it still shades it unshadowed)."""
    from prtusd.render.sceneindex import SceneIndex
    from prtusd.testing.bakes import hand_bake, move_sphere

    src = sphere_over_plane(segments=8, rings=4)
    out = stage_dir / "a" / "baked.usda"
    hand_bake(src, out, analytic=(FLOOR,))

    def sync():
        index = SceneIndex(Usd.Stage.Open(str(out)))
        try:
            scene, _dirty = index.sync(None)
            floor = next(m for m in scene.meshes if m.path == FLOOR)
            return scene, floor
        finally:
            index.close()

    scene, floor = sync()
    assert scene.analytic_prims == [FLOOR] and floor.transfer is None and floor.transfer_uv is None
    assert scene.stale_prims == [] and scene.fallback_prims == []
    move_sphere(src)
    scene, _floor = sync()
    assert scene.stale_prims == [FLOOR, SPHERE]
