"""Stage metadata through an overlay, and the stage's ``UsdRender.Settings`` in ``render``/``reference``.

- Every root-layer metadatum that changes how a stage reads
  (:data:`prtusd.usd.overlay.COPIED_METADATA`) survives ``prtusd uv`` and
  ``prtusd bake``: the overlay's stage reports IN's values.
- ``render`` and ``reference`` take the camera and resolution of the render
  settings (:mod:`prtusd.usd.rendersettings`) unless a flag overrides them.
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, UsdRender, Vt

from prtusd.bake import pipeline
from prtusd.bake.settings import BakeSettings
from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.core.progress import RecordingReporter
from prtusd.reference import ReferenceSettings, render
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store.images import read_image
from prtusd.testing import meshes
from prtusd.testing.stages import StageBuilder
from prtusd.usd import overlay
from prtusd.usd.camera import image_size, screen_window, view_setup

SIDE = "/World/Side"
PRIMARY = "/World/Camera"

# ------------------------------------------------------------------ metadata


def _metadata_stage(folder):
    """A Z-up stage in centimetres authoring every copied metadatum, with a sublayer chosen by an
    expression variable and a prim of an unknown type read through fallbackPrimTypes."""
    b = StageBuilder(folder / "scene.usda", up_axis="Z", meters_per_unit=0.01)
    b.mesh("Floor", meshes.plane(1.0, up_axis="Z"))
    b.dome()
    UsdRender.Settings.Define(b.stage, "/Render/Main")
    path = b.save()
    (folder / "part_a.usda").write_text('#usda 1.0\ndef Xform "Extra"\n{\n    def FancyMesh "Fancy"\n    {\n    }\n}\n')
    (folder / "cfg").mkdir()
    (folder / "cfg" / "config.ocio").write_text("ocio_profile_version: 2\n")
    layer = Sdf.Layer.FindOrOpen(str(path))
    info = layer.pseudoRoot
    info.SetInfo("kilogramsPerUnit", 0.001)
    info.SetInfo("renderSettingsPrimPath", "/Render/Main")
    info.SetInfo("colorConfiguration", Sdf.AssetPath("./cfg/config.ocio"))
    info.SetInfo("colorManagementSystem", "ocio")
    info.SetInfo("expressionVariables", {"PART": "part_a"})
    info.SetInfo("fallbackPrimTypes", {"FancyMesh": Vt.TokenArray(["Mesh"])})
    layer.timeCodesPerSecond, layer.framesPerSecond = 48.0, 12.0
    layer.startTimeCode, layer.endTimeCode = 1.0, 9.0
    layer.subLayerPaths.append('`"./${PART}.usda"`')
    assert layer.Save()
    return path


def _color_config(stage):
    asset = stage.GetColorConfiguration()
    return asset.path and stage.GetRootLayer().ComputeAbsolutePath(asset.path)


@pytest.mark.parametrize("writer", ["uv", "bake"])
def test_overlay_stage_reads_as_the_source(tmp_path, writer):
    src = _metadata_stage(tmp_path / "in")
    out = tmp_path / "out" / "deeper" / "layer.usda"   # another folder: the colour config is re-anchored
    if writer == "uv":
        res = CliRunner().invoke(main, ["uv", str(src), "-o", str(out), "--resolution", "32", "--quiet"])
        assert res.exit_code == 0, res.output
    else:
        pipeline.bake_stage(str(src), str(out), BakeSettings.fixed(resolution=16, samples=4, bands=2))
    a, b = Usd.Stage.Open(str(src)), Usd.Stage.Open(str(out))
    assert (UsdGeom.GetStageUpAxis(b), UsdGeom.GetStageMetersPerUnit(b)) == ("Z", 0.01)
    assert UsdPhysics.GetStageKilogramsPerUnit(b) == UsdPhysics.GetStageKilogramsPerUnit(a) == 0.001
    assert (b.GetTimeCodesPerSecond(), b.GetFramesPerSecond(), b.GetStartTimeCode(), b.GetEndTimeCode()) == \
        (a.GetTimeCodesPerSecond(), a.GetFramesPerSecond(), a.GetStartTimeCode(), a.GetEndTimeCode()) == \
        (48.0, 12.0, 1.0, 9.0)
    assert b.GetMetadata("renderSettingsPrimPath") == "/Render/Main"
    assert UsdRender.Settings.GetStageRenderSettings(b).GetPath() == Sdf.Path("/Render/Main")
    assert b.GetColorManagementSystem() == a.GetColorManagementSystem() == "ocio"
    assert _color_config(b) == _color_config(a) == str(tmp_path / "in" / "cfg" / "config.ocio")
    assert b.GetMetadata("expressionVariables") == {"PART": "part_a"}
    assert b.GetPrimAtPath("/Extra"), "the expression-variable sublayer is composed"
    assert b.GetMetadata("fallbackPrimTypes") == a.GetMetadata("fallbackPrimTypes")
    fancy = b.GetPrimAtPath("/Extra/Fancy")
    assert fancy.IsA(UsdGeom.Mesh) and a.GetPrimAtPath("/Extra/Fancy").IsA(UsdGeom.Mesh)
    assert b.GetDefaultPrim().GetPath() == Sdf.Path("/World")


def test_legacy_frame_range_is_copied(tmp_path):
    src = tmp_path / "old.usda"
    src.write_text('#usda 1.0\n(\n    startFrame = 5\n    endFrame = 20\n)\ndef Xform "World"\n{\n}\n')
    out = tmp_path / "o" / "old_uv.usda"
    overlay.create_overlay(src, out).save()
    stage = Usd.Stage.Open(str(out))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (5.0, 20.0)


# ------------------------------------------------------------------ render settings


def _settings_stage(path, *, named=True, resolution=(48, 32), pixel_aspect=None, second=False, camera=SIDE):
    """Floor and ball, a primary camera in front and a second one at the side; render settings
    naming the side camera."""
    b = StageBuilder(path)
    b.mesh("Floor", meshes.plane(1.5))
    b.mesh("Ball", meshes.uv_sphere(0.4, segments=12, rings=6), translate=[0.0, 0.4, 0.0])
    b.dome()
    b.camera("Camera", eye=[0.0, 2.0, 4.0], target=[0.0, 0.2, 0.0])
    b.camera("Side", eye=[3.5, 1.0, 0.5], target=[0.0, 0.3, 0.0], primary=False)
    rs = UsdRender.Settings.Define(b.stage, "/Render/Main")
    rs.CreateCameraRel().SetTargets([Sdf.Path(camera)])
    if resolution is not None:
        rs.CreateResolutionAttr(Gf.Vec2i(*resolution))
    if pixel_aspect is not None:
        rs.CreatePixelAspectRatioAttr(float(pixel_aspect))
    if second:
        UsdRender.Settings.Define(b.stage, "/Render/Other")
    if named:
        b.stage.SetMetadata("renderSettingsPrimPath", "/Render/Main")
    return b.save()


def _frame(gl, stage, report=None, **kw):
    with Renderer(str(stage), RenderSettings(msaa=1, **kw), report, gl) as r:
        return r.render()


@pytest.mark.parametrize("named", [True, False], ids=["renderSettingsPrimPath", "only-one-under-Render"])
def test_render_settings_give_camera_and_size(gl, tmp_path, named):
    stage = _settings_stage(tmp_path / "s.usda", named=named)
    auto = _frame(gl, stage)
    explicit = _frame(gl, stage, camera=SIDE, width=48, height=32)
    primary = _frame(gl, stage, camera=PRIMARY, width=48, height=32)
    assert auto.camera == SIDE and auto.color.shape == (32, 48, 4)
    np.testing.assert_array_equal(auto.color, explicit.color)
    assert np.abs(auto.color - primary.color).max() > 0.05              # the view really is another one
    # the reference takes the same camera and size
    ref = lambda **kw: render(str(stage), ReferenceSettings(spp=1, jobs=2, **kw)).color   # noqa: E731
    got = ref()
    assert got.shape == (32, 48, 3)
    np.testing.assert_array_equal(got, ref(camera=SIDE, width=48, height=32))


def test_flags_override_the_render_settings(gl, tmp_path):
    stage = _settings_stage(tmp_path / "s.usda")
    wide = _frame(gl, stage, width=40)              # the settings' camera, the flag's width, the camera's aspect
    cam = Renderer(str(stage), RenderSettings(), None, gl)
    side = cam.sync(None).camera
    cam.close()
    assert wide.camera == SIDE and wide.color.shape[:2] == image_size(side, 40, None)[::-1]
    front = _frame(gl, stage, camera=PRIMARY)       # the flag's camera, the settings' size
    assert front.camera == PRIMARY and front.color.shape == (32, 48, 4)


def test_pixel_aspect_ratio_widens_the_window(gl, tmp_path):
    stage = _settings_stage(tmp_path / "s.usda", pixel_aspect=2.0)
    frame = _frame(gl, stage)
    assert frame.color.shape == (32, 48, 4)
    with Renderer(str(stage), RenderSettings(), None, gl) as r:
        side = r.sync(None).camera
    # 48 pixels twice as wide as high see what 96 square ones see
    assert screen_window(side, 48, 32, 2.0) == screen_window(side, 96, 32)
    np.testing.assert_allclose(frame.view.proj, view_setup(side, 96, 32).proj, rtol=0, atol=1e-12)
    assert not np.allclose(frame.view.proj, view_setup(side, 48, 32).proj)


def test_ambiguous_or_dangling_settings_are_warned_and_unused(gl, tmp_path):
    report = RecordingReporter()
    several = _frame(gl, _settings_stage(tmp_path / "a.usda", named=False, second=True), report)
    assert several.camera == PRIMARY and several.color.shape[1] == 960
    assert any("2 UsdRender.Settings prims under /Render" in w for w in report.warnings)
    dangling = _settings_stage(tmp_path / "b.usda", named=False)
    layer = Sdf.Layer.FindOrOpen(str(dangling))
    layer.pseudoRoot.SetInfo("renderSettingsPrimPath", "/Render/Missing")
    layer.Save()
    report = RecordingReporter()
    frame = _frame(gl, dangling, report)
    assert frame.camera == PRIMARY and any("/Render/Missing" in w for w in report.warnings)
    unsized = _frame(gl, _settings_stage(tmp_path / "c.usda", resolution=None))
    assert unsized.camera == SIDE and unsized.color.shape[1] == 960     # no fallback 2048x1080


def test_settings_camera_that_is_no_camera_is_a_prt_error(gl, tmp_path):
    stage = _settings_stage(tmp_path / "s.usda", camera="/World/Ball")
    with pytest.raises(PrtError, match="/World/Ball"):
        _frame(gl, stage)
    res = CliRunner().invoke(main, ["render", str(stage), "-o", str(tmp_path / "x.png"), "--quiet"])
    assert res.exit_code == 2 and "not a UsdGeomCamera" in res.output


def test_overlay_keeps_the_render_settings(tmp_path):
    """The cli end to end: `prtusd uv` copies renderSettingsPrimPath, `render` of it uses the settings."""
    stage = _settings_stage(tmp_path / "in" / "s.usda")
    out = tmp_path / "out" / "s_uv.usda"
    runner = CliRunner()
    assert runner.invoke(main, ["uv", str(stage), "-o", str(out), "--resolution", "32", "--quiet"]).exit_code == 0
    images = {}
    for name, src, extra in (("overlay", out, []), ("explicit", stage, ["--camera", SIDE, "--width", "48",
                                                                         "--height", "32"])):
        res = runner.invoke(main, ["render", str(src), "-o", str(tmp_path / f"{name}.exr"), "--msaa", "1",
                                   "--quiet", *extra])
        assert res.exit_code == 0, res.output
        images[name] = read_image(tmp_path / f"{name}.exr")
    assert images["overlay"].shape == (32, 48, 4)
    np.testing.assert_array_equal(images["overlay"], images["explicit"])
