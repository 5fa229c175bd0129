"""``prtusd view`` driven headless: the same pixels as ``prtusd render`` for the same camera and settings.

- No motion: a view frame is the render frame, pixel for pixel.
- ``orbit 180 0`` puts the eye at the target's other side (closed form:
  the horizontal offset negated), and the frame equals a render through a
  camera at that eye looking at the target.
- ``dome 90`` equals a render of the stage whose DomeLight carries that turn.
- ``method tpfl`` equals a TPFL render.
- Without a display and without ``--headless``, one line and exit 2.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.viewer import Viewer
from prtusd.testing.stages import sphere_over_plane
from prtusd.usd.camera import look_at

PRTUSD = [sys.executable, "-m", "prtusd"]
SETTINGS = RenderSettings(width=96, height=54)


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    root = tmp_path_factory.mktemp("view")
    sky = os.path.join(os.path.dirname(__file__), "..", "stages", "env", "sky.exr")
    sphere_over_plane(root / "scene.usda", environment=os.path.abspath(sky), roughness=0.3)
    got = subprocess.run([*PRTUSD, "bake", root / "scene.usda", "-o", root / "baked.usda", "--resolution", "32",
                          "--samples", "16", "--bands", "3"], capture_output=True, text=True)
    assert got.returncode == 0, got.stderr
    return root / "baked.usda"


def _render(path, gl, settings=SETTINGS, camera=None):
    with Renderer(str(path), settings, None, gl=gl) as r:
        return r.render(None, camera=camera).color


def test_no_motion_is_the_render(stage, gl):
    with Viewer(str(stage), SETTINGS, gl=gl) as viewer:
        frame = viewer.frame().color
    np.testing.assert_array_equal(frame, _render(stage, gl))


def test_orbit_half_turn_matches_the_closed_form(stage, gl):
    with Viewer(str(stage), SETTINGS, gl=gl) as viewer:
        eye, target, up = viewer.orbit.eye.copy(), viewer.orbit.target.copy(), viewer.up
        viewer.command("orbit 180 0")
        frame = viewer.frame().color
        offset = eye - target
        vertical = (offset @ up) * up
        expected_eye = target + vertical - (offset - vertical)         # horizontal offset negated
        np.testing.assert_allclose(viewer.orbit.eye, expected_eye, atol=1e-9)
        lens = viewer.orbit.lens
    camera = dataclasses.replace(lens, camera_to_world=look_at(expected_eye, target, up), path="/x")
    np.testing.assert_allclose(frame, _render(stage, gl, camera=camera), atol=1e-5)


def test_a_turned_dome_is_the_stage_with_that_turn(stage, gl, tmp_path):
    with Viewer(str(stage), SETTINGS, gl=gl) as viewer:
        viewer.command("dome 90")
        frame = viewer.frame().color
        dome = next(p for p in viewer.stage.Traverse() if p.GetTypeName().startswith("DomeLight"))
        dome_path = dome.GetPath()
    turned = Sdf.Layer.CreateNew(str(tmp_path / "turned.usda"))
    turned.subLayerPaths.append(str(stage))
    authored = Usd.Stage.Open(turned)
    xf = UsdGeom.Xformable(authored.GetPrimAtPath(dome_path))
    order = [o.GetOpName() for o in xf.GetOrderedXformOps()]
    op = xf.AddRotateYOp(opSuffix="turn")
    op.Set(90.0)
    xf.GetXformOpOrderAttr().Set([op.GetOpName(), *order])
    turned.Save()
    plain = _render(stage, gl)
    assert np.abs(frame - plain).max() > 0.01                            # the light did turn
    np.testing.assert_allclose(frame, _render(tmp_path / "turned.usda", gl), atol=1e-5)


def _turned(stage, dome_path, degrees, path):
    """The stage with the dome's turn authored (a sublayer over it)."""
    turned = Sdf.Layer.CreateNew(str(path))
    turned.subLayerPaths.append(str(stage))
    authored = Usd.Stage.Open(turned)
    xf = UsdGeom.Xformable(authored.GetPrimAtPath(dome_path))
    order = [o.GetOpName() for o in xf.GetOrderedXformOps()]
    op = xf.AddRotateYOp(opSuffix="turn")
    op.Set(float(degrees))
    xf.GetXformOpOrderAttr().Set([op.GetOpName(), *order])
    turned.Save()
    return path


def test_texture_space_tpfl_once_the_turn_stops(stage, gl, tmp_path):
    settings = dataclasses.replace(SETTINGS, method="tpfl-texture")
    with Viewer(str(stage), settings, gl=gl) as viewer:
        space = viewer.renderer.delegate.texture_space
        floor = next(i for i, m in enumerate(viewer.renderer.delegate.meshes) if m.transfer is not None)
        made = len(space.entries)                  # one u per baked mesh, made at the first sync
        assert space.ready(floor) is not None and made >= 1 and space.stats.updates == made
        viewer.command("dome 45")
        viewer.frame()
        viewer.command("dome 45")                  # still turning: per-fragment TPFL, u not recomputed
        turning = viewer.frame().color
        assert space.ready(floor) is None and space.stats.updates == made and viewer.settling
        stopped = viewer.frame().color             # no turn: u for the light as it stands, texture-space TPFL
        assert space.ready(floor) is not None and space.stats.updates == 2 * made and not viewer.settling
        dome_path = next(p for p in viewer.stage.Traverse() if p.GetTypeName().startswith("DomeLight")).GetPath()
    authored = _turned(stage, dome_path, 90, tmp_path / "turned.usda")
    np.testing.assert_allclose(stopped, _render(authored, gl, settings), atol=1e-5)
    np.testing.assert_allclose(turning, _render(authored, gl, dataclasses.replace(SETTINGS, method="tpfl")),
                               atol=1e-5)
    assert np.abs(stopped - _render(stage, gl, settings)).max() > 0.01        # the light did turn


def test_a_method_switch_is_a_render_with_that_method(stage, gl):
    with Viewer(str(stage), SETTINGS, gl=gl) as viewer:
        viewer.command("method tpfl")
        frame = viewer.frame().color
    np.testing.assert_array_equal(frame, _render(stage, gl, dataclasses.replace(SETTINGS, method="tpfl")))


def test_cli_headless_and_without_a_display(stage, tmp_path):
    script = tmp_path / "moves.txt"
    script.write_text("orbit 20 5   # a little to the side\ndolly 0.9\nnot-a-command\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    got = subprocess.run([*PRTUSD, "view", stage, "--headless", "2", "--script", script, "-o", tmp_path / "v.png",
                          "--width", "64", "--json"], capture_output=True, text=True, env=env)
    assert got.returncode == 0, got.stderr
    doc = json.loads(got.stdout)
    assert doc["format"] == "prtusd.view/1" and len(doc["frameMs"]) == 2 and (tmp_path / "v.png").is_file()
    bad = subprocess.run([*PRTUSD, "view", stage, "--headless", "3", "--script", script, "--width", "64"],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "unknown view command 'not-a-command'" in bad.stderr
    window = subprocess.run([*PRTUSD, "view", stage], capture_output=True, text=True, env=env)
    lines = [line for line in window.stderr.splitlines() if line.strip()]
    assert window.returncode == 2 and len(lines) == 1 and "no display" in lines[0]


def test_a_debug_view_is_the_render_of_that_aov(stage, gl):
    with Viewer(str(stage), SETTINGS, gl=gl) as viewer:
        viewer.command("aov ao")
        frame = viewer.frame().aovs["ao"]
    with Renderer(str(stage), dataclasses.replace(SETTINGS, aov="ao"), None, gl=gl) as r:
        np.testing.assert_array_equal(frame, r.render(None).aovs["ao"])


def test_a_top_down_camera_orbits_and_a_bad_command_changes_nothing(stage, gl, tmp_path):
    top = Sdf.Layer.CreateNew(str(tmp_path / "top.usda"))
    top.subLayerPaths.append(str(stage))
    authored = Usd.Stage.Open(top)
    cam = UsdGeom.Camera.Define(authored, "/World/Top")
    cam.AddTranslateOp().Set((0.0, 6.0, 0.0))
    cam.AddRotateXOp().Set(-90.0)                                   # looking straight down the up axis
    top.Save()
    settings = dataclasses.replace(SETTINGS, camera="/World/Top")
    with Viewer(str(tmp_path / "top.usda"), settings, gl=gl) as viewer:
        first = viewer.frame().color
        for line in ("orbit 10 0", "pan 0.1 0", "orbit 0 -20"):
            viewer.command(line)
            assert np.isfinite(viewer.frame().color).all(), line
        with pytest.raises(Exception, match="Nope"):
            viewer.command("camera /World/Nope")
        viewer.command("reset")
        np.testing.assert_allclose(viewer.frame().color, first, atol=1e-6)   # the viewer still works
