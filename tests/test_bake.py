"""``prtusd bake`` end to end on small generated stages."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from prtusd.bake import pipeline, uvs
from prtusd.bake.settings import BakeSettings
from prtusd.shmath import zonal
from prtusd.store import textures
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
    assert layer.subLayerPaths[0].startswith("../") or not Path(layer.subLayerPaths[0]).is_absolute()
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
    """Band 0 of T is the visible cosine-weighted fraction × sqrt(pi): the
    floor below the sphere must lose light, an open corner must not."""
    _, out, _ = baked
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    data = textures.read_sh_texture(rec.file).data
    full = zonal.clamped_cosine_zonal(1)[0] * np.sqrt(4 * np.pi) / np.sqrt(4 * np.pi)  # c_00 for n=+Y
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
    exrs = [k for k in da if k.endswith(".exr")]
    assert exrs and all(da[k] != dc[k] for k in exrs)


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
    uvs.generate_uv_layer(str(src), str(uv_out), resolution=64)
    baked = tmp_path / "uv" / "baked.usda"
    result = pipeline.bake_stage(str(uv_out), str(baked), BakeSettings.fixed(**{**SMALL, "resolution": 64}))
    assert not any(m.uv_generated for m in result.meshes)
    # Asking for fewer texels than the packing had shrinks its padding below
    # what that resolution needs: the bake re-packs.
    result = pipeline.bake_stage(str(uv_out), str(tmp_path / "uv" / "small.usda"),
                             BakeSettings.fixed(**{**SMALL, "resolution": 48}))
    assert all(m.uv_generated for m in result.meshes)


def test_ground_texels_match_the_spherical_cap(sphere_over_plane, tmp_path):
    """The issue's acceptance check on a real stage: a floating sphere over a
    2-triangle floor; floor texels' SH band norms against quadrature of the
    spherical cap the sphere subtends, within a few percent at 256 samples.

    The sphere is a 48×24 polygon: its silhouette is within 1 − cos(π/48) ≈
    0.2 % of the radius, so the cap of the exact sphere stays the reference.
    """
    from test_transfer import cap_transfer

    from prtusd.geometry import gbuffer
    from prtusd.usd import stage as scenemod

    radius, height = 0.5, 1.0
    src = sphere_over_plane(radius=radius, height=height, half_size=2.0, segments=48, rings=24)
    out = tmp_path / "cap" / "baked.usda"
    pipeline.bake_stage(str(src), str(out), BakeSettings.fixed(resolution=64, samples=256, bands=5, precision="float"))
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    data = textures.read_sh_texture(rec.file).data
    floor = next(m for m in scenemod.read_scene(stage).meshes if m.path == "/World/Floor")
    gbuf = gbuffer.rasterize(floor, floor.primvars[rec.uv_primvar], 64)
    center = np.array([0.0, height, 0.0])
    n = np.array([0.0, 1.0, 0.0])
    c = zonal.rotate_zonal(zonal.clamped_cosine_zonal(5), n[None])[0]
    rows, cols = np.nonzero(gbuf.mask)
    dist = np.linalg.norm(gbuf.position[rows, cols][:, [0, 2]], axis=1)
    checked = 0
    for r, col in zip(rows[dist < 0.8], cols[dist < 0.8]):
        p = gbuf.position[r, col]
        occ, var = cap_transfer(p, n, center, radius, 5)
        expected = c - occ
        got = data[r, col].astype(np.float64)
        for l in range(5):
            sl = slice(l * l, (l + 1) ** 2)
            ref = np.linalg.norm(expected[sl])
            if ref > 0.05:
                # "A few percent", plus 4 standard errors of the band's estimate.
                tol = 0.03 * ref + 4 * np.sqrt(var[sl].sum() / 256)
                assert abs(np.linalg.norm(got[sl]) - ref) <= tol, (p, l)
                checked += 1
    assert checked > 20
