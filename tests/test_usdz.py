"""Assets through USD's resolver: ``.usdz`` inputs, ``prtusd package``, ``.usdc`` outputs.

The round trip: a small stage and its dome and albedo textures packed into a
``.usdz`` (the loose files then removed, so only the package can be read),
baked with one bounce, the bake packaged; the package checks clean with
USD's usdz validators, inspects fresh with the loose sizes, renders the very
frame of the loose bake, and an edit over it is still detected as stale.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from click.testing import CliRunner
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdUtils

from prtusd.bake.pipeline import bake_stage
from prtusd.bake.settings import BakeSettings
from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.store import provenance
from prtusd.store.images import write_image
from prtusd.store.textures import read_sh_texture, read_texture_header, write_sh_texture
from prtusd.testing import meshes
from prtusd.testing.stages import StageBuilder
from prtusd.tools import check
from prtusd.tools.inspection import inspect_stage
from prtusd.tools.package import package_stage
from prtusd.usd import assets
from prtusd.usd.stage import open_stage, read_scene

SETTINGS = dict(resolution=32, samples=16, bands=3, bounces=1, analytic=False, jobs=1)


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _loose_stage(folder: Path) -> Path:
    """Sphere over a textured floor under a latlong sky; textures beside the layer."""
    sky = meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(8, 16))
    tile = np.ones((4, 4, 4), np.float32)
    tile[:2, :2, :3] = (0.9, 0.2, 0.1)
    tile[2:, 2:, :3] = (0.1, 0.3, 0.8)
    albedo = write_image(folder / "albedo.png", tile)
    b = StageBuilder(folder / "scene.usda")
    floor = b.material("Floor", diffuse_texture=albedo, roughness=0.4)
    ball = b.material("Ball", diffuse_color=(0.7, 0.7, 0.6), roughness=0.3)
    b.mesh("Floor", meshes.plane(1.5), material=floor)
    b.mesh("Sphere", meshes.uv_sphere(0.4, segments=12, rings=6), material=ball, translate=[0.0, 0.6, 0.0])
    b.dome(texture=sky)
    b.camera(eye=[0.0, 2.0, 3.0], target=[0.0, 0.3, 0.0])
    # Sdr wants UsdPrimvarReader's varname a string (the builder authors a token): a clean check needs it
    reader = b.stage.GetPrimAtPath(f"{floor}/StReader")
    reader.RemoveProperty("inputs:varname")
    UsdShade.Shader(reader).CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    return b.save()


def _frame(stage, gl, method="tp", bounces=1) -> np.ndarray:
    with Renderer(str(stage), RenderSettings(width=48, height=27, method=method, bounces=bounces, msaa=1),
                  gl=gl) as r:
        return np.asarray(r.render().color)


REAL_CACHE_FOLDER = assets.cache_folder


@pytest.fixture(autouse=True)
def asset_cache(tmp_path, monkeypatch) -> Path:
    """The asset reader's cache copies go under the test's folder, not the user's temporary folder."""
    folder = tmp_path / "asset-cache"
    folder.mkdir()
    monkeypatch.setattr(assets, "cache_folder", lambda: folder)
    return folder


@pytest.fixture
def packed_input(tmp_path) -> tuple[Path, object]:
    """``in/scene.usdz`` (loose sources removed) and the scene read from the loose files first."""
    src = tmp_path / "src"
    src.mkdir()
    loose = _loose_stage(src)
    scene = read_scene(loose)
    (tmp_path / "in").mkdir()
    usdz = tmp_path / "in" / "scene.usdz"
    assert UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(loose)), str(usdz))
    shutil.rmtree(src)
    return usdz, scene


def test_usdz_round_trip(tmp_path, packed_input, gl):
    usdz, loose_scene = packed_input
    before = _sha(usdz)

    # the input's dome and albedo texture are read from inside the package
    scene = read_scene(usdz)
    assert scene.dome.texture_file == f"{usdz}[sky.exr]"
    np.testing.assert_array_equal(scene.dome.image, loose_scene.dome.image)
    floor_tex = next(m.diffuse_texture for m in scene.materials if m.diffuse_texture is not None)
    assert floor_tex.file == f"{usdz}[albedo.png]"

    out = tmp_path / "out" / "bake.usda"
    result = bake_stage(str(usdz), str(out), BakeSettings(**SETTINGS))
    assert {(r["prim"], r["texture"]) for r in result.rebaked} == {
        (p, k) for p in ("/World/Floor", "/World/Sphere") for k in ("transfer", "interreflection")}
    assert _sha(usdz) == before                       # the input is never written
    baked = Sdf.Layer.FindOrOpen(str(out))
    assert list(baked.subLayerPaths) == ["../in/scene.usdz"]

    pkg = tmp_path / "pkg" / "bake.usdz"
    packed = package_stage(out, pkg)
    names = [n for n, _ in packed.files]
    assert names[0] == "bake.usda" and packed.baked_prims == 2
    exrs = [n for n in names if n.endswith(".exr")]
    assert len(exrs) == 4                             # T0 and T1 of both prims, via the prt: asset attributes
    with zipfile.ZipFile(pkg) as z:                   # usdz: stored, 64-byte aligned
        for info in z.infolist():
            assert info.compress_type == zipfile.ZIP_STORED
            offset = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
            assert offset % 64 == 0, info.filename

    # check: clean, with USD's usdz validators among those that ran
    checked = check.check_stage(pkg)
    assert checked.ok, checked.lines()
    assert set(check.USDZ_VALIDATORS) <= set(checked.validators)

    # inspect: every texture fresh, read from inside the package at the loose file's size
    loose_doc, doc = inspect_stage(out), inspect_stage(pkg)
    assert doc["counts"]["fresh"] == 2 and doc["interreflectionCounts"]["fresh"] == 2
    for m, lm in zip(doc["meshes"], loose_doc["meshes"]):
        for key in ("transfer", "interreflection"):
            tex, ltex = m["prt"][key], lm["prt"][key]
            assert tex["file"].startswith(f"{pkg}[") and tex["exists"]
            assert tex["fileBytes"] == ltex["fileBytes"] == Path(ltex["file"]).stat().st_size
            # one digest of the bytes, inside the package or outside
            assert provenance.file_digest(tex["file"]) == provenance.file_digest(ltex["file"])

    # render: the package gives the loose bake's frame, bit for bit
    loose_frame, packed_frame = _frame(out, gl), _frame(pkg, gl)
    assert np.isfinite(loose_frame).all() and loose_frame[..., :3].max() > 0
    np.testing.assert_array_equal(packed_frame, loose_frame)

    # a stale edit is still detected: move the sphere in a layer over the package
    edit = tmp_path / "edit.usda"
    layer = Sdf.Layer.CreateNew(str(edit))
    layer.subLayerPaths.append("./pkg/bake.usdz")
    layer.Save()
    stage = Usd.Stage.Open(str(edit))
    UsdGeom.XformCommonAPI(stage.GetPrimAtPath("/World/Sphere")).SetTranslate(Gf.Vec3d(0.3, 0.6, 0.0))
    stage.GetRootLayer().Save()
    del stage
    stale = check.check_stage(edit)
    assert not stale.ok
    assert any("/World/Sphere" in f.path and "stale" in f.message.lower() for f in stale.errors), stale.lines()
    assert inspect_stage(edit)["counts"]["stale"] == 2   # the sphere moved; the floor's occluder moved


def test_assets_read_inside_a_package(tmp_path, asset_cache):
    data = np.linspace(-1.0, 1.0, 4 * 6 * 9, dtype=np.float32).reshape(4, 6, 9)
    loose = write_sh_texture(tmp_path / "tex.exr", data, bands=3, kind="transfer", precision="float")
    root = tmp_path / "root.usda"
    Sdf.Layer.CreateAnonymous(".usda").Export(str(root))
    pkg = tmp_path / "pkg.usdz"
    writer = Sdf.ZipFileWriter.CreateNew(str(pkg))
    writer.AddFile(str(root), "root.usda")
    writer.AddFile(str(loose), "sub/tex.exr")
    writer.Save()

    inner = f"{pkg}[sub/tex.exr]"
    assert assets.resolve(inner) == inner and assets.is_package_path(inner)
    # a relative asset path anchored to the package's root layer, as a layer or as its resolved path
    assert assets.resolve("./sub/tex.exr", Sdf.Layer.FindOrOpen(str(pkg))) == inner
    assert assets.resolve(Sdf.AssetPath("sub/tex.exr"), f"{pkg}[root.usda]") == inner
    assert assets.exists(inner) and assets.size(inner) == loose.stat().st_size
    assert assets.read_bytes(inner) == loose.read_bytes()
    assert assets.outer_file(inner) == str(pkg)

    local = Path(assets.local_file(inner))                    # the cache copy, named by content
    assert local.parent == asset_cache and local.name == f"{_sha(loose)}.exr"
    real = REAL_CACHE_FOLDER()                                 # the process's own, private folder
    assert real.is_dir() and real.stat().st_mode & 0o777 == 0o700 and real == REAL_CACHE_FOLDER()
    assert local.read_bytes() == loose.read_bytes()
    mtime = local.stat().st_mtime_ns
    assert assets.local_file(inner) == str(local) and local.stat().st_mtime_ns == mtime   # written once
    assert assets.local_file(str(loose)) == str(loose)       # a plain file is read in place

    header = read_texture_header(inner)
    assert (header.width, header.height, header.bands, header.file_bytes) == (6, 4, 3, loose.stat().st_size)
    np.testing.assert_array_equal(read_sh_texture(inner).data, read_sh_texture(loose).data)
    assert provenance.file_digest(inner) == provenance.file_digest(loose) == _sha(loose)

    missing = f"{pkg}[sub/nope.exr]"
    assert assets.resolve(missing) == "" and not assets.exists(missing) and assets.size(missing) is None
    assert provenance.file_digest(missing) == "missing"
    assert provenance.texture_problem(missing, "./sub/nope.exr")[0] == "missing"


def test_check_runs_usdz_validators_on_a_bad_package(tmp_path, stage_builder):
    b = stage_builder("s.usda")
    b.mesh("Floor", meshes.plane(1.0))
    layer = b.save()
    bad = tmp_path / "bad.usdz"                       # unaligned, a deflated .txt: not a valid usdz
    with zipfile.ZipFile(bad, "w") as z:
        z.write(layer, "s.usda", compress_type=zipfile.ZIP_STORED)
        z.writestr("notes.txt", "x" * 200, compress_type=zipfile.ZIP_DEFLATED)
    result = check.check_stage(bad)
    flagged = {f.validator for f in result.errors}
    assert "usdUtilsValidators:FileExtensionValidator" in flagged   # .txt is no usdz file type
    assert flagged & {"usdUtilsValidators:RootPackageValidator", "usdUtilsValidators:UsdzPackageValidator"}
    unreadable = tmp_path / "deflated.usdz"           # a compressed root layer cannot even be opened
    with zipfile.ZipFile(unreadable, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.write(layer, "s.usda")
    with pytest.raises(PrtError, match="compressed files are not supported"):
        check.check_stage(unreadable)
    assert not check.uses_package(open_stage(layer))          # loose stages: not run
    assert not set(check.USDZ_VALIDATORS) & set(check.check_stage(layer).validators)


def test_cli_usdz_in_usdc_out_and_package(tmp_path, packed_input):
    usdz, _ = packed_input
    runner = CliRunner()
    args = ["--resolution", "32", "--samples", "8", "--bands", "2", "--quiet"]
    out = tmp_path / "b.usdc"
    ok = runner.invoke(main, ["bake", str(usdz), "-o", str(out), *args])
    assert ok.exit_code == 0, ok.output
    assert out.read_bytes()[:8] == b"PXR-USDC"        # crate, picked from the extension
    assert runner.invoke(main, ["check", str(out)]).exit_code == 0
    for bad, message in (("x.usdz", "prtusd package"), ("x.obj", "must be a .usda, .usdc or .usd")):
        res = runner.invoke(main, ["bake", str(usdz), "-o", str(tmp_path / bad), *args])
        assert res.exit_code == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1

    pkg = tmp_path / "b.usdz"
    res = runner.invoke(main, ["package", str(out), "-o", str(pkg), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["files"][0]["name"] == "b.usdc" and summary["bakedPrims"] == 2
    assert any(f["name"].endswith("scene.usdz") for f in summary["files"])   # the usdz input, nested
    assert runner.invoke(main, ["check", str(pkg)]).exit_code == 0
    assert runner.invoke(main, ["inspect", str(pkg), "--json"]).exit_code == 0

    for bad_args, message in ((["-o", str(tmp_path / "p.zip")], "must be a .usdz"),
                              (["-o", str(usdz)], "one of the files"),
                              ):
        res = runner.invoke(main, ["package", str(out), *bad_args])
        assert res.exit_code == 2 and message in res.stderr, res.output
    again = runner.invoke(main, ["package", str(pkg), "-o", str(tmp_path / "c.usdz")])
    assert again.exit_code == 2 and "already a package" in again.stderr


def test_package_refuses_a_hdr_dome(tmp_path, stage_builder):
    hdr = tmp_path / "sky.hdr"
    out = oiio.ImageOutput.create(str(hdr))
    out.open(str(hdr), oiio.ImageSpec(8, 4, 3, "float"))
    out.write_image(np.ones((4, 8, 3), np.float32))
    out.close()
    b = stage_builder("s.usda")
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(texture=hdr)
    layer = b.save()
    target = tmp_path / "s.usdz"
    res = CliRunner().invoke(main, ["package", str(layer), "-o", str(target), "--quiet"])
    assert res.exit_code == 2 and "does not allow .hdr" in res.stderr, res.output
    assert not target.exists() and not list(tmp_path.glob(".s.tmp*"))
