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


# ------------------------------------------------------------------ alpha and background

def _raw_png(path):
    """A PNG's 8-bit values as stored (straight alpha, no premultiplication on reading)."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    try:
        return inp.read_image(oiio.UINT8)
    finally:
        inp.close()


def test_png_stores_straight_alpha_and_opaque_backgrounds_alpha_one(tmp_path):
    from prtusd.store.images import file_color

    img = np.zeros((1, 3, 4), np.float32)
    img[0, 0] = [0.25, 0.125, 0.0, 0.5]        # half covered, premultiplied: straight (0.5, 0.25, 0)
    img[0, 1] = [0.5, 0.25, 0.0, 1.0]
    img[0, 2] = [0.5, 0.25, 0.0, 0.0]          # only background: what a dome frame holds there
    write_image(tmp_path / "t.png", file_color(img, "transparent"))
    raw = _raw_png(tmp_path / "t.png")
    np.testing.assert_array_equal(raw[0, 0], [188, 137, 0, 128])     # sRGB(0.5) = 0.7354, sRGB(0.25) = 0.5371
    np.testing.assert_array_equal(raw[0, 1], [188, 137, 0, 255])
    assert raw[0, 2, 3] == 0
    write_image(tmp_path / "d.png", file_color(img, "dome"))
    raw = _raw_png(tmp_path / "d.png")
    np.testing.assert_array_equal(raw[0, :, 3], [255, 255, 255])
    np.testing.assert_array_equal(raw[0, 2], [188, 137, 0, 255])      # the dome shows, unchanged
    np.testing.assert_array_equal(raw[0, 0, :3], [137, 99, 0])        # sRGB(0.25), sRGB(0.125): no division
    write_image(tmp_path / "d.exr", file_color(img, "dome"))
    np.testing.assert_array_equal(read_image(tmp_path / "d.exr")[..., 3], 1.0)
    with pytest.raises(PrtError, match="background"):
        file_color(img, "grey")


@pytest.mark.parametrize("background", ["dome", "black", "transparent"])
def test_render_and_reference_files_alpha_by_background(demo_stage, tmp_path, background):
    """dome/black: opaque files (alpha 1; the dome's radiance where no mesh is); transparent: alpha is
    coverage and nothing is behind the geometry. The reference writes what the renderer does."""
    from prtusd.reference import ReferenceSettings
    from prtusd.reference import render as reference

    from prtusd.render.context import GLContext
    from prtusd.render.engine import render_to_files

    runner = CliRunner()
    for command in ("render", "reference"):
        option = next(p for p in main.commands[command].params if p.name == "background")
        assert background in option.type.choices
    settings = RenderSettings(width=48, background=background)
    exr, png = tmp_path / "r.exr", tmp_path / "r.png"
    with GLContext() as gl:     # its own: the command tests above leave another context current
        for out in (exr, png):  # what `prtusd render` calls
            render_to_files(str(demo_stage), out, settings, gl=gl)
        with Renderer(str(demo_stage), settings, None, gl) as r:
            frame = r.render()
    coverage = frame.color[..., 3]
    sky = coverage == 0
    assert sky.any() and (coverage == 1).any()
    color = read_image(exr)
    np.testing.assert_array_equal(color[..., :3], frame.color[..., :3])
    raw = _raw_png(png)
    if background == "transparent":
        np.testing.assert_array_equal(color[..., 3], coverage)
        assert np.all(color[sky, :3] == 0) and np.all(raw[sky, 3] == 0)
        np.testing.assert_array_equal(raw[..., 3], np.rint(coverage * 255))
    else:
        assert np.all(color[..., 3] == 1) and np.all(raw[..., 3] == 255)
        lit = color[sky, :3].min() > 0.05
        assert lit if background == "dome" else np.all(color[sky, :3] == 0)

    ref_png = tmp_path / "ref.png"
    res = runner.invoke(main, ["reference", str(demo_stage), "-o", str(ref_png), "--width", "48", "--spp", "1",
                               "--jobs", "2", "--quiet", "--background", background])
    assert res.exit_code == 0, res.output
    ref = reference(str(demo_stage), ReferenceSettings(width=48, spp=1, jobs=2, background=background))
    raw = _raw_png(ref_png)
    ref_sky = ref.alpha == 0
    assert ref_sky.any()
    if background == "transparent":
        assert raw.shape[-1] == 4 and np.all(raw[ref_sky, 3] == 0)
        np.testing.assert_array_equal(raw[..., 3], np.rint(ref.alpha * 255))
    else:
        assert raw.shape[-1] == 3                                        # opaque RGB
        assert (raw[ref_sky].min() > 0) == (background == "dome")
