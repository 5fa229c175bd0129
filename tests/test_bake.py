"""``prtusd bake`` end to end on small generated stages."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from prtusd.bake import pipeline, uvlayer
from prtusd.bake.settings import BakeSettings
from prtusd.shmath import zonal
from prtusd.store import record, textures
from prtusd.usd import schema

SMALL = dict(resolution=48, samples=16, bands=3)


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree_digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): digest(p) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def baked(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=16, rings=8)
    out = tmp_path / "out" / "baked.usda"
    result = pipeline.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL))
    return src, out, result


def test_bake_writes_an_overlay_of_overs_with_textures(baked):
    src, out, result = baked
    layer = Sdf.Layer.FindOrOpen(str(out))
    # The source is sublayered by a path relative to the overlay's folder (out/ → ../stages/...), so
    # the pair moves together; it resolves to the source.
    sublayer = layer.subLayerPaths[0]
    assert not Path(sublayer).is_absolute()
    assert sublayer == Path(os.path.relpath(src, out.parent)).as_posix() == "../stages/sphere_over_plane.usda"
    assert (out.parent / sublayer).resolve() == Path(src).resolve()
    specs = []
    layer.Traverse("/", lambda p: specs.append(layer.GetObjectAtPath(p)))
    prim_specs = [s for s in specs if isinstance(s, Sdf.PrimSpec)]
    assert prim_specs and all(s.specifier == Sdf.SpecifierOver for s in prim_specs)
    stage = Usd.Stage.Open(str(out))
    for path in ("/World/Floor", "/World/Sphere"):
        prim = stage.GetPrimAtPath(path)
        assert prim.HasAPI("PrtTransferAPI")
        rec = schema.read_transfer(prim)
        assert rec.bands == SMALL["bands"] and rec.samples == SMALL["samples"]
        assert Path(rec.file).is_file() and rec.file_asset.startswith("./")
        tex = textures.read_sh_texture(rec.file)
        assert tex.data.shape == (SMALL["resolution"], SMALL["resolution"], SMALL["bands"] ** 2)
        assert np.isfinite(tex.data).all()
        uv = np.asarray(prim.GetAttribute(f"primvars:{rec.uv_primvar}").Get())
        assert uv.shape[0] == len(prim.GetAttribute("faceVertexIndices").Get())
    assert stage.GetMetadata("upAxis") == Usd.Stage.Open(str(src)).GetMetadata("upAxis")
    assert result.texels > 0 and result.rays == result.texels * SMALL["samples"]


def test_floor_under_the_sphere_is_darker_than_its_edge(baked):
    """Band 0 of T is the visible cosine-weighted fraction × √π/2 (c_00 of max(0, cos θ)): the
    floor below the sphere must lose light, an open corner must not."""
    _, out, _ = baked
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    data = textures.read_sh_texture(rec.file).data
    # c_00 of the unshadowed clamped cosine: ∫ max(0, cos θ) Y_00 dω = π / (2√π) = √π/2 (whatever n is).
    full = np.sqrt(np.pi) / 2
    assert zonal.clamped_cosine_zonal(1)[0] == pytest.approx(full, rel=1e-15)
    t00 = data[..., 0]
    covered = t00 != 0
    assert t00[covered].max() <= full * (1 + 2e-3)     # half precision
    assert t00[covered].min() < 0.8 * full              # the shadow is there


def test_source_is_never_written(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    before = tree_digest(src.parent)
    mtime = src.stat().st_mtime_ns
    pipeline.bake_stage(str(src), str(tmp_path / "b" / "out.usda"), BakeSettings.fixed(**SMALL))
    assert tree_digest(src.parent) == before and src.stat().st_mtime_ns == mtime


def test_same_seed_same_bytes_whatever_the_jobs(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    a = tmp_path / "a" / "out.usda"
    b = tmp_path / "b" / "out.usda"
    c = tmp_path / "c" / "out.usda"
    pipeline.bake_stage(str(src), str(a), BakeSettings.fixed(**SMALL, jobs=1))
    pipeline.bake_stage(str(src), str(b), BakeSettings.fixed(**SMALL, jobs=2))
    pipeline.bake_stage(str(src), str(c), BakeSettings.fixed(**SMALL, jobs=2, seed=1))
    da, db, dc = tree_digest(a.parent), tree_digest(b.parent), tree_digest(c.parent)
    assert da == db
    # another seed: other bytes, hence other (content) names, for every texture
    fa, fc = record.texture_files(a), record.texture_files(c)
    assert fa and fa.keys() == fc.keys()
    for key in fa:
        assert fa[key].read_bytes() != fc[key].read_bytes() and fa[key].name != fc[key].name


def test_precision_float_is_32_bit(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    out = tmp_path / "f" / "out.usda"
    pipeline.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL, precision="float"))
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    assert textures.read_sh_texture(rec.file).precision == "float"
    assert rec.precision == "float"


def test_uv_layer_then_bake_reuses_the_uvs(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    uv_out = tmp_path / "uv" / "uv.usda"
    uvlayer.uv_layer(str(src), str(uv_out), resolution=64)
    baked = tmp_path / "uv" / "baked.usda"
    result = pipeline.bake_stage(str(uv_out), str(baked), BakeSettings.fixed(**{**SMALL, "resolution": 64}))
    assert not any(m.uv_generated for m in result.meshes)
    # Asking for fewer texels than the packing had shrinks its padding below
    # what that resolution needs: the bake re-packs.
    result = pipeline.bake_stage(str(uv_out), str(tmp_path / "uv" / "small.usda"),
                             BakeSettings.fixed(**{**SMALL, "resolution": 48}))
    assert all(m.uv_generated for m in result.meshes)


def test_ground_texels_match_the_spherical_cap(sphere_over_plane, tmp_path):
    """The issue's acceptance check on a real stage: a floating sphere (radius 0.5, centre 1 above)
    over a 2-triangle floor; every floor texel within 0.8 of the axis holds, coefficient by
    coefficient, T = c(n) − SH(1_cap·max(0, n·ω)) with the cap the sphere subtends from the texel's
    centre (:func:`prtusd.testing.scenes.cap_transfer`, quadrature exact to float64 rounding: the cap
    lies in the upper hemisphere there, lowest at 28° elevation).

    Tolerance per coefficient i of band l, the sum of
    - ``K = 5`` standard errors of the iid estimator at N = 256 rays, sqrt(Var_i / N), with Var_i
      the per-ray variance of X = π·1_cap·y_i (cap_transfer's second output). Every texel here
      sees at most a quarter of its cosine-weighted hemisphere occluded (sin²30° directly below),
      so the bake estimates the occluded part (its "plain" complement switch, at one half, is 128
      ± 7 rays away) and this is that estimator's variance; the rotated Hammersley set is
      stratified, so its error is below the iid one (measured: RMS of error/σ 0.24, max 1.1 over
      500 texels × 25 coefficients, against 5; at 5σ an iid Gaussian would fail one comparison
      in 10⁵ of these 12,500 in expectation).
    - The polygon's bias: the 48×24 mesh's points lie on the sphere and its faces at least
      r_in ≈ r·cos²(π/48) (0.4 % in) from the centre (measured from the mesh below), so its
      occluded set lies between the caps of r_in and r and a coefficient moves by at most
      max|y_i|·∫_(ring) cos = sqrt(2l+1)·(occ_00(r) − occ_00(r_in)) (max|y_lm| ≤ sqrt((2l+1)/4π),
      y_00 = 1/sqrt(4π)).
    - 1e-5 for float32 arithmetic and storage (values ≤ 1.8; half an ulp is 1.2e-7).
    """
    from prtusd.geometry import gbuffer
    from prtusd.testing.scenes import cap_transfer
    from prtusd.usd import stage as scenemod

    radius, height, bands, samples, k_sigma = 0.5, 1.0, 5, 256, 5.0
    src = sphere_over_plane(radius=radius, height=height, half_size=2.0, segments=48, rings=24)
    out = tmp_path / "cap" / "baked.usda"
    pipeline.bake_stage(str(src), str(out), BakeSettings.fixed(resolution=64, samples=samples, bands=bands,
                                                               precision="float"))
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    data = textures.read_sh_texture(rec.file).data
    scene = scenemod.read_scene(stage)
    floor = next(m for m in scene.meshes if m.path == "/World/Floor")
    ball = next(m for m in scene.meshes if m.path == "/World/Sphere")
    gbuf = gbuffer.rasterize(floor, floor.primvars[rec.uv_primvar], 64)
    center = np.array([0.0, height, 0.0])
    n = np.array([0.0, 1.0, 0.0])
    # The polygon's inner radius: the nearest face plane to the centre.
    tri = ball.points[ball.face_vertex_indices[ball.triangles]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    r_in = np.abs(np.einsum("ij,ij->i", normal, tri[:, 0] - center)).min()
    assert radius * np.cos(np.pi / 48) ** 2 * (1 - 1e-4) < r_in < radius
    assert np.abs(np.linalg.norm(ball.points - center, axis=1) - radius).max() < 1e-6
    c = zonal.rotate_zonal(zonal.clamped_cosine_zonal(bands), n[None])[0]
    band = np.repeat(np.arange(bands), 2 * np.arange(bands) + 1)
    rows, cols = np.nonzero(gbuf.mask)
    near = np.linalg.norm(gbuf.position[rows, cols][:, [0, 2]], axis=1) < 0.8
    assert near.sum() > 400          # π·0.8² / (4/64)² ≈ 515 texel centres
    worst = 0.0
    for r, col in zip(rows[near], cols[near]):
        p = gbuf.position[r, col]
        occ, var = cap_transfer(p, n, center, radius, bands)
        occ_in, _ = cap_transfer(p, n, center, r_in, bands)
        expected = c - occ
        bias = np.sqrt(2 * band + 1) * (occ[0] - occ_in[0])
        tol = k_sigma * np.sqrt(var / samples) + bias + 1e-5
        got = data[r, col].astype(np.float64)
        assert np.all(np.abs(got - expected) <= tol), (p, got - expected, tol)
        worst = max(worst, float(np.max(np.abs(got - expected) / tol)))
        # The shadow is there: band 0 is below the unshadowed c_00 by the cap's share.
        assert expected[0] < c[0] - 0.05
    assert worst > 0.0      # the comparison saw the noise (measured: 0.21 of the tolerance at worst)
