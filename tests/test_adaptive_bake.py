"""The default bake end to end: per-prim modes, bands, resolutions, sampling, budget, incremental.

Every bake here is small (32–96² textures, at most 128 rays per texel) and goes
through :func:`prtusd.bake.bake_stage` or the ``prtusd`` command, so these
tests check the decisions as the pipeline makes and records them in the
layer, not the choice functions of :mod:`prtusd.bake.choices` alone.

Stages
------
- ``open_top``: a plane ``/World/Top`` (half-size 1, facing +Y) with a sphere
  ``/World/Ball`` (radius 0.5) centred 1.5 *below* it, under a sky. Every ray
  of the plane's upper hemisphere escapes, so nothing occludes the plane:
  it must go analytic. The ball sees the plane's underside: it keeps a
  texture. (A floor *under* a sphere is occluded by it; a box has faces that
  see any floor.)
- ``sphere_over_plane`` (tests/conftest.py): the paper's floating sphere over
  a 2-triangle floor.

Tolerances
----------
- FLOAT32 = 1e-5 relative: analytic against textured frames of an
  unoccluded plane. The control variate makes every textured texel exactly
  the clamped cosine ``c_i(n)`` (float64, stored as float32: 6e-8 relative),
  and the plane's normal is constant, so bilinear filtering and dilation
  change nothing; what is left is float32 shading arithmetic over ≤ 25 terms
  (tests/test_render.py's FLOAT32).
- Resolution rounding: :func:`prtusd.bake.choices.nice_resolution` moves the
  wanted size by at most √1.5 per axis either way, so one prim's R² may move
  by 1.5× either way and a ratio of two bakes' Σ R² by 1.5× either way of the
  ideal ¼: [1/6, 3/8].
- Adaptive sampling: a penumbra texel (occluded share p ≈ 0.2–0.8) has a
  standard error ``π·y₀₀·sqrt(p(1−p)/N) ≥ 0.022`` in T₀₀ alone at a
  256-ray cap (more in the l = 1, 2 coefficients), over the 0.02 tolerance,
  so it must use the whole cap; an open texel has zero variance after round
  0 (:func:`prtusd.bake.transfer.first_round_samples`, 45 rays at 0.02). Unbiasedness: coefficients within 4
  standard errors (theirs and the 4096-ray reference's, each bounded by its
  band's noise power) of a fixed 4096-ray estimate; 4σ of a Gaussian fails
  6e-5 of the time per coefficient.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd

from prtusd.bake import pipeline, transfer
from prtusd.bake import settings as bk
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath import sampling
from prtusd.shmath import zonal as zonal_m
from prtusd.store import record
from prtusd.testing import meshes as meshes_m
from prtusd.testing import stages as stagegen
from prtusd.usd import schema

PRTUSD = [sys.executable, "-m", "prtusd"]
FLOAT32 = 1e-5
#: A ratio of two bakes' Σ R² may sit this factor either side of the ideal (module docs).
NICE_AREA_STEP = 1.5


def cli(*args, check=True):
    proc = subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


#: Adaptive sampling of the small bakes: a 128-ray cap and a tolerance of 0.02, so that the first round
#: (:func:`prtusd.bake.transfer.first_round_samples`: 45 rays) is under the cap and open texels visibly stop early.
CAP, TOLERANCE = 128, 0.02


def small(**kw) -> bk.BakeSettings:
    """Default (adaptive) settings, small: 32² unless asked, :data:`CAP` and :data:`TOLERANCE`, two threads."""
    kw.setdefault("resolution", 32)
    kw.setdefault("samples", CAP)
    kw.setdefault("tolerance", TOLERANCE)
    kw.setdefault("jobs", 2)
    return bk.BakeSettings(**kw)


def records(layer_path) -> dict:
    stage = Usd.Stage.Open(str(layer_path))
    return {str(p.GetPath()): schema.read_transfer(p) for p in stage.Traverse() if schema.read_transfer(p)}


@pytest.fixture(scope="module")
def sky(tmp_path_factory) -> Path:
    """A sky with a sun: light with structure in every band."""
    folder = tmp_path_factory.mktemp("sky")
    return meshes_m.write_latlong_exr(folder / "sky.exr", meshes_m.sky_image(16, 32))


@pytest.fixture(scope="module")
def smooth_sky(tmp_path_factory) -> Path:
    """The same sky without its sun: structure in the low bands only (a sun's high bands make every
    material, diffuse included, need all five)."""
    folder = tmp_path_factory.mktemp("smooth_sky")
    return meshes_m.write_latlong_exr(folder / "sky.exr", meshes_m.sky_image(16, 32, sun_radiance=0.0))


@pytest.fixture(scope="module")
def open_top(tmp_path_factory, sky) -> Path:
    """The open-top stage of the module docs."""
    folder = tmp_path_factory.mktemp("open_top")
    b = stagegen.StageBuilder(folder / "open_top.usda")
    mat = b.material("Grey", diffuse_color=(0.6, 0.5, 0.4), roughness=0.6)
    b.mesh("Top", meshes_m.plane(1.0), material=mat)
    b.mesh("Ball", meshes_m.uv_sphere(0.5, segments=24, rings=12), material=mat, translate=(0.0, -1.5, 0.0))
    b.dome(texture=sky)
    b.camera(eye=(0.0, 2.5, 2.5), target=(0.0, 0.0, 0.0))
    return b.save()


@pytest.fixture(scope="module")
def open_top_baked(open_top, tmp_path_factory):
    """(layer, BakeResult) of the default bake of ``open_top``."""
    out = tmp_path_factory.mktemp("open_top_bake") / "baked.usda"
    return out, pipeline.bake_stage(str(open_top), str(out), small())


def interior(frame, prim_id):
    """Pixels whose 3×3 neighbourhood ``prim_id`` covers fully: MSAA edge pixels mix in what lies behind."""
    full = (frame.aovs["primId"][..., 0] == prim_id) & (frame.color[..., 3] == 1.0)
    out = full.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out &= np.roll(np.roll(full, dy, axis=0), dx, axis=1)
    out[[0, -1], :] = False                                    # np.roll wraps around: drop the border
    out[:, [0, -1]] = False
    return out


def render(layer, gl, method):
    assert gl.ctx.error == "GL_NO_ERROR"
    with Renderer(str(layer), RenderSettings(width=96, method=method), gl=gl) as r:
        frame = r.render()
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
        analytic = r.index.current.analytic_prims
    assert gl.ctx.error == "GL_NO_ERROR"
    assert frame.fallback_prims == []                          # analytic is baked, not a missing texture
    return frame, ids, analytic


# ----------------------------------------------------------------- analytic prims

def test_unoccluded_prim_gets_no_texture_and_check_accepts_it(open_top_baked):
    out, result = open_top_baked
    d = result.decisions
    assert d["/World/Top"]["mode"]["value"] == "analytic", d["/World/Top"]["mode"]
    assert d["/World/Top"]["mode"]["deviation"] <= 1e-6         # exact control variate, stored as float32
    assert d["/World/Ball"]["mode"]["value"] == "texture", d["/World/Ball"]["mode"]
    rec = records(out)
    assert rec["/World/Top"].mode == "analytic" and rec["/World/Top"].file == ""
    assert rec["/World/Ball"].mode == "texture" and Path(rec["/World/Ball"].file).is_file()
    assert json.loads(rec["/World/Top"].decisions)["mode"]["value"] == "analytic"
    exrs = sorted(p.name for p in record.texture_folder(out).glob("*.exr"))
    assert exrs == [Path(rec["/World/Ball"].file).name] and record.is_texture_name(exrs[0])
    assert exrs[0].startswith(record.texture_stem("/World/Ball") + ".transfer.")
    # Bytes count the ball's texture alone: R²·B²·(2 | 4).
    ball = d["/World/Ball"]
    per_channel = 2 if ball["precision"]["value"] == "half" else 4
    assert result.bytes["textureBytes"] == 32 * 32 * ball["bands"]["value"] ** 2 * per_channel

    doc = json.loads(cli("inspect", out, "--json").stdout)
    meshes = {m["path"]: m for m in doc["meshes"]}
    assert meshes["/World/Top"]["prt"]["mode"] == "analytic"
    assert meshes["/World/Top"]["state"] == "fresh" and meshes["/World/Top"]["textureBytes"] == 0
    assert meshes["/World/Ball"]["state"] == "fresh"
    assert doc["textureBytes"] == result.bytes["textureBytes"]
    assert cli("check", out).returncode == 0


@pytest.mark.parametrize("method", ["diffuse", "tpfl"])
def test_analytic_prim_renders_as_its_forced_texture(open_top, open_top_baked, gl, tmp_path, method):
    """The renderer's clamped cosine from the normal against a baked (float) texture of the same plane."""
    out, _ = open_top_baked
    forced = tmp_path / "forced.usda"
    if method == "diffuse":          # once through the command line, once through the library
        cli("bake", open_top, "-o", forced, "--resolution", 32, "--samples", CAP, "--tolerance", TOLERANCE,
            "--no-analytic", "--precision", "float", "--quiet")
    else:
        pipeline.bake_stage(str(open_top), str(forced), small(analytic=False, precision="float"))
    assert records(forced)["/World/Top"].mode == "texture"
    a, ids, analytic = render(out, gl, method)
    b, _, none = render(forced, gl, method)
    assert analytic == ["/World/Top"] and none == []
    top = interior(a, ids["/World/Top"]) & interior(b, ids["/World/Top"])
    assert top.sum() > 1000
    ca, cb = a.color[top][:, :3], b.color[top][:, :3]
    assert ca.min() > 0.05                                     # lit, not a fallback black
    np.testing.assert_allclose(ca, cb, rtol=FLOAT32, atol=FLOAT32 * float(cb.max()))


# ----------------------------------------------------------------- bands

def test_rough_prim_gets_fewer_bands_than_a_glossy_one(sphere_over_plane, smooth_sky, tmp_path):
    """Dielectric sphere and floor, roughness 1 (cosⁿ lobe of low n) against 0.1 (a sharp one)."""
    bands = {}
    for roughness in (1.0, 0.1):
        stage = sphere_over_plane(f"r{roughness}.usda", environment=smooth_sky, roughness=roughness,
                                  segments=24, rings=12)
        # The default cap and tolerance: band power is debiased by the noise estimate, so noisier bakes
        # see less structure (fewer bands); at 256 rays the shadow's own high bands are visible.
        result = pipeline.bake_stage(str(stage), str(tmp_path / f"r{roughness}.usda"),
                               small(samples=256, tolerance=0.005))
        bands[roughness] = {p: d["bands"]["value"] for p, d in result.decisions.items()}
        for p, d in result.decisions.items():
            assert d["bands"]["reason"] and 1 <= d["bands"]["value"] <= 5
    assert bands[1.0]["/World/Sphere"] < bands[0.1]["/World/Sphere"], bands
    assert bands[1.0]["/World/Floor"] <= bands[0.1]["/World/Floor"], bands    # its shadow keeps 5 here


# ----------------------------------------------------------------- resolution and budget

def _resolutions(result) -> dict:
    return {p: d["resolution"]["value"] for p, d in result.decisions.items()}


def test_half_the_texel_density_quarters_the_bytes(sphere_over_plane, tmp_path):
    # Scene diagonal ~ 5.7: 24 texels per unit asks ~96 across the floor, ~60 across the sphere's charts.
    stage = sphere_over_plane(segments=24, rings=12)
    res, nbytes = {}, {}
    for density in (24.0, 12.0):
        out = tmp_path / f"d{density:g}.usda"
        result = pipeline.bake_stage(str(stage), str(out), small(resolution=None, texel_density=density, bands=3,
                                                           precision="half", analytic=False))
        res[density], nbytes[density] = _resolutions(result), result.bytes["textureBytes"]
        # textureBytes is Σ R²·B²·2 (half, 3 bands forced).
        assert nbytes[density] == sum(r * r * 9 * 2 for r in res[density].values())
        for p, d in result.decisions.items():
            assert d["resolution"]["requested"] == density
    assert all(res[12.0][p] < res[24.0][p] for p in res[24.0]), res
    ratio = sum(r * r for r in res[12.0].values()) / sum(r * r for r in res[24.0].values())
    assert 0.25 / NICE_AREA_STEP <= ratio <= 0.25 * NICE_AREA_STEP, (ratio, res)
    assert nbytes[12.0] / nbytes[24.0] == pytest.approx(ratio, rel=1e-12)


def test_a_small_budget_forces_smaller_textures(sphere_over_plane, tmp_path):
    stage = sphere_over_plane(segments=24, rings=12)
    free = pipeline.bake_stage(str(stage), str(tmp_path / "free.usda"),
                         small(resolution=None, texel_density=24.0, analytic=False))
    budget_mb = 0.3 * free.bytes["textureBytes"] / 1e6
    tight = pipeline.bake_stage(str(stage), str(tmp_path / "tight.usda"),
                          small(resolution=None, texel_density=24.0, analytic=False, budget_mb=budget_mb))
    assert tight.bytes["textureBytes"] <= budget_mb * 1e6
    r_free, r_tight = _resolutions(free), _resolutions(tight)
    assert all(r_tight[p] <= r_free[p] for p in r_free) and r_tight != r_free, (r_free, r_tight)
    for d_free, d_tight in zip(free.decisions.values(), tight.decisions.values()):
        assert d_free["resolution"]["density"] == d_free["resolution"]["requested"] == 24.0
        assert d_tight["resolution"]["density"] < 24.0          # the budget scaled the density down ...
        assert "budget" in d_tight["resolution"]["reason"]      # ... and the reason says so


# ----------------------------------------------------------------- adaptive sampling

@pytest.fixture(scope="module")
def box_over_floor(tmp_path_factory):
    """A 0.5-cube floating 0.5 above a 4×4 floor: a known shadow under a constant dome."""
    folder = tmp_path_factory.mktemp("box_over_floor")
    b = stagegen.StageBuilder(folder / "box.usda")
    b.mesh("Floor", meshes_m.plane(2.0))
    b.mesh("Box", meshes_m.box(0.25), translate=(0.0, 0.75, 0.0))
    b.dome()
    return b.save()


def test_adaptive_sampling_stops_on_open_texels_and_not_in_penumbra(box_over_floor):
    from prtusd.geometry.raytrace import Tracer
    from prtusd.usd.stage import read_scene

    scene = read_scene(str(box_over_floor))
    tracer = Tracer(scene)
    bands, cap, tol = 5, 256, TOLERANCE
    n0 = transfer.first_round_samples(cap, tol)                       # round 0: 45 rays
    assert n0 < cap
    up = np.array([0.0, 1.0, 0.0])
    # Open: the box's top face (nothing above it). Penumbra: the floor under the box's edge, where half
    # the sky's solid angle near the zenith is blocked and half is not.
    open_pts = np.array([[x, 1.0, z] for x in (-0.2, 0.0, 0.2) for z in (-0.2, 0.1)])
    shadow_pts = np.array([[0.25, 0.0, z] for z in (-0.2, -0.1, 0.0, 0.1, 0.2)] + [[0.3, 0.0, 0.3]])
    pts = np.concatenate([open_pts, shadow_pts])
    normals = np.broadcast_to(up, pts.shape).copy()
    texels = np.arange(len(pts), dtype=np.int64)
    zonal = zonal_m.clamped_cosine_zonal(bands)
    key = sampling.string_key("/World/Probe")
    got = transfer.transfer_tile(tracer, pts, normals, normals, texels, cap, bands, 0, key, zonal, tolerance=tol)
    coeffs, noise, rays = transfer.split_tile(got, bands)
    n_open = len(open_pts)
    assert (rays[:n_open] == n0).all(), rays                      # stopped after round 0 ...
    np.testing.assert_allclose(coeffs[:n_open], zonal_m.rotate_zonal(zonal, normals[:n_open]), atol=1e-6)  # ... exactly
    assert (noise[:n_open] == 0).all()
    assert (rays[n_open:] == cap).all(), rays                     # a penumbra never reaches 0.02 at 256 rays
    # Unbiased: the adaptive estimate against 4096 fixed rays, within 4 of their combined standard errors.
    ref = transfer.transfer_tile(tracer, pts[n_open:], normals[n_open:], normals[n_open:], texels[n_open:], 4096,
                           bands, 1, key, zonal)
    ref_c, ref_noise, _ = transfer.split_tile(ref, bands)
    # Per coefficient variance is at most its band's noise power (a sum over m of variances).
    var = (np.repeat(noise[n_open:], 2 * np.arange(bands) + 1, axis=1)
           + np.repeat(ref_noise, 2 * np.arange(bands) + 1, axis=1))
    assert (np.abs(coeffs[n_open:] - ref_c) <= 4 * np.sqrt(var) + 1e-6).all()


def test_bake_records_samples_saved_on_open_prims(open_top_baked):
    _, result = open_top_baked
    top, ball = result.decisions["/World/Top"]["samples"], result.decisions["/World/Ball"]["samples"]
    n0 = transfer.first_round_samples(CAP, TOLERANCE)
    assert top["value"] == n0 and top["saved"] == pytest.approx(1 - n0 / CAP, abs=1e-4)
    assert ball["value"] > top["value"]                          # the ball's upper half sees the plane
    assert top["cap"] == ball["cap"] == CAP


# ----------------------------------------------------------------- incremental

def test_rerunning_the_same_adaptive_bake_rebakes_nothing(open_top, tmp_path):
    layer = tmp_path / "baked.usda"
    first = pipeline.bake_stage(str(open_top), str(layer), small())
    assert {d["mode"]["value"] for d in first.decisions.values()} == {"analytic", "texture"}

    def files():
        """Texture files by name: (mtime, bytes) of EXRs (never rewritten), bytes of the rest."""
        return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) if p.suffix == ".exr" else p.read_bytes()
                for p in record.texture_folder(layer).iterdir()}

    before = files()
    layer_bytes = layer.read_bytes()
    again = pipeline.bake_stage(str(open_top), str(layer), small())
    assert again.rebaked == [], again.rebaked
    assert {(k["prim"], k["texture"]) for k in again.kept} >= {("/World/Top", "transfer"),
                                                               ("/World/Ball", "transfer")}, again.kept
    assert again.rays == 0
    assert files() == before                                   # no texture rewritten, the same record
    assert layer.read_bytes() == layer_bytes
    assert records(layer)["/World/Top"].mode == "analytic"
