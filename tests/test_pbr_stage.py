"""The bundled real-content stage (stages/pbr.usda, prtusd/testing/pbrstage.py) bakes, checks and renders
with every material feature handled: no warning from the bake or the render, check's only warnings the
three MaterialX findings usd-core cannot resolve; the leaf is cut, the lava glows, the orb's bands differ."""

from __future__ import annotations

import numpy as np

from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.core.progress import RecordingReporter
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing.pbrstage import pbr_stage
from prtusd.tools.check import check_stage
from prtusd.usd.stage import open_stage, read_scene


def test_pbr_stage_bakes_checks_and_renders(gl, stage_dir, sky_exr):
    path = pbr_stage(stage_dir / "pbr.usda", environment=sky_exr)[0]
    out = stage_dir / "pbr_baked.usda"
    recorder = RecordingReporter()
    pipeline.bake_stage(str(path), str(out), bake.BakeSettings.fixed(resolution=24, samples=16, bands=3, jobs=2),
                        report=recorder)
    assert not recorder.warnings, recorder.warnings
    result = check_stage(out)
    assert result.ok, result.lines()
    assert len(result.warnings) == 3 and all("MaterialX" in f.message for f in result.warnings), result.lines()
    render_report = RecordingReporter()
    with Renderer(out, RenderSettings(width=160, height=90, background="black"), render_report, gl=gl) as r:
        frame = r.render()
    assert not render_report.warnings, render_report.warnings
    scene = read_scene(open_stage(str(path)))
    ids = {m.path.rsplit("/", 1)[-1]: i for i, m in enumerate(scene.meshes)}
    prim = frame.aovs["primId"][..., 0]
    rgb = frame.color[..., :3].astype(np.float64)
    assert (prim == ids["Leaf"]).sum() > 50
    lava = rgb[prim == ids["Lava"]]
    assert lava.size and lava[:, 0].max() > 2.5 * np.median(lava[:, 0])   # glowing cracks on a dark crust
    assert {"RedBall", "BlueBall"} <= {k for k, v in ids.items() if (prim == v).sum() > 20}
    red, blue = rgb[prim == ids["RedBall"]].mean(0), rgb[prim == ids["BlueBall"]].mean(0)
    assert red[0] > red[2] and blue[2] > blue[0]          # the MaterialX colours, not the fallback grey
