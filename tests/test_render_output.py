"""Image output, albedo textures and the ``prtusd render`` command."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.render.engine import Renderer, RenderSettings, parse_frames
from prtusd.shmath.color import srgb_decode, srgb_encode
from prtusd.store.images import frame_path, read_image, write_image
from prtusd.testing import meshes

FLOAT32 = 1e-5


@pytest.fixture
def ctx(gl):
    assert gl.ctx.error == "GL_NO_ERROR"
    yield gl
    assert gl.ctx.error == "GL_NO_ERROR"


# ------------------------------------------------------------------ files

def test_png_is_srgb_after_exposure_and_exr_is_linear(tmp_path):
    img = np.zeros((2, 3, 4), np.float32)
    img[..., :3] = [[[0.5, 0.25, 0.0]]]
    img[..., 3] = 1.0
    write_image(tmp_path / "a.png", img)
    write_image(tmp_path / "b.png", img, exposure=1.0)
    write_image(tmp_path / "c.exr", img)
    png = np.rint(read_image(tmp_path / "a.png") * 255)
    np.testing.assert_array_equal(png[0, 0], [188, 137, 0, 255])      # sRGB(0.5) = 0.7354, sRGB(0.25) = 0.5371
    np.testing.assert_array_equal(np.rint(read_image(tmp_path / "b.png") * 255)[0, 0, :3], [255, 188, 0])
    np.testing.assert_array_equal(read_image(tmp_path / "c.exr"), img)
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(srgb_decode(srgb_encode(x)), x, atol=1e-12)


def test_frame_numbers_and_ranges():
    assert frame_path("out.####.png", 12) == "out.0012.png"
    assert frame_path("out.#.exr", 3.5) == "out.3.5.exr"
    assert frame_path("still.png", 7) == "still.png"
    assert parse_frames("1:10") == (1.0, 10.0, 1.0)
    assert parse_frames("1:10x2") == (1.0, 10.0, 2.0)
    assert parse_frames("4") == (4.0, 4.0, 1.0)
    with pytest.raises(PrtError):
        parse_frames("10:1")


# ------------------------------------------------------------------ albedo textures

def _quadrant_png(path):
    """8x8 8-bit image of 4x4 quadrants: top-left red, top-right green, bottom-left blue, bottom-right grey 128.

    Quadrants of 4x4 texels: a bilinear fetch near a quadrant's centre reads that quadrant's colour only.
    """
    import OpenImageIO as oiio

    px = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [128, 128, 128]]], np.uint8)
    px = np.ascontiguousarray(np.repeat(np.repeat(px, 4, axis=0), 4, axis=1))
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(8, 8, 3, "uint8"))
    out.write_image(px)
    out.close()
    return path


@pytest.mark.parametrize("space,scale", [("auto", 1.0), ("sRGB", 1.0), ("raw", 1.0), ("auto", 0.5)])
def test_albedo_texture_orientation_colour_space_and_scale(ctx, stage_builder, tmp_path, space, scale):
    half = 1.0
    b = stage_builder("tex.usda")
    mat = b.material("T", diffuse_texture=_quadrant_png(tmp_path / "q.png"),
                     source_color_space=None if space == "auto" else space,
                     texture_scale=(scale, scale, scale, 1.0))
    b.mesh("Floor", meshes.plane(half), material=mat)
    b.camera(eye=[0.0, 4.0, 0.01], target=[0.0, 0.0, 0.0])
    with Renderer(b.save(), RenderSettings(width=64, height=64), gl=ctx) as r:
        frame = r.render()
    # st (0, 0) is the image's lower-left (blue); plane st (0, 0) is world (−s, 0, +s).
    decoded = srgb_decode(128 / 255) if space != "raw" else 128 / 255
    want = {(0.25, 0.25): [0, 0, 1], (0.75, 0.25): [decoded] * 3, (0.25, 0.75): [1, 0, 0], (0.75, 0.75): [0, 1, 0]}
    for (u, v), rgb in want.items():
        world = np.array([[-half + 2 * half * u, 0.0, half - 2 * half * v]])
        px, py = (int(c) for c in frame.view.project(world)[0])
        # Default environment (white, radiance 1) and an unbaked plane: Lo = albedo, to float32 rounding.
        np.testing.assert_allclose(frame.color[py, px, :3], np.asarray(rgb) * scale, atol=1e-5,
                                   err_msg=f"st=({u}, {v})")


# ------------------------------------------------------------------ the command

def test_render_command(tmp_path, sphere_over_plane):
    stage = str(sphere_over_plane())
    runner = CliRunner()
    png = tmp_path / "out.png"
    ok = runner.invoke(main, ["render", stage, "-o", str(png), "--width", "48"])
    assert ok.exit_code == 0, ok.output
    assert read_image(png).shape == (27, 48, 4)
    assert "unshadowed SH irradiance: /World/Floor, /World/Sphere" in ok.stderr
    seq = runner.invoke(main, ["render", stage, "-o", str(tmp_path / "f.####.exr"), "--width", "16",
                               "--frames", "1:2", "--aov", "depth"])
    assert seq.exit_code == 0 and (tmp_path / "f.0002.exr").exists()
    for args, message in [
        (["--frames", "1:2"], "need a frame number"),
        (["--bounces", "2"], "'--bounces'"),
        (["--msaa", "16"], "more than this OpenGL context offers"),
        (["--camera", "/Nope"], "/Nope is not a camera"),
    ]:
        bad = runner.invoke(main, ["render", stage, "-o", str(tmp_path / "x.png"), "--width", "16", *args])
        assert bad.exit_code == 2 and message in bad.stderr, (args, bad.output)
    bounce = runner.invoke(main, ["render", stage, "-o", str(tmp_path / "b.exr"), "--width", "16", "--bounces", "1"])
    assert bounce.exit_code == 0, bounce.output
    assert "no inter-reflection texture and get no indirect light" in bounce.stderr
    assert np.all(np.isfinite(read_image(tmp_path / "b.exr")))
    wrong_ext = runner.invoke(main, ["render", stage, "-o", str(tmp_path / "x.jpg")])
    assert wrong_ext.exit_code == 2 and ".exr or .png" in wrong_ext.stderr
