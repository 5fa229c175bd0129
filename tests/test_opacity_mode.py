"""UsdPreviewSurface ``opacityMode`` on a translucent surface (docs/materials.md).

A glossy dielectric card (opacity 0.5, roughness 0.3) over a bright floor under a dome, seen at a
slant so that the floor shows through it: ``presence`` weighs the card's whole shading by its
opacity, ``transparent`` (the fallback) its diffuse only. The renderer (alpha-to-coverage, the
specular of the covered samples weighed n/k) and the reference (hits kept with probability opacity,
their specular weighed 1/opacity) agree in either mode, and ``transparent`` is brighter by the
card's specular share.
"""

from __future__ import annotations

import math

import numpy as np

from prtusd import reference
from prtusd.bake import pipeline
from prtusd.bake import settings as bake
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.testing import looks
from prtusd.testing.meshes import plane
from prtusd.usd.stage import open_stage, read_scene

OPACITY = 0.5


def _card(builder, mode: str | None):
    mat = builder.material("Glass", diffuse_color=(0.05, 0.05, 0.05), roughness=0.3, opacity=OPACITY)
    if mode is not None:
        looks.surface_input(builder, mat, "opacityMode", mode)
    floor = builder.material("Floor", diffuse_color=(0.9, 0.9, 0.9), roughness=1.0)
    builder.mesh("Floor", plane(4.0), material=floor)
    builder.mesh("Card", plane(0.8, center=(0.0, 0.3, 0.0)), material=mat)
    builder.dome(intensity=1.0)
    builder.camera(eye=(0.0, 1.2, 1.6), target=(0.0, 0.3, 0.0))
    return builder.save()


def test_transparent_adds_the_specular_presence_scales_it(gl, stage_builder, stage_dir):
    """Card pixels, renderer vs reference, per mode: relative RMSE within the reference's noise
    (stderr of 256 samples) and 7 % for PRT's own error in quadrature (measured: 0.076 and 0.087
    with noise 0.055 and 0.064); the transparent − presence difference,
    the card's specular times (1 − opacity), the same in both within 4 reference stderrs + 15 %."""
    kw = dict(width=48, height=48, background="black")
    means, refs, frames = {}, {}, {}
    for mode in ("transparent", "presence", None):
        path = _card(stage_builder(f"card_{mode}.usda"), mode)
        scene = read_scene(open_stage(str(path)))
        card = scene.materials[int(scene.meshes[1].face_material[0])]
        assert card.translucent and card.opacity_mode == (mode or "transparent")
        baked = stage_dir / f"card_{mode}_baked.usda"      # the visibility 1 - opacity in either mode
        pipeline.bake_stage(str(path), str(baked), bake.BakeSettings.fixed(resolution=32, samples=128, bands=5, jobs=2))
        if mode is None:                                   # the fallback draws as transparent
            with Renderer(baked, RenderSettings(method="tp", msaa=4, **kw), None, gl=gl) as r:
                assert np.array_equal(r.render().color, frames["transparent"])
            continue
        ref = reference.render(path, reference.ReferenceSettings(spp=256, jobs=2, **kw))
        with Renderer(baked, RenderSettings(method="tp", msaa=4, **kw), None, gl=gl) as r:
            frame = r.render()
        frames[mode] = frame.color
        region = np.zeros((48, 48), bool)
        region[18:34, 16:32] = True                         # inside the card's silhouette
        assert (frame.aovs["primId"][..., 0][region] == 1).all()
        a = frame.color[..., :3].astype(np.float64)[region]
        b = ref.color[..., :3].astype(np.float64)[region]
        err = math.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2))
        noise = math.sqrt(np.sum(ref.stderr.astype(np.float64)[region] ** 2) / np.sum(b ** 2))
        assert noise < 0.07 and err < math.hypot(noise, 0.07), (mode, err, noise)
        means[mode] = a.mean(), b.mean()
        refs[mode] = float(np.sqrt(np.mean(ref.stderr.astype(np.float64)[region] ** 2)) / math.sqrt(region.sum()))
    d_render = means["transparent"][0] - means["presence"][0]
    d_ref = means["transparent"][1] - means["presence"][1]
    sigma = math.hypot(refs["transparent"], refs["presence"])
    assert d_ref > 10 * sigma and d_render > 0.05 * means["presence"][0], (d_render, d_ref, sigma)
    assert abs(d_render - d_ref) < 4 * sigma + 0.15 * d_ref, (d_render, d_ref, sigma, means)
