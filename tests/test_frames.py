"""Sequences (``render --frames``): what the per-frame speed-ups must not change.

- PNG codes come from a table lookup of the float32 value; they equal the
  definition (``round(255 · sRGB(tone(2^exposure · x)))`` in float64) on
  random values over many octaves and on both float32 neighbours of every
  step of the table, for several exposures and both tone curves.
- Frames are encoded on a writer thread while the next one renders: every
  file of a sequence of a moving sphere holds the same bytes as the frame
  rendered alone, files come back in frame order, and the per-frame sync
  still moves the sphere (the frames differ).
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom

from prtusd.render.engine import RenderSettings, render_to_files
from prtusd.store import images
from prtusd.testing.meshes import plane, uv_sphere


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
    from prtusd.testing.stages import StageBuilder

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
