"""The compiled T0 kernels (prtusd/bake/kernels.py) against the numpy oracle and the closed form.

- both backends of :func:`prtusd.bake.transfer.transfer_tile` estimate the floor-under-a-sphere
  closed form (:func:`prtusd.testing.scenes.cap_transfer`) within 5 standard errors of N rays;
- on the same seed they agree to float32 rounding of the directions: no coefficient moves by more
  than two flipped grazing rays (2·π/N·max|y_l|), nearly all texels to 1e-5, fixed, adaptive and
  in a prim frame R;
- the compiled path is deterministic and independent of the tiling and of the threads (bit for bit);
- its pieces: directions and origins equal the numpy ones to float32 rounding, the basis equals
  :func:`prtusd.shmath.sh.eval_basis` (fast path and recurrence), the backend switch, the
  compilation cache in ``NUMBA_CACHE_DIR``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from prtusd.bake import kernels, transfer
from prtusd.geometry.raytrace import Tracer
from prtusd.shmath import sampling, sh, zonal
from prtusd.testing.scenes import cap_transfer, make_scene, plane, sphere

CENTER, RADIUS = np.array([0.0, 1.0, 0.0]), 0.5
UP = np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def floor():
    """A floor under a floating sphere, and 200 floor points in and around its shadow."""
    tracer = Tracer(make_scene(plane(3.0), sphere(CENTER, RADIUS)))
    rng = np.random.default_rng(4)
    pts = np.zeros((200, 3))
    pts[:, [0, 2]] = rng.uniform(-1.2, 1.2, size=(200, 2))
    n = np.tile(UP, (len(pts), 1))
    return tracer, pts, n, np.arange(1000, 1200, dtype=np.int64)


def tile(floor, kernels_name, samples=256, bands=3, seed=0, key=9, **kw):
    tracer, pts, n, texels = floor
    return transfer.transfer_tile(tracer, pts, n, n, texels, samples, bands, seed, key,
                                  zonal.clamped_cosine_zonal(bands), kernels=kernels_name, **kw)


def flip_bound(samples: int, bands: int, flips: int = 2) -> np.ndarray:
    """(B²,) what ``flips`` rays flipping between occluded and visible move each coefficient by at most."""
    l = np.repeat(np.arange(bands), 2 * np.arange(bands) + 1)
    return flips * np.pi / samples * np.sqrt((2 * l + 1) / (4 * np.pi))


@pytest.mark.parametrize("name", ["numba", "numpy"])
def test_both_backends_estimate_the_closed_form(floor, name):
    samples, bands = 256, 3
    got, _, rays = transfer.split_tile(tile(floor, name, samples, bands), bands)
    assert np.all(rays == samples)
    _, pts, n, _ = floor
    unshadowed = zonal.rotate_zonal(zonal.clamped_cosine_zonal(bands), n)
    for p, row, base in zip(pts, got, unshadowed):
        cap, var = cap_transfer(p, UP, CENTER, RADIUS, bands)
        err = np.sqrt(var / samples) + 1e-6            # i.i.d. bound; the stratified pattern does better
        assert np.all(np.abs(row - (base - cap)) <= 5 * err)


@pytest.mark.parametrize("kw", [{}, {"tolerance": 0.02}, {"frame": "rotated"}],
                         ids=["fixed", "adaptive", "frame"])
def test_compiled_and_numpy_agree(floor, kw):
    samples, bands = 128, 4
    if kw.get("frame") == "rotated":
        c, s = np.cos(0.7), np.sin(0.7)
        kw = {"frame": np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])}
    a = tile(floor, "numba", samples, bands, **kw)
    b = tile(floor, "numpy", samples, bands, **kw)
    ca, na, ra = transfer.split_tile(a, bands)
    cb, nb, rb = transfer.split_tile(b, bands)
    same = ra == rb                                       # a flipped ray may change an adaptive texel's stop
    assert same.mean() >= 0.98
    if "tolerance" not in kw:
        assert same.all()
    assert np.all(np.abs(ca[same] - cb[same]) <= flip_bound(samples, bands) + 1e-6)
    close = np.abs(ca[same] - cb[same]).max(axis=1) <= 1e-5
    assert close.mean() >= 0.97
    np.testing.assert_allclose(na[same][close], nb[same][close], rtol=1e-3, atol=1e-9)
    assert ra.min() >= 1 and ra.max() <= samples


def test_compiled_tiles_are_deterministic_and_independent_of_tiling_and_threads(floor):
    tracer, pts, n, texels = floor
    z = zonal.clamped_cosine_zonal(5)

    def run(sl, **kw):             # 256 rays: a 200-texel tile is traced in several batches (BATCH_RAYS)
        return transfer.transfer_tile(tracer, pts[sl], n[sl], n[sl], texels[sl], 256, 5, 3, 17, z,
                                      kernels="numba", **kw)

    assert 200 * 256 > transfer.BATCH_RAYS

    for kw in ({}, {"tolerance": 0.03}):
        whole = run(slice(None), **kw)
        np.testing.assert_array_equal(whole, run(slice(None), **kw))
        cuts = [0, 7, 100, 101, 200]
        pieces = [run(slice(a, b), **kw) for a, b in zip(cuts[:-1], cuts[1:])]
        np.testing.assert_array_equal(whole, np.concatenate(pieces))
        with ThreadPoolExecutor(2) as pool:
            threaded = list(pool.map(lambda ab: run(slice(*ab), **kw), zip(cuts[:-1], cuts[1:])))
        np.testing.assert_array_equal(whole, np.concatenate(threaded))
    other_seed = transfer.transfer_tile(tracer, pts, n, n, texels, 256, 5, 4, 17, z, kernels="numba")
    assert not np.array_equal(run(slice(None)), other_seed)


def test_filled_rays_are_the_numpy_rays(floor):
    tracer, pts, _, texels = floor
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(len(pts), 3))
    normals[:5] = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1e-9, -1], [0, 0, -1e-9]]   # Duff's branch, the axes
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    geo = normals + 0.3 * rng.normal(size=normals.shape)
    count, seed, key = 32, 5, 123
    tables = kernels.cached_tables(3)
    origins, local, coeffs = np.empty((len(pts), 3), np.float32), np.empty((len(pts), 3)), np.empty((len(pts), 9))
    kernels.prepare(pts, geo, normals, np.eye(3), 1e-3, np.ones(9), 3, *tables, origins, local, coeffs)
    np.testing.assert_allclose(origins, tracer.offset(pts, geo, normals, epsilon=1e-3), atol=1e-7)
    np.testing.assert_allclose(coeffs, sh.eval_basis(normals, 3), atol=1e-12)
    base1, base2 = kernels.stream_bases(seed, key)
    for stream, base in ((1, base1), (2, base2)):            # a texel's hash is mix64(base ^ texel)
        expect = sampling.hash_key(seed, key, texels, stream)
        np.testing.assert_array_equal(sampling.mix64(base ^ texels.astype(np.uint64)), expect)
    u0, cphi, sphi = sampling.base_pattern(count)
    org, dirs, world = (np.empty((len(pts) * count, 3), np.float32) for _ in range(3))
    rows = np.arange(len(pts), dtype=np.int64)
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    kernels.fill_rays(origins, local, texels, rows, base1, base2, u0, cphi, sphi, R, True,
                      org, dirs, world)
    expect = sampling.texel_directions(count, seed, key, texels, local).reshape(-1, 3)
    np.testing.assert_allclose(dirs, expect, atol=1e-6)
    np.testing.assert_allclose(world, (expect.astype(np.float64) @ R.T), atol=1e-6)
    np.testing.assert_array_equal(org, np.repeat(origins, count, axis=0))


@pytest.mark.parametrize("bands", [1, 3, 5, 7])
def test_compiled_basis_is_the_reference_basis(bands):
    d = np.random.default_rng(bands).normal(size=(500, 3))
    d = (d / np.linalg.norm(d, axis=1)[:, None]).astype(np.float32)
    got = kernels.basis(d, bands, *kernels.cached_tables(bands))
    np.testing.assert_allclose(got, sh.eval_basis(d.astype(np.float64), bands, method="general"), atol=1e-12)


def test_compilation_is_cached_in_the_user_cache_dir(tmp_path):
    """NUMBA_CACHE_DIR (a read-only site-packages' fallback) receives the compiled kernels, and a second
    process loads them instead of compiling."""
    code = "from prtusd.bake import kernels; kernels.warm_up()"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    index = sorted(p.name for p in tmp_path.rglob("*.nbi"))
    assert any(name.startswith("kernels.fill_rays") for name in index)
    assert any(name.startswith("kernels.accumulate") for name in index)
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*.nbc")}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*.nbc")} == stamps


def test_backend_switch(monkeypatch):
    monkeypatch.delenv(kernels.KERNELS_ENV, raising=False)
    assert kernels.backend() == "numba"
    monkeypatch.setenv(kernels.KERNELS_ENV, "numpy")
    assert kernels.backend() == "numpy"
    assert kernels.backend("numba") == "numba"           # the argument wins over the environment
    with pytest.raises(ValueError, match="kernels must be"):
        kernels.backend("fortran")
