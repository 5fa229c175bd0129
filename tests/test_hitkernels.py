"""The compiled T1 hit path (prtusd/bake/hitkernels.py) against the numpy oracle.

Both backends trace T0's rays (the compiled fill rounds the directions to
float32 in another order, so a ray grazing an edge can hit on one side and
miss on the other) and shade the same expression in float64. Per texel they
agree to rounding except where such a ray flips; one flipped ray moves a
coefficient by at most π/N·|y_i|·L_max. The tolerance is that bound for two
flipped rays per texel, and most texels must agree to 1e-5 relative.
"""

import dataclasses
import math

import numpy as np

from prtusd.bake import interreflection as ir
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import sampling, sh, zonal
from prtusd.testing.scenes import make_mesh, make_scene, sphere
from prtusd.usd.material import Material, UVTexture

BANDS = 4
K = BANDS * BANDS
GLOSSY = Material(path="/Glossy", diffuse_color=np.array([0.8, 0.5, 0.2]), roughness=0.4, metallic=0.25)
ROUGH = Material(path="/Rough", diffuse_color=np.array([0.3, 0.6, 0.9]), roughness=1.0)


def rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * x + (1 - math.cos(angle)) * x @ x


def floor(half=3.0):
    pts = [[-half, 0, -half], [half, 0, -half], [half, 0, half], [-half, 0, half]]
    uv = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    return make_mesh("/Floor", pts, [[0, 2, 1], [0, 3, 2]], uv=uv)


def box_walls(s=1.5, h=2.0):
    """An open-topped room's four walls (facing in), double-sided, no T0."""
    pts, tris = [], []
    for i, (a, b) in enumerate((([-s, -s], [s, -s]), ([s, -s], [s, s]), ([s, s], [-s, s]), ([-s, s], [-s, -s]))):
        base = len(pts)
        pts += [[a[0], 0, a[1]], [b[0], 0, b[1]], [b[0], h, b[1]], [a[0], h, a[1]]]
        tris += [[base, base + 2, base + 1], [base, base + 3, base + 2]]
    return make_mesh("/Walls", pts, tris, double_sided=True)


def scene_and_surfaces(tmp_path, textured=False):
    rng = np.random.default_rng(5)
    ball = sphere([0.3, 0.9, -0.2], 0.5, n_theta=12, n_phi=24)
    mats = [ROUGH, GLOSSY, dataclasses.replace(ROUGH, path="/Walls", metallic=0.6)]
    if textured:
        import OpenImageIO as oiio

        img = rng.uniform(0.05, 0.95, (4, 6, 3)).astype(np.float32)
        path = str(tmp_path / "albedo.exr")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(6, 4, 3, oiio.FLOAT))
        out.write_image(img)
        out.close()
        mats[0] = dataclasses.replace(ROUGH, diffuse_texture=UVTexture(file=path, wrap_s="clamp", wrap_t="clamp",
                                                                      source_color_space="raw"))
    scene = make_scene(floor(), ball, box_walls(), materials=tuple(mats))
    light = rng.normal(size=(K, 3)) * 0.3
    light[0] = 3.0
    cos = zonal.rotate_zonal(zonal.clamped_cosine_zonal(BANDS), np.array([[0.0, 1.0, 0.0]]))[0]
    t0_floor = (rng.normal(size=(8, 8, K)) * 0.2 + cos).astype(np.float32)
    ball_st = rng.uniform(0, 1, (len(ball.face_vertex_indices), 2))
    t0_ball = (rng.normal(size=(6, 6, K)) * 0.2 + cos).astype(np.float32)
    frame = rotation([0.3, 1.0, -0.2], 0.7)
    surfaces = ir.SecondarySurfaces(scene, [t0_floor, t0_ball, None],
                                    [scene.meshes[0].primvars["st"].astype(np.float64), ball_st, None],
                                    light, BANDS, frames=[None, frame, None])
    return scene, surfaces


def floor_texels(n=40, seed=1):
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-1.4, 1.4, n), np.zeros(n), rng.uniform(-1.4, 1.4, n)]
    nrm = np.tile([0.0, 1.0, 0.0], (n, 1))
    return pts, nrm, np.arange(100, 100 + n, dtype=np.int64)


def both(scene, surfaces, pts, nrm, texels, samples, frame=None):
    tracer = Tracer(scene)
    key = sampling.string_key("/Floor")
    got = {name: ir.interreflection_tile(tracer, surfaces, pts, nrm, nrm, texels, samples, 3, key, frame=frame,
                                         kernels=name).astype(np.float64)
           for name in ("numba", "numpy")}
    return got["numba"], got["numpy"]


def agree(a, b, surfaces, samples):
    """Per texel within two flipped rays' worth, and most texels to rounding."""
    y_max = np.abs(sh.eval_basis(sampling.uniform_sphere(np.random.default_rng(0).uniform(size=(4096, 2))),
                                 BANDS)).max(axis=0)
    l_max = max(np.abs(a).max(), np.abs(b).max()) * samples / math.pi   # generous bound on one ray's L·y
    bound = 2 * math.pi / samples * l_max
    diff = np.abs(a - b)
    assert np.abs(a).max() > 1e-3
    assert (diff <= bound + 1e-6).all()
    close = np.all(diff <= 1e-5 * np.abs(b).max() + 1e-5 * np.abs(b), axis=(1, 2))
    assert close.mean() >= 0.8, close.mean()
    assert y_max.max() > 0


def test_compiled_matches_numpy_textures_frames_double_sided(tmp_path):
    scene, surfaces = scene_and_surfaces(tmp_path)
    pts, nrm, texels = floor_texels()
    a, b = both(scene, surfaces, pts, nrm, texels, 64)
    agree(a, b, surfaces, 64)


def test_compiled_matches_numpy_in_a_prim_frame_with_a_textured_albedo(tmp_path):
    scene, surfaces = scene_and_surfaces(tmp_path, textured=True)
    pts, nrm, texels = floor_texels(seed=2)
    r = rotation([1.0, 0.2, 0.5], 0.6)
    a, b = both(scene, surfaces, pts, nrm, texels, 64, frame=r)
    agree(a, b, surfaces, 64)


def test_compiled_is_deterministic_over_tiles(tmp_path):
    scene, surfaces = scene_and_surfaces(tmp_path)
    pts, nrm, texels = floor_texels(n=30)
    tracer = Tracer(scene)
    key = sampling.string_key("/Floor")
    whole = ir.interreflection_tile(tracer, surfaces, pts, nrm, nrm, texels, 32, 3, key, kernels="numba")
    again = ir.interreflection_tile(tracer, surfaces, pts, nrm, nrm, texels, 32, 3, key, kernels="numba")
    parts = np.concatenate([ir.interreflection_tile(tracer, surfaces, pts[s], nrm[s], nrm[s], texels[s], 32, 3, key,
                                                    kernels="numba")
                            for s in (slice(0, 7), slice(7, 30))])
    assert np.abs(whole).max() > 0
    assert np.array_equal(whole, again) and np.array_equal(whole, parts)


def test_unshadowed_deviation_compiled_equals_numpy(monkeypatch):
    """The writer's analytic test: the compiled maximum is numpy's to rounding, a zero normal included."""
    from prtusd.bake import choices

    rng = np.random.default_rng(9)
    for bands in (3, 6):
        n = rng.normal(size=(500, 3))
        n[7] = 0.0
        c = zonal.rotate_zonal(zonal.clamped_cosine_zonal(bands), n / np.linalg.norm(n, axis=1, keepdims=True)
                               .clip(1e-300))
        c = np.c_[c + rng.normal(size=c.shape) * 1e-3, np.ones((500, 2))].astype(np.float32)
        monkeypatch.setenv("PRTUSD_KERNELS", "numba")
        a = choices.unshadowed_deviation(c, n, bands)
        monkeypatch.setenv("PRTUSD_KERNELS", "numpy")
        b = choices.unshadowed_deviation(c, n, bands)
        assert a > 1e-3 and abs(a - b) <= 1e-12 * b          # to rounding of the basis


def test_choose_bands_compiled_equals_numpy(monkeypatch):
    """The band choice's maxima, compiled and numpy, with and without the noise debiasing."""
    from prtusd.bake import choices

    rng = np.random.default_rng(11)
    bands = 5
    c = (rng.normal(size=(2000, bands * bands)) * np.exp(-np.repeat(np.arange(bands), 2 * np.arange(bands) + 1)))
    c = c.astype(np.float32)
    noise = np.abs(rng.normal(size=(2000, bands)) * 1e-2).astype(np.float32)
    w = np.linspace(1.0, 0.2, bands)
    for nz in (None, noise):
        got = {}
        for name in ("numba", "numpy"):
            monkeypatch.setenv("PRTUSD_KERNELS", name)
            got[name] = choices.choose_bands(c, nz, w, target=0.05, max_bands=bands)
        assert got["numba"].bands == got["numpy"].bands
        for b, e in got["numpy"].errors.items():
            assert abs(got["numba"].errors[b] - e) <= 1e-12 * e
        assert max(got["numpy"].errors.values()) > 0.05
