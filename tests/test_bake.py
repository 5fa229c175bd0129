"""``prtusd bake`` end to end on small generated stages."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from prtusd import bake, schema, sh, textures
from prtusd.bake import BakeSettings

SMALL = dict(resolution=48, samples=16, bands=3)


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree_digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): digest(p) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def baked(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=16, rings=8)
    out = tmp_path / "out" / "baked.usda"
    result = bake.bake_stage(str(src), str(out), BakeSettings(**SMALL))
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
    full = sh.clamped_cosine_zonal(1)[0] * np.sqrt(4 * np.pi) / np.sqrt(4 * np.pi)  # c_00 for n=+Y
    t00 = data[..., 0]
    covered = t00 != 0
    assert t00[covered].max() <= full * (1 + 2e-3)     # half precision
    assert t00[covered].min() < 0.8 * full              # the shadow is there


def test_source_is_never_written(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    before = tree_digest(src.parent)
    mtime = src.stat().st_mtime_ns
    bake.bake_stage(str(src), str(tmp_path / "b" / "out.usda"), BakeSettings(**SMALL))
    assert tree_digest(src.parent) == before and src.stat().st_mtime_ns == mtime


def test_same_seed_same_bytes_whatever_the_jobs(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    a = tmp_path / "a" / "out.usda"
    b = tmp_path / "b" / "out.usda"
    c = tmp_path / "c" / "out.usda"
    bake.bake_stage(str(src), str(a), BakeSettings(**SMALL, jobs=1))
    bake.bake_stage(str(src), str(b), BakeSettings(**SMALL, jobs=2))
    bake.bake_stage(str(src), str(c), BakeSettings(**SMALL, jobs=2, seed=1))
    da, db, dc = tree_digest(a.parent), tree_digest(b.parent), tree_digest(c.parent)
    assert da == db
    exrs = [k for k in da if k.endswith(".exr")]
    assert exrs and all(da[k] != dc[k] for k in exrs)


def test_precision_float_is_32_bit(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    out = tmp_path / "f" / "out.usda"
    bake.bake_stage(str(src), str(out), BakeSettings(**SMALL, precision="float"))
    stage = Usd.Stage.Open(str(out))
    rec = schema.read_transfer(stage.GetPrimAtPath("/World/Floor"))
    assert textures.read_sh_texture(rec.file).precision == "float"
    assert rec.precision == "float"


def test_uv_layer_then_bake_reuses_the_uvs(sphere_over_plane, tmp_path):
    src = sphere_over_plane(segments=12, rings=6)
    uv_out = tmp_path / "uv" / "uv.usda"
    bake.generate_uv_layer(str(src), str(uv_out), resolution=64)
    baked = tmp_path / "uv" / "baked.usda"
    result = bake.bake_stage(str(uv_out), str(baked), BakeSettings(**{**SMALL, "resolution": 64}))
    assert not any(m.uv_generated for m in result.meshes)
    # Asking for fewer texels than the packing had shrinks its padding below
    # what that resolution needs: the bake re-packs.
    result = bake.bake_stage(str(uv_out), str(tmp_path / "uv" / "small.usda"),
                             BakeSettings(**{**SMALL, "resolution": 48}))
    assert all(m.uv_generated for m in result.meshes)
