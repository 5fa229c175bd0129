"""Sequences (``render --frames``): what the per-frame speed-ups must not change.

- PNG codes come from a table lookup of the float32 value; they equal the
  definition (``round(255 · sRGB(tone(2^exposure · x)))`` in float64) on
  random values over many octaves and on both float32 neighbours of every
  step of the table, for several exposures and both tone curves.
- Frames are encoded on a writer thread while the next one renders: every
  file of a sequence of a moving sphere holds the same bytes as the frame
  rendered alone, files come back in frame order, and the per-frame sync
  still moves the sphere (the frames differ).
- A camera move reads the stage once: the sequence's frames equal the
  frames rendered alone (a full read each), and staleness (a floor whose
  occluder moved after its bake) is reported on every frame, fresh stays
  fresh.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from prtusd.render import sceneindex
from prtusd.render.engine import Renderer, RenderSettings, render_to_files
from prtusd.store import images
from prtusd.testing import stages as stagegen
from prtusd.testing import synthetic
from prtusd.testing.meshes import plane, uv_sphere
from prtusd.testing.stages import StageBuilder


@pytest.mark.parametrize("exposure, tone", [(0.0, "none"), (1.5, "none"), (-6.25, "none"), (0.0, "reinhard"),
                                            (2.0, "reinhard")])
def test_table_codes_equal_the_definition(exposure, tone):
    first, steps = images._code_table(exposure, tone)
    edges = steps[np.isfinite(steps)]
    assert len(edges) == 255                          # one step per code boundary, each found
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.random(50_000, dtype=np.float32) * np.float32(1.5),
                        np.exp(rng.normal(-5.0, 5.0, 50_000)).astype(np.float32),
                        -rng.random(100, dtype=np.float32),
                        edges, np.nextafter(edges, np.float32(-np.inf)), np.nextafter(edges, np.float32(np.inf)),
                        np.array([0.0, -0.0, 1.0, -np.inf, 3e38], np.float32)])
    got = images._display_codes(x, exposure, tone)
    want = images._codes_exact(x, exposure, tone)
    assert (got == want).all(), x[got != want][:5]
    assert len(np.unique(want)) == 256                # the sample crosses every code
    assert images._display_codes(np.full(5000, np.inf, np.float32), exposure, tone).min() == 255


def _moving_sphere(folder):
    b = StageBuilder(folder / "moving.usda")
    b.mesh("Floor", plane(2.0))
    ball = b.mesh("Ball", uv_sphere(0.4, segments=12, rings=6), translate=(0.0, 0.5, 0.0))
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 3.0, 5.0), target=(0.0, 0.3, 0.0))
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath(ball)).GetOrderedXformOps()[0]
    for t in (1, 2, 3):
        op.Set(Gf.Vec3d(0.4 * (t - 2), 0.5, 0.0), Usd.TimeCode(t))
    return b.save()


@pytest.mark.parametrize("ext", ["png", "exr"])
def test_sequence_files_equal_single_frames(tmp_path, gl, ext):
    stage = _moving_sphere(tmp_path)
    seq = render_to_files(stage, tmp_path / f"seq.####.{ext}",
                          RenderSettings(width=64, height=48, frames=(1.0, 3.0, 1.0), msaa=2), gl=gl)
    assert [p.name for p in seq.files] == [f"seq.000{t}.{ext}" for t in (1, 2, 3)]
    for t, path in zip((1, 2, 3), seq.files):
        alone = render_to_files(stage, tmp_path / f"one{t}.{ext}", RenderSettings(width=64, height=48, time=t,
                                                                                  msaa=2), gl=gl)
        assert path.read_bytes() == alone.files[0].read_bytes(), t
    frames = [images.read_image(p) for p in seq.files]
    assert np.abs(frames[0] - frames[2]).max() > 0.05      # the sphere moved between frames


def test_a_camera_move_reads_only_the_cameras(tmp_path, gl, monkeypatch):
    """A sequence where only the camera moves reads the stage once (no mesh re-read or re-hashed), and its
    files equal the frames rendered alone (a full read each); staleness stays reported on every frame."""
    b = StageBuilder(tmp_path / "pan.usda")
    b.mesh("Floor", plane(2.0))
    b.mesh("Ball", uv_sphere(0.4, segments=12, rings=6), translate=(0.0, 0.5, 0.0))
    b.dome(intensity=1.0)
    cam = b.camera(eye=(0.0, 3.0, 5.0), target=(0.0, 0.3, 0.0))
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath(cam)).AddTranslateOp(opSuffix="pan")
    for t in (1, 2, 3):
        op.Set(Gf.Vec3d(0.3 * (t - 2), 0.0, 0.0), Usd.TimeCode(t))
    stage = b.save()
    reads = []
    real = sceneindex.read_scene
    monkeypatch.setattr(sceneindex, "read_scene", lambda *a, **k: reads.append(1) or real(*a, **k))
    settings = dict(width=64, height=48, msaa=2)
    seq = render_to_files(stage, tmp_path / "pan.####.png", RenderSettings(frames=(1.0, 3.0, 1.0), **settings),
                          gl=gl)
    assert len(reads) == 1                                    # the first sync; the moves read cameras only
    for t, path in zip((1, 2, 3), seq.files):
        alone = render_to_files(stage, tmp_path / f"one{t}.png", RenderSettings(time=t, **settings), gl=gl)
        assert path.read_bytes() == alone.files[0].read_bytes(), t
    assert np.abs(images.read_image(seq.files[0]) - images.read_image(seq.files[2])).max() > 0.05   # it moved


def test_staleness_is_reported_on_every_frame_of_a_camera_move(tmp_path, gl, monkeypatch):
    """A floor whose occluder moved after its (hand-made) bake is stale on every frame of a camera pan,
    the frames after the first judged by the first sync's freshness, and fresh ones stay fresh."""
    reads = []
    real = sceneindex.read_scene
    monkeypatch.setattr(sceneindex, "read_scene", lambda *a, **k: reads.append(1) or real(*a, **k))
    source = stagegen.sphere_over_plane(tmp_path / "sop.usda", segments=12, rings=6)
    transfer = synthetic.sphere_occluded([0.0, 1.0, 0.0], 0.5, bands=3, order=16)
    baked = synthetic.write_overlay(source, tmp_path / "baked.usda", {"/World/Floor": transfer}, bands=3,
                                    resolution=16)
    for name, lift in (("fresh", None), ("moved", 1.6)):
        layer = Sdf.Layer.CreateNew(str(tmp_path / f"{name}.usda"))
        layer.subLayerPaths.append("./baked.usda")
        if lift is not None:
            sphere = Sdf.CreatePrimInLayer(layer, "/World/Sphere")
            Sdf.AttributeSpec(sphere, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = (0.0, lift, 0.0)
        layer.Save()
        stage = Usd.Stage.Open(str(tmp_path / f"{name}.usda"))
        stage.SetEditTarget(stage.GetRootLayer())
        op = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Camera")).GetOrderedXformOps()[0]
        start = op.Get()
        for t in (1, 2, 3):
            m = Gf.Matrix4d(start)
            m.SetTranslateOnly(start.ExtractTranslation() + Gf.Vec3d(0.2 * t, 0.0, 0.0))
            op.Set(m, Usd.TimeCode(t))
        reads.clear()
        with Renderer(stage, RenderSettings(width=32, height=24, msaa=1), None, gl=gl) as r:
            stale = [r.render(float(t)).stale_prims for t in (1, 2, 3)]
            eye = r.index.current.camera.camera_to_world[:3, 3]
        assert stale == [[] if lift is None else ["/World/Floor"]] * 3, name
        assert len(reads) == 1, name                                   # frames 2 and 3: the camera alone
        np.testing.assert_allclose(eye, np.array(start.ExtractTranslation()) + [0.6, 0.0, 0.0], atol=1e-9)
    assert baked.exists()
