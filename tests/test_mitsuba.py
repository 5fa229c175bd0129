"""``prtusd reference`` against an independent renderer, Mitsuba 3 (``scalar_rgb``, the ``test`` extra).

The stage is converted by :mod:`prtusd.testing.mitsuba_scene` (meshes with
their shading normals, a constant dome, Lambertian materials, the
rasterizer's camera, a box filter, direct light only). The two renders
estimate the same pixel integrals, so they must agree within their combined
noise: the reference's per-pixel standard error plus Mitsuba's, estimated
from independent seeds. No model difference is allowed for:

- a diffuse sphere over a floor: Lambertian ``albedo/π`` on both sides;
- the same under a tilted Rect or Disk light alone: the reference's next-event
  estimate on the light's surface against Mitsuba's ``area`` emitter (a
  light turned the wrong way misses by z² ≈ 2,000);
- a white GGX metal ball (F = 1) at roughness 0.3 and 0.7, the ball's
  pixels: Mitsuba's ``roughconductor`` (GGX, separable exact Smith G₁) is
  :mod:`prtusd.shmath.ggx` exactly. Measured (96 px, 512 spp against
  16 × 16 spp): relative RMSE 2.7 % / 4.9 %, the noise (mean squared
  z ≈ 1.1); ``--lobe phong`` misses by 25 % / 31 % (z² 366 / 63).
"""

from __future__ import annotations

import numpy as np
import pytest

import mitsuba as mi  # the test extra installs it

from prtusd import reference
from prtusd.testing import meshes, mitsuba_scene
from prtusd.testing.arealights import area_light
from prtusd.testing import stages as stagegen
from prtusd.usd.camera import choose_camera, image_size, view_setup
from prtusd.usd.stage import open_stage, read_scene

MC_SIGMAS = 5.0
# Mitsuba's per-pixel variance comes from this many independent renders of MI_SPP paths: with k − 1
# degrees of freedom a squared difference over an estimated variance has mean up to (k−1)/(k−3), 1.15.
SEEDS, MI_SPP = 16, 16


def mitsuba_render(scene: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel mean and variance of the mean over :data:`SEEDS` independent Mitsuba renders."""
    loaded = mitsuba_scene.load(scene)
    runs = np.stack([np.array(mi.render(loaded, seed=seed, spp=MI_SPP), dtype=np.float64)
                     for seed in range(SEEDS)])
    return runs.mean(axis=0), runs.var(axis=0, ddof=1) / SEEDS


def test_reference_matches_mitsuba_on_a_diffuse_sphere_over_a_floor(tmp_path):
    stage = stagegen.sphere_over_plane(tmp_path / "sphere.usda", radius=0.5, height=0.75, segments=24, rings=12,
                                       sphere_color=(0.8, 0.5, 0.3), floor_color=(0.6, 0.6, 0.6))
    width = 64
    scene = mitsuba_scene.mitsuba_scene(stage, tmp_path / "ply", width=width, spp=MI_SPP)
    m, var_m = mitsuba_render(scene)
    ref = reference.render(stage, reference.ReferenceSettings(width=width, spp=256, model="diffuse",
                                                              background="black", jobs=2))
    assert m.shape == ref.color.shape
    inside = ref.alpha == 1.0
    assert inside.sum() > 600             # the sphere and the floor cover most of the 64 × 36 frame
    var_r = ref.stderr.astype(np.float64) ** 2
    diff = ref.color.astype(np.float64) - m
    # Per pixel: the squared difference over the combined variance averages 1 for the same integrals.
    z2 = diff[inside] ** 2 / (var_r[inside] + var_m[inside])
    assert 0.6 < z2.mean() < 1.5, z2.mean()
    # The image means agree within their standard errors (≈ 0.1 % of the mean: 5σ resolves a 0.75 %
    # model difference).
    se = np.sqrt(var_r[inside].sum(0) + var_m[inside].sum(0)) / inside.sum()
    mean = ref.color[inside].astype(np.float64).mean(0)
    assert np.all(se < 0.0015 * mean)
    assert np.all(np.abs(diff[inside].mean(0)) < MC_SIGMAS * se), (diff[inside].mean(0), se)


def test_converter_refuses_what_it_cannot_convert(tmp_path):
    sky = np.ones((8, 16, 3), np.float32)
    sky[2, 3] = 5.0
    env = meshes.write_latlong_exr(tmp_path / "sky.exr", sky, half=False)
    stage = stagegen.sphere_over_plane(tmp_path / "sky.usda", environment=env, segments=8, rings=4)
    with pytest.raises(ValueError, match="constant domes"):
        mitsuba_scene.mitsuba_scene(stage, tmp_path / "ply", width=16)


def ball_pixels(stage, width, centre, radius):
    """Pixels whose centre ray meets the sphere (centre, radius): the ball's silhouette, shrunk by the caller."""
    st = open_stage(str(stage))
    cam = choose_camera(st, read_scene(st), None, None)
    w, h = image_size(cam, width, None)
    view = view_setup(cam, w, h)
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    ndc = np.stack([2 * xs / w - 1, 1 - 2 * ys / h, np.ones_like(xs), np.ones_like(xs)], -1).reshape(-1, 4)
    far = ndc @ np.linalg.inv(view.view_proj).T
    d = far[:, :3] / far[:, 3:] - view.eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    oc = view.eye - np.asarray(centre, float)
    b = d @ oc
    return (b * b - (oc @ oc - radius ** 2) > 0).reshape(h, w)


@pytest.mark.parametrize("roughness", [0.3, 0.7])
def test_reference_matches_mitsuba_on_a_ggx_metal_ball(tmp_path, roughness):
    """A white GGX metal (F = 1) ball over a floor, the default ``--lobe ggx``: Mitsuba's roughconductor.

    Over the ball's pixels only (direct light: they see the dome, the floor
    only occludes; the floor's dielectric Fresnel is not converted). The
    model is the same on both sides (GGX D, separable exact Smith G₁, F = 1).
    """
    stage = stagegen.sphere_over_plane(tmp_path / "metal.usda", radius=0.5, height=0.75, segments=48, rings=24,
                                       sphere_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=roughness)
    width = 96
    scene = mitsuba_scene.mitsuba_scene(stage, tmp_path / "ply", width=width, spp=MI_SPP)
    assert sum(v.get("bsdf", {}).get("type") == "roughconductor" for v in scene.values() if isinstance(v, dict)) == 1
    m, var_m = mitsuba_render(scene)
    ref = reference.render(stage, reference.ReferenceSettings(width=width, spp=512, background="black", jobs=2))
    ball = ball_pixels(stage, width, (0.0, 0.75, 0.0), 0.45) & (ref.alpha == 1.0)
    assert ball.sum() > 100
    var_r = ref.stderr.astype(np.float64) ** 2
    diff = ref.color.astype(np.float64) - m
    z2 = diff[ball] ** 2 / (var_r[ball] + var_m[ball])
    assert 0.6 < z2.mean() < 1.5, z2.mean()
    se = np.sqrt(var_r[ball].sum(0) + var_m[ball].sum(0)) / ball.sum()
    mean = ref.color[ball].astype(np.float64).mean(0)
    assert np.all(se < 0.006 * mean)             # 5σ resolves a 3 % model difference (Phong: 25–30 %)
    assert np.all(np.abs(diff[ball].mean(0)) < MC_SIGMAS * se), (diff[ball].mean(0), se, mean)


@pytest.mark.parametrize("kind", ["RectLight", "DiskLight"])
def test_reference_matches_mitsuba_under_an_area_light(tmp_path, kind):
    """A Rect or Disk light (one-sided along −Z, tilted, off to the side) over a sphere and a floor: the reference's
    next-event estimate on the light's surface and Mitsuba's area emitter agree within their noise."""
    b = stagegen.StageBuilder(tmp_path / "area.usda")
    mat = b.material("Grey", diffuse_color=(0.7, 0.6, 0.5), specular_color=(0, 0, 0), roughness=1.0)
    b.mesh("Floor", meshes.plane(2.0), material=mat)
    b.mesh("Ball", meshes.uv_sphere(0.5, segments=24, rings=12), material=mat, translate=(0.0, 0.75, 0.0))
    size = dict(width=1.5, height=0.8) if kind == "RectLight" else dict(radius=0.6)
    area_light(b, kind, "Lamp", translate=(1.2, 2.2, 0.4), facing=(-1.2, -1.6, -0.4), intensity=4.0, **size)
    b.camera(eye=(0.0, 1.6, 4.5), target=(0.0, 0.4, 0.0))
    stage = b.save()
    width = 48
    m, var_m = mitsuba_render(mitsuba_scene.mitsuba_scene(stage, tmp_path / "ply", width=width, spp=MI_SPP))
    ref = reference.render(stage, reference.ReferenceSettings(width=width, spp=128, model="diffuse",
                                                              background="black", jobs=2))
    inside = ref.alpha == 1.0
    assert inside.sum() > 300
    var_r = ref.stderr.astype(np.float64) ** 2
    diff = ref.color.astype(np.float64) - m
    z2 = diff[inside] ** 2 / (var_r[inside] + var_m[inside] + 1e-30)
    assert 0.6 < z2.mean() < 1.5, z2.mean()
    se = np.sqrt(var_r[inside].sum(0) + var_m[inside].sum(0)) / inside.sum()
    assert np.all(np.abs(diff[inside].mean(0)) < MC_SIGMAS * se), (diff[inside].mean(0), se)
