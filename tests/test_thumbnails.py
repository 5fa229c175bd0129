"""``prtusd inspect --thumbnails DIR``: AO maps and chart layouts that show known values.

- AO is 1 within 2% on an open plane baked with ``--no-analytic``, and
  below 1 where a box stands on the plane (a contact shadow).
- Chart ids follow the UV-space edges: two triangles sharing UV endpoints
  are one chart, split UVs make two; on a baked box every chart boundary
  texel pair has distinct colours.
- ``inspect --json`` names the files, which exist; unbaked prims get none.
- The AO map carries its legend in a strip under it: the grey ramp as the
  map encodes AO, with its title and ends as text.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from prtusd.store.images import read_image
from prtusd.testing.meshes import box, plane
from prtusd.testing.stages import StageBuilder
from prtusd.shmath.color import srgb_decode, srgb_encode
from prtusd.geometry.charts import chart_ids
from prtusd.store.legend import BAR_ROWS, BOX_HEIGHT, MARGIN
from prtusd.tools.thumbnails import EMPTY, MIN_PIXELS

PRTUSD = [sys.executable, "-m", "prtusd"]


def run(*args):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)


def test_chart_ids_follow_uv_edges():
    tri = np.array([[0, 1, 2], [3, 4, 5]])
    shared = np.array([[0, 0], [1, 0], [1, 1], [0, 0], [1, 1], [0, 1]], float)
    assert chart_ids(tri, shared).tolist() == [0, 0]
    split = shared.copy()
    split[3:] += [0.0, 2.0]                     # the second triangle's UVs elsewhere: its own chart
    assert chart_ids(tri, split).tolist() == [0, 1]
    touching = shared.copy()
    touching[4] = [1.0, 1.5]                    # one shared UV point only (a vertex, not an edge)
    assert chart_ids(tri, touching).tolist() == [0, 1]


@pytest.fixture(scope="module")
def thumbs(tmp_path_factory):
    root = tmp_path_factory.mktemp("thumbs")
    b = StageBuilder(root / "open.usda")
    b.mesh("Floor", plane(2.0))
    b.mesh("Crate", box(0.4), translate=(0.0, 0.4, 0.0))
    b.mesh("Far", plane(1.0), translate=(0.0, -30.0, 0.0))     # faces up, far below: sees open sky
    b.mesh("Loose", plane(0.5), translate=(8.0, 0.0, 0.0))     # not baked (not in --prim): no thumbnails
    b.dome(intensity=1.0)
    b.save()
    bake = run("bake", root / "open.usda", "-o", root / "baked.usda", "--resolution", 64, "--samples", 256,
               "--bands", 3, "--no-analytic", "--prim", "/World/Floor", "--prim", "/World/Far",
               "--prim", "/World/Crate")
    assert bake.returncode == 0, bake.stderr
    got = run("inspect", root / "baked.usda", "--json", "--thumbnails", root / "png")
    assert got.returncode == 0, got.stderr
    return root, {m["path"]: m for m in json.loads(got.stdout)["meshes"]}


def _rgb(path):
    """The map's pixels as stored (sRGB-encoded, 0..1): the square above an AO map's legend strip."""
    image = read_image(path)
    assert image.shape[1] >= MIN_PIXELS
    return image[: image.shape[1], :, :3]


def test_ao_map_has_its_legend_strip(thumbs):
    """Under the AO map: the grey ramp 0 → 1 as the map encodes AO, with text; the chart layout has none."""
    _, meshes = thumbs
    ao = read_image(meshes["/World/Floor"]["thumbnails"]["ao"])[..., :3]
    w = ao.shape[1]
    assert ao.shape[0] == w + BOX_HEIGHT
    strip = ao[w:]
    bar = strip[(BAR_ROWS[0] + BAR_ROWS[1]) // 2, MARGIN:w - MARGIN, 0]
    t = (np.arange(len(bar)) + 0.5) / len(bar)
    np.testing.assert_allclose(bar, srgb_encode(t), atol=0.6 / 255)           # the ramp, left 0 to right 1
    text = strip[: BAR_ROWS[0] - 4]
    assert (text.max(-1) > 0.8).sum() > 40 and (text.max(-1) < 0.1).mean() > 0.5   # white letters on dark
    numbers = strip[BAR_ROWS[1] + 2:]
    assert (numbers[:, : w // 4].max(-1) > 0.8).any() and (numbers[:, -w // 4:].max(-1) > 0.8).any()  # 0 and 1
    charts = read_image(meshes["/World/Floor"]["thumbnails"]["charts"])
    assert charts.shape[0] == charts.shape[1]


def _ao(path):
    """Linear AO back from the sRGB PNG (8 bits: ≤ 0.9% near 1)."""
    return srgb_decode(_rgb(path))


def test_ao_is_one_in_the_open_and_dark_in_contact(thumbs):
    _, meshes = thumbs
    assert meshes["/World/Loose"]["state"] == "unbaked" and meshes["/World/Loose"]["thumbnails"] is None
    far = _ao(meshes["/World/Far"]["thumbnails"]["ao"])
    covered = far.max(-1) > 0.1                                  # texels on the chart (not the slate)
    assert covered.mean() > 0.3
    np.testing.assert_allclose(far[covered], 1.0, atol=0.02)
    floor = _ao(meshes["/World/Floor"]["thumbnails"]["ao"])[..., 0]
    h, w = floor.shape
    centre = floor[h // 2 - 4:h // 2 + 4, w // 2 - 4:w // 2 + 4]  # under the box: its contact shadow
    assert centre.max() < 0.5
    assert floor[4:12, 4:12].min() > 0.8                         # a corner of the floor far from it


def test_chart_layout_separates_charts(thumbs):
    """Charts (joined by UV edges) are the atlas's islands (xatlas pads them apart): each island of
    covered texels is one colour, and no two islands share one."""
    root, meshes = thumbs
    for path in ("/World/Crate", "/World/Floor"):
        charts = _rgb(meshes[path]["thumbnails"]["charts"])
        res = meshes[path]["prt"]["transfer"]["width"]
        scale = charts.shape[0] // res
        texels = charts[scale // 2::scale, scale // 2::scale]          # texel centres (off the grid lines)
        slate = np.all(np.abs(texels - srgb_encode(np.asarray(EMPTY))) < 2 / 255, axis=-1)   # off every chart
        islands, count = ndimage.label(~slate)
        assert count >= (6 if path == "/World/Crate" else 1)
        colours = [{tuple(np.round(c, 3)) for c in texels[islands == i]} for i in range(1, count + 1)]
        assert all(len(c) == 1 for c in colours), path                  # one colour per island
        assert len(set().union(*colours)) == count, path                # distinct islands, distinct colours
