"""Debug views of the bake (``render --aov ao|bands|stale``): known values.

- ``ao`` is 1 within 2% on an open plane baked with ``--no-analytic`` (the
  plane far below the others sees open sky), and well below 1 in the
  contact shadow under a box standing on the floor.
- ``bands`` is each mesh's recorded band count.
- ``stale`` is 0 fresh after the bake, 1 for a mesh whose reach changed,
  2 for a mesh never baked; the background is −1.
- ``charts`` numbers the crate's faces apart; close up its texel grid
  covers the share of the floor that lines a texel apart do (the texel's
  size from the density view and the projection) and fades out from afar;
  ``density`` on the floor is its texture's texels per world unit; its
  PNG's legend is the frame's ramp with a tick at the recorded density.
- ``error`` against the same render is 0, against another method not.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from prtusd.render.debugviews import STATE_CODES
from prtusd.render.engine import Renderer, RenderSettings, render_to_files
from prtusd.shmath.color import srgb_encode
from prtusd.store import images
from prtusd.store.images import read_image
from prtusd.store.legend import BAR_ROWS, BOX_HEIGHT, MARGIN, ramp_colours
from prtusd.testing.meshes import box, plane
from prtusd.testing.stages import StageBuilder

PRTUSD = [sys.executable, "-m", "prtusd"]


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("debugviews")
    b = StageBuilder(root / "scene.usda")
    b.mesh("Floor", plane(2.0))
    b.mesh("Crate", box(0.4), translate=(0.0, 0.4, 0.0))
    b.mesh("Open", plane(1.0), translate=(8.0, 0.0, 0.0))          # level with the floor, far from the crate
    b.mesh("Loose", plane(1.0), translate=(-8.0, 0.0, 0.0))        # never baked
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 10.0, 16.0), target=(0.0, 0.0, 0.0))
    b.save()
    got = subprocess.run([*PRTUSD, "bake", root / "scene.usda", "-o", root / "baked.usda", "--resolution", "64",
                          "--samples", "256", "--bands", "3", "--no-analytic", "--prim", "/World/Floor",
                          "--prim", "/World/Crate", "--prim", "/World/Open"], capture_output=True, text=True)
    assert got.returncode == 0, got.stderr
    return root


def _view(path, gl, aov):
    with Renderer(str(path), RenderSettings(width=240, height=135, aov=aov), None, gl=gl) as r:
        frame = r.render(None)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
    return frame.aovs[aov][..., 0], frame.aovs["primId"][..., 0], ids


def test_ao_is_one_in_the_open_and_below_in_contact(baked, gl):
    ao, prim, ids = _view(baked / "baked.usda", gl, "ao")
    open_sky = ao[prim == ids["/World/Open"]]
    assert open_sky.size > 50
    np.testing.assert_allclose(open_sky, 1.0, atol=0.02)
    floor = ao[prim == ids["/World/Floor"]]
    assert floor.min() < 0.6 and np.median(floor) > 0.8             # the crate's contact shadow, open elsewhere
    np.testing.assert_allclose(ao[prim == ids["/World/Loose"]], 1.0, atol=1e-6)   # no texture: unshadowed
    assert (ao[prim < 0] == -1.0).all()


def test_bands_and_states(baked, gl):
    bands, prim, ids = _view(baked / "baked.usda", gl, "bands")
    assert set(np.unique(bands[prim == ids["/World/Floor"]])) == {3.0}
    assert set(np.unique(bands[prim == ids["/World/Loose"]])) == {0.0}
    stale, prim, ids = _view(baked / "baked.usda", gl, "stale")
    codes = {p: set(np.unique(stale[prim == i]).tolist()) for p, i in ids.items()}
    assert codes["/World/Floor"] == codes["/World/Crate"] == codes["/World/Open"] == {STATE_CODES["fresh"]}
    assert codes["/World/Loose"] == {STATE_CODES["unbaked"]}
    moved = Sdf.Layer.CreateNew(str(baked / "moved.usda"))          # the crate lifted: the floor sees it change
    moved.subLayerPaths.append("./baked.usda")
    spec = Sdf.CreatePrimInLayer(moved, "/World/Crate")
    Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = (0.0, 0.9, 0.0)
    moved.Save()
    stale, prim, ids = _view(baked / "moved.usda", gl, "stale")
    codes = {p: set(np.unique(stale[prim == i]).tolist()) for p, i in ids.items()}
    assert codes["/World/Floor"] == {STATE_CODES["stale"]} and codes["/World/Loose"] == {STATE_CODES["unbaked"]}


def test_charts_and_density(baked, gl):
    """Chart numbers: the crate's two visible faces are distinct charts; density: what the bake's resolution
    decision records for the floor, within 5%."""
    charts, prim, ids = _view(baked / "baked.usda", gl, "charts")
    crate = charts[prim == ids["/World/Crate"]]
    assert (crate >= 1).all() and len(np.unique(crate)) >= 2             # its top and front faces
    assert (charts[prim == ids["/World/Loose"]] == 0).all()         # no texture: no chart
    density, prim, ids = _view(baked / "baked.usda", gl, "density")
    stage = Usd.Stage.Open(str(baked / "baked.usda"))
    decided = json.loads(stage.GetPrimAtPath("/World/Floor").GetAttribute("prt:bake:decisions").Get())
    res = decided["resolution"]["value"]
    expected = res / 4.0                                           # a 4 × 4 floor at res × res texels
    floor = density[prim == ids["/World/Floor"]]
    assert abs(np.median(floor) / expected - 1.0) < 0.05, (np.median(floor), expected)


def _close_up(baked):
    """A layer over the bake with a camera 0.8 above the floor looking straight down (texels ≫ 4 px)."""
    path = baked / "close.usda"
    if not path.exists():
        stage = Usd.Stage.CreateNew(str(path))
        stage.GetRootLayer().subLayerPaths.append("./baked.usda")
        cam = UsdGeom.Camera.Define(stage, "/Close")
        cam.CreateFocalLengthAttr(18.0)
        cam.CreateClippingRangeAttr(Gf.Vec2f(0.01, 100.0))
        xf = UsdGeom.Xformable(cam.GetPrim())
        xf.AddTranslateOp().Set(Gf.Vec3d(1.0, 0.8, 1.2))
        xf.AddRotateXOp().Set(-90.0)
        stage.GetRootLayer().Save()
    return path


def _pixels_per_unit(view, point) -> float:
    """Pixels a world unit along x spans at ``point`` (the view's projection)."""
    ends = []
    for p in (np.asarray(point, float), np.asarray(point, float) + [0.01, 0.0, 0.0]):
        clip = view.proj @ view.view @ np.append(p, 1.0)
        ends.append(clip[:2] / clip[3] * 0.5 * np.array([view.width, view.height]))
    return float(np.linalg.norm(ends[1] - ends[0]) / 0.01)


def test_charts_texel_grid_at_magnification(baked, gl):
    """Close up, the grid lines cover the share of the floor that lines one texel apart cover (texel size
    from the density view and the projection), they darken the chart colour in the PNG, and distinct
    charts keep distinct colours; from afar (texels under 2 px) the grid fades out."""
    close = _close_up(baked)
    settings = dict(width=240, height=135, camera="/Close")
    with Renderer(str(close), RenderSettings(aov="charts", **settings), None, gl=gl) as r:
        frame = r.render(None)
        floor_id = {m.path: m.prim_id for m in r.index.current.meshes}["/World/Floor"]
    with Renderer(str(close), RenderSettings(aov="density", **settings), None, gl=gl) as r:
        density = r.render(None).aovs["density"][..., 0]
    charts, prim = frame.aovs["charts"], frame.aovs["primId"][..., 0]
    floor = prim == floor_id
    assert floor.mean() > 0.9
    texel_px = _pixels_per_unit(frame.view, (1.0, 0.0, 1.2)) / np.median(density[floor])
    assert texel_px > 8.0, texel_px
    # a line is 1.5 px wide where the weight is > 0.5; lines one texel apart both ways cover 3/T − (1.5/T)²
    expected = 3.0 / texel_px - (1.5 / texel_px) ** 2
    on_line = floor & (charts[..., 1] > 0.5)
    assert 0.6 * expected < on_line.sum() / floor.sum() < 1.4 * expected, (on_line.mean(), expected)
    rgb = images.display_8bit(charts, "charts").astype(int)
    one_chart = floor & (charts[..., 0] == np.median(charts[..., 0][floor]))
    inside = rgb[one_chart & (charts[..., 1] == 0.0)]
    assert (inside == inside[0]).all()                           # one chart, one colour between the lines
    assert (rgb[one_chart & on_line].sum(-1) < inside[0].sum() - 30).all()   # lines darker
    with Renderer(str(baked / "baked.usda"), RenderSettings(width=240, height=135, aov="charts"), None,
                  gl=gl) as r:
        far = r.render(None)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
    grid_far, prim_far = far.aovs["charts"], far.aovs["primId"][..., 0]
    assert grid_far[..., 1][prim_far == ids["/World/Floor"]].max() < 0.05     # texels < 2 px: no grid
    crate = grid_far[prim_far == ids["/World/Crate"]]
    colours = images.display_8bit(crate[:, None, :], "charts")[:, 0]
    plain = crate[:, 1] == 0.0
    assert len({tuple(c) for c in colours[plain]}) >= len(np.unique(crate[plain, 0])) >= 2   # charts apart


def test_density_png_legend_ticks_the_decided_density(baked, gl, tmp_path):
    """The density PNG's legend: the heat ramp the frame is drawn with (0 left, the frame's largest density
    right), text, and a tick where the floor's recorded decision density lies on it."""
    stage = Usd.Stage.Open(str(baked / "baked.usda"))
    decided = json.loads(stage.GetPrimAtPath("/World/Floor").GetAttribute("prt:bake:decisions").Get())
    decided.setdefault("resolution", {})["density"] = 11.0          # the forced size records none: mark one
    layer = Sdf.Layer.CreateNew(str(tmp_path / "decided.usda"))
    layer.subLayerPaths.append(str(baked / "baked.usda"))
    spec = Sdf.CreatePrimInLayer(layer, "/World/Floor")
    Sdf.AttributeSpec(spec, "prt:bake:decisions", Sdf.ValueTypeNames.String).default = json.dumps(decided)
    layer.Save()
    out = render_to_files(str(tmp_path / "decided.usda"), tmp_path / "density.png",
                          RenderSettings(width=240, height=135, aov="density"), gl=gl)
    exr = render_to_files(str(tmp_path / "decided.usda"), tmp_path / "density.exr",
                          RenderSettings(width=240, height=135, aov="density"), gl=gl)
    top = float(read_image(exr.files[0]).max())
    png = np.rint(read_image(out.files[0])[..., :3] * 255.0)
    assert png.shape[:2] == (135, 240)                              # drawn over the corner: the frame's size
    box = png[135 - 4 - BOX_HEIGHT:135 - 4, 4:4 + 232]
    x0, x1 = MARGIN, 232 - MARGIN
    bar = box[(BAR_ROWS[0] + BAR_ROWS[1]) // 2, x0:x1]
    t = (np.arange(x1 - x0) + 0.5) / (x1 - x0)
    ramp = np.rint(srgb_encode(ramp_colours(t, "heat")) * 255.0)
    tick = int(round(11.0 / top * (x1 - x0 - 1)))
    off_tick = np.abs(np.arange(x1 - x0) - tick) > 1
    np.testing.assert_array_equal(bar[off_tick], ramp[off_tick])   # the frame's ramp, 0 → largest value
    assert (bar[tick - 1:tick + 1] == 255).all()                    # the decision's tick, white
    assert (box[BAR_ROWS[0] - 3, x0:x1].max(-1) == 255).sum() <= 3   # above the bar: the tick alone
    assert (box[:BAR_ROWS[0] - 4].max(-1) > 200).sum() > 40          # the title's letters
    assert (box[BAR_ROWS[1] + 3:, x1 - 40:x1].max(-1) > 200).any()   # the largest value, right


def test_error_against_a_reference_frame(baked, tmp_path):
    """The same render as reference: 0 everywhere; another method: a difference; mismatches refused."""
    stage = baked / "baked.usda"

    def run(*a):
        return subprocess.run([*PRTUSD, "render", stage, *map(str, a)], capture_output=True, text=True)
    assert run("-o", tmp_path / "ref.exr", "--width", 96).returncode == 0
    same = run("-o", tmp_path / "same.exr", "--width", 96, "--aov", "error", "--reference", tmp_path / "ref.exr")
    assert same.returncode == 0, same.stderr
    other = run("-o", tmp_path / "tp.exr", "--width", 96, "--method", "tp", "--aov", "error",
                "--reference", tmp_path / "ref.exr")
    assert other.returncode == 0, other.stderr
    assert read_image(tmp_path / "same.exr").max() == 0.0
    assert read_image(tmp_path / "tp.exr").max() > 0.01
    assert run("-o", tmp_path / "x.exr", "--width", 64, "--aov", "error", "--reference",
               tmp_path / "ref.exr").returncode == 2                          # another size
    assert run("-o", tmp_path / "x.exr", "--width", 96, "--aov", "error").returncode == 2   # no reference
