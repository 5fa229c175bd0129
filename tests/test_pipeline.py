"""Baking in build pipelines: incremental re-bakes, the reach rule, shards + merge, Dask, ``--json``.

The scene is :mod:`prtusd.testing.reachscene`'s: a floor, a sphere above it, a
basement box below it and a wall, so that the reach rule has something to
decide. Every bake is tiny (32², 8 samples, 2 bands) so the file runs in well
under a minute on two cores.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from prtusd.bake import pipeline as pipeline_m
from prtusd.bake import plan as planmod
from prtusd.bake import settings as bake
from prtusd.bake import shard
from prtusd.bake.settings import BakeSettings
from prtusd.core.errors import PrtError
from prtusd.geometry import reach
from prtusd.store import provenance
from prtusd.store import record as record_m
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.testing.reachscene import PRIMS, REACH, grid_uvs, write_reach_scene
from prtusd.tools import inspection
from prtusd.usd.stage import read_scene

SMALL = dict(resolution=32, samples=8, bands=2)


@pytest.fixture(scope="session")
def packed_uvs(tmp_path_factory) -> dict:
    """Lightmap UVs of the scene's meshes (:func:`grid_uvs`), authored on most test stages."""
    from prtusd.geometry import uv_atlas as uvmod

    scene = read_scene(write_reach_scene(tmp_path_factory.mktemp("uvs") / "scene.usda"))
    res = SMALL["resolution"]
    return {m.path: (grid_uvs(m, res), res, uvmod.default_padding(res)) for m in scene.meshes}


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree(folder: Path) -> dict[str, str]:
    """Relative path → SHA-256 of every output file (shard parts excluded)."""
    return {p.relative_to(folder).as_posix(): digest(p) for p in sorted(folder.rglob("*"))
            if p.is_file() and ".shard-" not in p.as_posix()}


def texture_key(out: Path, prim: str, kind: str = "transfer") -> str:
    """The texture OUT's record names for ``prim``, relative to OUT's folder (as :func:`tree` keys it)."""
    return record_m.texture_files(out)[(prim, kind)].relative_to(out.parent).as_posix()


def mtimes(folder: Path) -> dict[str, int]:
    return {p.relative_to(folder).as_posix(): p.stat().st_mtime_ns for p in sorted(folder.rglob("*")) if p.is_file()}


def rebaked(result) -> set[tuple[str, str]]:
    return {(r["prim"], r["texture"]) for r in result.rebaked}


@pytest.fixture
def edit_scene(stage_dir, packed_uvs):
    """``edit_scene(**changes)`` (re)writes ``stage_dir/scene.usda`` with its packed UVs."""
    def write(**changes) -> Path:
        return write_reach_scene(stage_dir / "scene.usda", uvs=packed_uvs, **changes)
    return write


@pytest.fixture
def scene_path(edit_scene) -> Path:
    return edit_scene()


@pytest.fixture
def baked(scene_path, tmp_path):
    out = tmp_path / "out" / "baked.usda"
    result = pipeline_m.bake_stage(str(scene_path), str(out), BakeSettings.fixed(**SMALL))
    assert rebaked(result) == {(p, "transfer") for p in PRIMS}
    return scene_path, out


# --------------------------------------------------------------------------
# the reach rule


def test_half_space_rule_on_boxes(stage_dir):
    """A floor at y = 0 (normal +y) reaches a box iff the box rises above y = −margin."""
    b = stagegen.StageBuilder(stage_dir / "floor.usda")
    b.mesh("Floor", meshes.plane(1.0))
    floor = read_scene(b.save()).meshes[0]
    boxes = np.array([
        [[-1, -2.0, -1], [1, -0.5, 1]],     # entirely below: unreachable
        [[-1, -2.0, -1], [1, 0.0, 1]],      # touches the plane: reachable (within the margin)
        [[-1, -2.0, -1], [1, -1e-3, 1]],    # just below, closer than the margin
        [[5, 3.0, 5], [6, 4.0, 6]],         # above, far off to the side: rays are unbounded
    ], float)
    assert reach.reach_mask(floor, boxes, margin=1e-2).tolist() == [False, True, True, True]
    assert reach.reach_mask(floor, boxes, margin=1e-4).tolist() == [False, True, False, True]
    # support function of a box: max over its corners of x·d
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-2, -0.5) for z in (-1, 1)], float)
    d = np.array([[0.3, -0.8, 0.52]])
    assert reach.support(boxes[:1], d)[0, 0] == pytest.approx((corners @ d[0]).max())


def test_occlusion_index_reach_of_the_scene(scene_path):
    scene = read_scene(scene_path)
    index = provenance.OcclusionIndex(scene)
    got = {m.path: set(index.reach(m)) for m in scene.meshes}
    assert got == REACH


def test_hash_follows_the_rule(scene_path, stage_dir):
    """The T0 hash of a mesh changes with a mesh it reaches, not with one it cannot reach."""
    hashed = BakeSettings.fixed(**SMALL).hashed()

    def hashes(path):
        scene = read_scene(path)
        index = provenance.OcclusionIndex(scene)
        return {m.path: provenance.transfer_input_hash(index, m, np.zeros((len(m.face_vertex_indices), 2)), hashed)
                for m in scene.meshes}

    before = hashes(scene_path)
    after = hashes(write_reach_scene(stage_dir / "moved.usda", basement_x=0.5))
    changed = {p for p in before if before[p] != after[p]}
    assert changed == {"/World/Basement", "/World/Sphere"}


# --------------------------------------------------------------------------
# incremental bakes


def test_unchanged_rebake_rewrites_nothing_and_reuses_generated_uvs(stage_dir, packed_uvs, tmp_path, monkeypatch):
    """The floor has no UVs: the first bake runs xatlas on it, the second reuses them and writes nothing."""
    from prtusd.geometry import uv_atlas as uvmod

    src = write_reach_scene(stage_dir / "bare.usda", uvs={p: v for p, v in packed_uvs.items() if p != "/World/Floor"})
    out = tmp_path / "out" / "baked.usda"
    first = pipeline_m.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL))
    assert [m.path for m in first.meshes if m.uv_generated] == ["/World/Floor"]
    assert len(first.rebaked) == len(PRIMS)
    before_bytes, before_times = tree(out.parent), mtimes(out.parent)

    def no_xatlas(*args, **kw):
        raise AssertionError("xatlas ran although its inputs did not change")
    monkeypatch.setattr(uvmod, "generate_uvs", no_xatlas)
    result = pipeline_m.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL))
    assert result.rebaked == [] and result.rays == 0
    assert {k["prim"] for k in result.kept} == set(PRIMS)
    assert tree(out.parent) == before_bytes
    assert mtimes(out.parent) == before_times          # not even the layer or the record


@pytest.mark.parametrize("edit, expected", [
    (dict(basement_x=0.5), {"/World/Basement", "/World/Sphere"}),
    (dict(sphere_y=1.3), {"/World/Sphere", "/World/Floor", "/World/Basement"}),
])
def test_moving_a_prim_rebakes_what_it_can_reach(baked, edit_scene, tmp_path, edit, expected):
    src, out = baked
    times = mtimes(out.parent)
    edit_scene(**edit)
    result = pipeline_m.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL))
    assert rebaked(result) == {(p, "transfer") for p in expected}
    moved = "/World/Basement" if "basement_x" in edit else "/World/Sphere"
    reasons = {r["prim"]: r["reasons"] for r in result.rebaked}
    assert reasons[moved] == [provenance.MOVED]          # its own-frame geometry is the same: it moved
    for prim in expected - {moved}:
        assert reasons[prim] == [f"occluder {moved} moved"]
    for prim in set(PRIMS) - expected:               # untouched: same file, same mtime
        name = texture_key(out, prim)
        assert mtimes(out.parent)[name] == times[name]
    # The incremental result is exactly a fresh bake of the edited stage.
    fresh = tmp_path / "fresh" / "baked.usda"
    pipeline_m.bake_stage(str(src), str(fresh), BakeSettings.fixed(**SMALL))
    assert tree(out.parent) == tree(fresh.parent)
    # ... and inspect agrees that everything is fresh.
    assert inspection.inspect_stage(out)["counts"]["fresh"] == len(PRIMS)


def test_material_edit_rebakes_t1_only_and_intensity_nothing(scene_path, edit_scene, tmp_path):
    out = tmp_path / "t1" / "baked.usda"
    settings = BakeSettings.fixed(**SMALL, bounces=1)
    first = pipeline_m.bake_stage(str(scene_path), str(out), settings)
    assert rebaked(first) == {(p, k) for p in PRIMS for k in ("transfer", "interreflection")}
    times = mtimes(out.parent)
    edit_scene(sphere_color=(0.2, 0.5, 0.9))
    result = pipeline_m.bake_stage(str(scene_path), str(out), settings)
    # a T1 hashes the materials of its prim and of what its rays reach: the wall reaches nothing
    assert rebaked(result) == {(p, "interreflection") for p in PRIMS if p == "/World/Sphere"
                               or "/World/Sphere" in REACH[p]}
    assert all("a material or material binding changed" in r["reasons"] for r in result.rebaked)
    for prim in PRIMS:
        name = texture_key(out, prim)
        assert mtimes(out.parent)[name] == times[name]
    fresh = tmp_path / "fresh" / "baked.usda"      # T1 read the kept T0 files: as a fresh bake does
    pipeline_m.bake_stage(str(scene_path), str(fresh), settings)
    assert tree(out.parent) == tree(fresh.parent)
    # T1 is stored per unit light scale: an intensity edit leaves everything fresh.
    edit_scene(sphere_color=(0.2, 0.5, 0.9), intensity=3.0)
    assert pipeline_m.bake_stage(str(scene_path), str(out), settings).rebaked == []
    # Back to bounces 0: no T0 re-bakes, the T1 files and their attributes go.
    result = pipeline_m.bake_stage(str(scene_path), str(out), BakeSettings.fixed(**SMALL))
    assert result.rebaked == [] and len(result.removed) == len(PRIMS)
    assert not list(record_m.texture_folder(out).glob("*.interreflection.*"))
    assert ".interreflection." not in out.read_text()


def test_moving_a_prim_with_bounces_rebakes_t1_of_what_reads_it(baked, edit_scene, tmp_path):
    """T1 of B reads the T0 of B and of what B reaches: the wall reaches nothing and keeps its T1."""
    src, _ = baked
    out = tmp_path / "t1" / "baked.usda"
    settings = BakeSettings.fixed(**SMALL, bounces=1)
    pipeline_m.bake_stage(str(src), str(out), settings)
    edit_scene(basement_x=0.5)
    result = pipeline_m.bake_stage(str(src), str(out), settings)
    assert rebaked(result) == ({(p, "transfer") for p in ("/World/Basement", "/World/Sphere")}
                               | {(p, "interreflection") for p in ("/World/Basement", "/World/Sphere", "/World/Floor")})
    reasons = {(r["prim"], r["texture"]): r["reasons"] for r in result.rebaked}
    assert reasons[("/World/Floor", "interreflection")] == ["the transfer texture of /World/Sphere, which it sees, changed"]
    fresh = tmp_path / "fresh" / "baked.usda"
    pipeline_m.bake_stage(str(src), str(fresh), settings)
    assert tree(out.parent) == tree(fresh.parent)
    doc = inspection.inspect_stage(out)
    assert doc["counts"]["fresh"] == doc["interreflectionCounts"]["fresh"] == len(PRIMS)


def test_force_and_prim_selection(baked, edit_scene, tmp_path):
    src, out = baked
    forced = pipeline_m.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL), force=True)
    assert rebaked(forced) == {(p, "transfer") for p in PRIMS}
    assert all(r["reasons"] == ["forced (--force)"] for r in forced.rebaked)
    # --prim limits the bake: a stale neighbour is kept as it is (and reported so).
    edit_scene(basement_x=0.5)
    times = mtimes(out.parent)
    only = pipeline_m.bake_stage(str(src), str(out), BakeSettings.fixed(**SMALL), prims=["/World/Basement"])
    assert rebaked(only) == {("/World/Basement", "transfer")}
    assert {"prim": "/World/Sphere", "texture": "transfer", "state": "not selected"} in only.kept
    sphere = texture_key(out, "/World/Sphere")
    assert mtimes(out.parent)[sphere] == times[sphere]
    states = {m["path"]: m["state"] for m in inspection.inspect_stage(out)["meshes"]}
    assert states["/World/Sphere"] == "stale" and states["/World/Basement"] == "fresh"
    # A fresh OUT with --prim holds that prim only.
    alone = tmp_path / "alone" / "baked.usda"
    pipeline_m.bake_stage(str(src), str(alone), BakeSettings.fixed(**SMALL), prims=["/World/Wall"])
    record = json.loads(record_m.record_path(alone).read_text())
    assert list(record["prims"]) == ["/World/Wall"]
    with pytest.raises(PrtError, match="names no renderable mesh"):
        pipeline_m.bake_stage(str(src), str(alone), BakeSettings.fixed(**SMALL), prims=["/World/Nope"])


# --------------------------------------------------------------------------
# shards


def run_shards(src: Path, out: Path, settings: BakeSettings, count: int) -> list:
    results = [shard.bake_shard(str(src), str(out), settings, i, count) for i in range(1, count + 1)]
    return results


def test_three_shards_merged_equal_the_single_bake(scene_path, tmp_path):
    settings = BakeSettings.fixed(**SMALL, bounces=1)
    single = tmp_path / "single" / "baked.usda"
    pipeline_m.bake_stage(str(scene_path), str(single), settings)
    out = tmp_path / "farm" / "baked.usda"
    # Round 1: T0.
    parts = run_shards(scene_path, out, settings, 3)
    assert {r.shard["phase"] for r in parts} == {"transfer"}
    costs = [r.shard["tiles"] for r in parts]
    tiles = planmod.build_plan(str(scene_path), out, settings).tiles("transfer")
    share = sum(t.cost for t in tiles) / 3
    for r in parts:           # balanced by cost: each part within one tile of its share
        got = sum(m.texels for m in r.meshes) * settings.samples
        assert abs(got - share) <= bake.TILE_TEXELS * settings.samples
    assert sum(costs) == len(tiles)
    merged = shard.merge_shards(str(out), [r.shard["folder"] for r in parts])
    assert merged.shard["pending"] == "interreflection"
    # Round 2: T1, reading the merged T0.
    parts = run_shards(scene_path, out, settings, 3)
    assert {r.shard["phase"] for r in parts} == {"interreflection"}
    merged = shard.merge_shards(str(out), [r.shard["folder"] for r in parts])
    assert merged.shard["pending"] is None
    assert tree(out.parent) == tree(single.parent)      # layer, record and every EXR, byte for byte
    assert any(".interreflection." in k for k in tree(out.parent))


def test_merge_refuses_incomplete_damaged_missing_and_outdated_parts(baked, edit_scene, tmp_path, monkeypatch):
    src, out0 = baked
    out = tmp_path / "farm" / "baked.usda"
    settings = BakeSettings.fixed(**SMALL)
    parts = [r.shard["folder"] for r in run_shards(src, out, settings, 2)]
    # A shard killed while writing: its old COMPLETE marker goes first, the new one never comes.
    def killed(self, folder):
        np.save(Path(folder) / "partial.npy", np.zeros(3))
        raise KeyboardInterrupt
    monkeypatch.setattr(shard._PieceWriter, "write", killed)
    with pytest.raises(KeyboardInterrupt):
        shard.bake_shard(str(src), str(out), settings, 2, 2)
    monkeypatch.undo()
    assert not (Path(parts[1]) / shard.MARKER).exists()
    with pytest.raises(PrtError, match="incomplete"):
        shard.merge_shards(str(out), parts)
    assert not out.exists() and not record_m.texture_folder(out).exists()
    parts[1] = run_shards(src, out, settings, 2)[1].shard["folder"]
    # Damaged data, a missing shard, a stage edited after the shards ran.
    npy = sorted(Path(parts[0]).glob("*.npy"))[0]
    good = npy.read_bytes()
    npy.write_bytes(good[:-4] + b"\0\0\0\1")
    with pytest.raises(PrtError, match="damaged"):
        shard.merge_shards(str(out), parts)
    npy.write_bytes(good)
    with pytest.raises(PrtError, match="missing shard 2"):
        shard.merge_shards(str(out), parts[:1])
    edit_scene(basement_x=0.5)
    with pytest.raises(PrtError, match="plan no longer matches"):
        shard.merge_shards(str(out), parts)
    assert not out.exists()


# --------------------------------------------------------------------------
# Dask


needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                reason="the optional extra prtusd[distributed] is not installed")


@needs_dask
def test_local_dask_cluster_equals_the_single_bake(scene_path, tmp_path):
    """Two worker processes that open the stage themselves give the local bytes (T0 and T1)."""
    settings = BakeSettings.fixed(**SMALL, bounces=1, jobs=2)
    single = tmp_path / "single" / "baked.usda"
    pipeline_m.bake_stage(str(scene_path), str(single), settings)
    out = tmp_path / "dask" / "baked.usda"
    result = pipeline_m.bake_stage(str(scene_path), str(out), settings, scheduler="local")
    assert result.backend == "dask" and result.rays == 2 * result.texels * settings.samples
    assert tree(out.parent) == tree(single.parent)


@pytest.fixture
def threads_cluster(monkeypatch):
    """``--scheduler local`` on worker threads of this process, so tests can patch the worker code."""
    from prtusd.bake import distributed, pipeline

    def executor_for(settings, scheduler, retries, report):
        return distributed.DaskExecutor("local", workers=2, retries=retries, processes=False, report=report)
    monkeypatch.setattr(pipeline, "executor_for", executor_for)
    return distributed


@needs_dask
def test_dask_retries_flaky_tasks_and_fails_cleanly_for_good(threads_cluster, scene_path, tmp_path, monkeypatch):
    real = threads_cluster.compute_task
    seen = set()

    def flaky(job, tiles):          # every task fails on its first try
        key = (job.token, tiles[0].mesh, tiles[0].start)
        if key not in seen:
            seen.add(key)
            raise OSError("worker lost its disk")
        return real(job, tiles)

    monkeypatch.setattr(threads_cluster, "compute_task", flaky)
    single = tmp_path / "single" / "baked.usda"
    pipeline_m.bake_stage(str(scene_path), str(single), BakeSettings.fixed(**SMALL))
    out = tmp_path / "flaky" / "baked.usda"
    pipeline_m.bake_stage(str(scene_path), str(out), BakeSettings.fixed(**SMALL), scheduler="local", retries=1)
    assert tree(out.parent) == tree(single.parent)

    def broken(job, tiles):
        if job.paths[tiles[0].mesh] == "/World/Wall":
            raise ValueError("bad texel")
        return real(job, tiles)

    monkeypatch.setattr(threads_cluster, "compute_task", broken)
    out = tmp_path / "broken" / "baked.usda"
    with pytest.raises(PrtError, match=r"failed on the Dask cluster after 1 retries \(/World/Wall.*bad texel"):
        pipeline_m.bake_stage(str(scene_path), str(out), BakeSettings.fixed(**SMALL), scheduler="local", retries=1)
    assert not out.exists() and not record_m.texture_folder(out).exists()


# --------------------------------------------------------------------------
# the command line and --json


def cli(*args):
    return subprocess.run([sys.executable, "-m", "prtusd", *map(str, args)], capture_output=True, text=True)


def test_cli_json_for_bake_shards_merge_inspect_check(scene_path, edit_scene, tmp_path):
    out = tmp_path / "cli" / "baked.usda"
    args = ["--resolution", 32, "--samples", 8, "--bands", 2, "--quiet", "--json"]
    proc = cli("bake", scene_path, "-o", out, *args)
    assert proc.returncode == 0, proc.stderr
    doc = first = json.loads(proc.stdout)
    assert doc["backend"] == "local" and len(doc["rebaked"]) == 4 and doc["kept"] == []
    assert doc["rays"] == doc["texels"] * 8 > 0
    assert doc["bytes"]["files"] == 6 and doc["bytes"]["fileBytes"] > 0 and doc["bytes"]["textureBytes"] > 0
    assert {"read", "uv", "transfer", "write", "total"} <= set(doc["timings"])
    edit_scene(basement_x=0.5)
    doc = json.loads(cli("bake", scene_path, "-o", out, *args).stdout)
    assert {(r["prim"], tuple(r["reasons"])) for r in doc["rebaked"]} == {
        ("/World/Basement", (provenance.MOVED,)),
        ("/World/Sphere", ("occluder /World/Basement moved",))}
    assert {k["prim"] for k in doc["kept"]} == {"/World/Floor", "/World/Wall"}
    # Shards and merge through the CLI.
    farm = tmp_path / "farm" / "baked.usda"
    folders = []
    for i in (1, 2):
        proc = cli("bake", scene_path, "-o", farm, *args, "--shard", f"{i}/2")
        assert proc.returncode == 0, proc.stderr
        folders.append(json.loads(proc.stdout)["shard"]["folder"])
    proc = cli("merge", farm, *folders, "--json")
    assert proc.returncode == 0, proc.stderr
    merged = json.loads(proc.stdout)
    assert merged["backend"] == "merge" and len(merged["rebaked"]) == 4
    assert merged["shard"]["rays"] == first["rays"] and merged["shard"]["pending"] is None
    assert tree(farm.parent) == tree(out.parent)
    # inspect and check read the same hashes.
    inspected = json.loads(cli("inspect", out, "--json").stdout)
    assert inspected["counts"]["fresh"] == 4
    proc = cli("check", out, "--json")
    assert proc.returncode == 0 and json.loads(proc.stdout)["errors"] == 0
    proc = cli("merge", farm, tmp_path / "nope")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "does not exist" in proc.stderr
    proc = cli("bake", scene_path, "-o", farm, "--shard", "3/2")
    assert proc.returncode == 2 and "need 1 <= I <= N" in proc.stderr


def test_without_dask_the_core_works_and_scheduler_says_what_to_install(scene_path, tmp_path):
    plain, dask_out = tmp_path / "plain" / "baked.usda", tmp_path / "nodask" / "baked.usda"
    args = ["--resolution", "32", "--samples", "8", "--bands", "2", "--quiet"]
    code = ("import sys; sys.modules['dask'] = None; sys.modules['distributed'] = None\n"
            "from prtusd.cli import main\n"
            f"main(['bake', {str(scene_path)!r}, '-o', {str(plain)!r}, *{args!r}], standalone_mode=False)\n"
            f"sys.argv = ['prtusd', 'bake', {str(scene_path)!r}, '-o', {str(dask_out)!r}, *{args!r}, "
            "'--scheduler', 'local']\n"
            "main()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == "prtusd: --scheduler needs Dask: pip install 'prtusd[distributed]'"
    assert plain.is_file() and not dask_out.exists()
