"""What a bake leaves on disk: collision-free content names, location independence, an atomic commit.

- **Names** (:func:`prtusd.store.record.texture_name`): prim paths that fold to
  one readable stem (``/World/A_B`` and ``/World/A/B``, ``/World/Ä`` and
  ``/World/A``, ``/World/ab`` and ``/World/AB``) get names that differ, also
  case-insensitively; the content part is the SHA-256 of the EXR's bytes.
- **Location independence**: the same stage (with its dome texture) baked in
  two folders gives byte-identical layers, records and EXRs; a bake folder
  moved with its input stays fresh for ``inspect``, ``check`` and a re-bake.
- **Kill test**: ``prtusd bake`` runs in a subprocess whose ``os.replace`` and
  ``os.unlink`` call ``os._exit`` right before (or after) the Nth call inside
  OUT's folder (:data:`HARNESS`). For every such point OUT must be the previous
  bake byte for byte (before the layer's rename, the commit point) or the new
  layer with all its textures (after it); the layer opens, ``prtusd check``
  exits 0, and a re-run bake leaves exactly what an uninterrupted bake leaves.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from pxr import Sdf, Usd

from prtusd.bake.pipeline import bake_stage
from prtusd.bake.settings import BakeSettings
from prtusd.cli import main
from prtusd.store import record
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.tools import inspection

#: Small and fast: planes (2 triangles) fit a 16² atlas; every prim gets a texture.
FLAGS = ["--resolution", "16", "--samples", "8", "--no-analytic", "--jobs", "1"]
SETTINGS = dict(resolution=16, samples=8, jobs=1)
KILLED = 77

#: Runs ``prtusd <args>`` with ``os.replace`` / ``os.unlink`` counting the calls on paths inside WATCH;
#: ``os._exit(KILLED)`` right before (``before``) or after (``after``) call N (0: never). Each call's
#: operation and path are appended to LOG.
HARNESS = r"""
import os, sys
n, when, watch, log = int(sys.argv[1]), sys.argv[2], os.path.realpath(sys.argv[3]), sys.argv[4]
calls = [0]

def hooked(real, name, which):
    def call(*args, **kwargs):
        path = os.path.realpath(os.fspath(args[which]))
        if not path.startswith(watch + os.sep):
            return real(*args, **kwargs)
        calls[0] += 1
        with open(log, "a") as f:
            f.write(f"{name} {os.path.relpath(path, watch)}\n")
        if calls[0] == n and when == "before":
            os._exit(%d)
        out = real(*args, **kwargs)
        if calls[0] == n and when == "after":
            os._exit(%d)
        return out
    return call

os.replace = hooked(os.replace, "replace", 1)
os.unlink = hooked(os.unlink, "unlink", 0)
from prtusd.cli import main
main(sys.argv[5:])
""" % (KILLED, KILLED)


def write_stage(folder: Path, environment: Path | None = None) -> Path:
    """A floor and a smaller plane above it (which shadows it) under a dome."""
    b = stagegen.StageBuilder(folder / "scene.usda")
    b.mesh("Floor", meshes.plane(1.0))
    b.mesh("Top", meshes.plane(0.4), translate=[0.0, 0.5, 0.0])
    b.dome(texture=environment)
    return b.save()


def files(folder: Path) -> dict[str, bytes]:
    """Relative path → bytes of every file under ``folder``."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def bake_cli(stage: Path, out: Path, *extra: str) -> None:
    res = CliRunner().invoke(main, ["bake", str(stage), "-o", str(out), *FLAGS, *extra])
    assert res.exit_code == 0, res.output


def check_exit(out: Path) -> int:
    return CliRunner().invoke(main, ["check", str(out)]).exit_code


# ----------------------------------------------------------------- names

def test_texture_names_are_injective_also_case_insensitively():
    paths = ["/World/A_B", "/World/A/B", "/World/Ä", "/World/A", "/World/ab", "/World/AB", "/World/A__B",
             "/World/a_b", "/World/Å", "/World/日本"]
    names = [record.texture_name(p, "transfer", "0" * 64) for p in paths]
    assert len({n.casefold() for n in names}) == len(paths)
    assert all(record.is_texture_name(n) and n.isascii() for n in names)
    # the code of the path, spelled out: upper case as `_x`, `/` as `-`, other bytes as `~hh`
    assert names[0].startswith("_world-_a~5f_b.") and names[1].startswith("_world-_a-_b.")
    assert names[2].startswith("_world-~c3~84.") and names[4].startswith("_world-ab.")
    long_paths = ["/World/" + "Branch/" * 40 + leaf for leaf in ("Leaf", "Leaf2")]
    stems = [record.texture_stem(p) for p in long_paths]
    assert stems[0] != stems[1] and all(len(s) <= record.STEM_CHARS and "~~" in s for s in stems)
    assert not any("~~" in record.texture_stem(p) for p in paths)
    digest = "ab" * 32
    name = record.texture_name("/World/Floor", "interreflection", digest)
    assert name.endswith(f".interreflection.{digest[:record.CONTENT_DIGITS]}.exr")
    assert not record.is_texture_name(record.texture_name("/World/Floor", "transfer"))   # staging name
    assert not record.is_texture_name("." + name[:-4] + ".tmp123.exr")


def test_colliding_prim_paths_bake_to_distinct_files(tmp_path):
    b = stagegen.StageBuilder(tmp_path / "coll.usda")
    b.mesh("Floor", meshes.plane(2.0))
    b.xform("A")
    b.xform("G")
    spots = {"A_B": None, "ab": None, "AB": None}
    for i, name in enumerate(spots):
        b.mesh(name, meshes.plane(0.2), translate=[-1.0 + i, 0.3, 0.0])
    b.mesh("B", meshes.plane(0.2), parent="/World/A", translate=[1.0, 0.3, 1.0])
    b.mesh("Ä", meshes.plane(0.2), parent="/World/G", translate=[0.0, 0.3, 1.0])
    b.mesh("A", meshes.plane(0.2), parent="/World/G", translate=[-1.0, 0.3, 1.0])
    stage = b.save()
    out = tmp_path / "out" / "coll.usda"
    bake_cli(stage, out)
    found = record.texture_files(out)
    prims = {"/World/Floor", "/World/A_B", "/World/ab", "/World/AB", "/World/A/B", "/World/G/Ä", "/World/G/A"}
    assert {p for p, _ in found} == prims
    names = [f.name for f in found.values()]
    assert len({n.casefold() for n in names}) == len(prims) and all(f.is_file() for f in found.values())
    on_disk = sorted(p.name for p in record.texture_folder(out).glob("*.exr"))
    assert on_disk == sorted(names)
    assert check_exit(out) == 0


# ----------------------------------------------------------------- location independence

def test_the_same_bake_in_two_folders_is_byte_identical_and_moves(tmp_path):
    a = tmp_path / "a"
    (a / "env").mkdir(parents=True)
    env = meshes.write_latlong_exr(a / "env" / "sky.exr", meshes.sky_image(8, 16))
    write_stage(a, env)
    b = tmp_path / "b"
    shutil.copytree(a, b)
    for root in (a, b):
        bake_stage(str(root / "scene.usda"), str(root / "out" / "baked.usda"),
                   BakeSettings.fixed(**SETTINGS, bounces=1))
    fa, fb = files(a), files(b)
    assert ("/World/Floor", "interreflection") in record.texture_files(a / "out" / "baked.usda")
    assert fa.keys() == fb.keys()
    for key in fa:
        assert fa[key] == fb[key], key
    layer = fa["out/baked.usda"].decode()
    assert str(tmp_path) not in layer and str(tmp_path) not in fa["out/baked.textures/bake.json"].decode()
    # the dome as the stage authors it, identified by its bytes
    opened = Usd.Stage.Open(str(a / "out" / "baked.usda"))
    light = json.loads(opened.GetPrimAtPath("/World/Floor").GetAttribute("prt:bake:decisions").Get())
    light = light["bands"]["light"]
    assert light["texture"] == "./env/sky.exr" and "./env/sky.exr" in light["text"]
    assert light["textureHash"] == hashlib.sha256(env.read_bytes()).hexdigest()[:16]
    # moved (with its input): fresh for inspect, check and a re-bake, which re-traces and rewrites nothing
    c = tmp_path / "moved" / "c"
    shutil.move(a, c)
    out = c / "out" / "baked.usda"
    doc = inspection.inspect_stage(str(out))
    assert {m["state"] for m in doc["meshes"]} == {"fresh"}
    assert check_exit(out) == 0
    before = {p: (c / p).stat().st_mtime_ns for p in fa}
    result = bake_stage(str(c / "scene.usda"), str(out), BakeSettings.fixed(**SETTINGS, bounces=1))
    assert result.rebaked == [] and result.rays == 0
    assert files(c) == fa and {p: (c / p).stat().st_mtime_ns for p in fa} == before


def test_kept_and_unchanged_textures_keep_their_files(tmp_path):
    """A re-bake with another seed: the shadowed floor gets new bytes, hence a new name (the old file goes
    after the commit); the unshadowed top plane is exact whatever the seed, so its file stays as it is."""
    stage = write_stage(tmp_path)
    out = tmp_path / "out" / "baked.usda"
    bake_cli(stage, out)
    first = record.texture_files(out)
    top = first[("/World/Top", "transfer")]
    stamp = top.stat().st_mtime_ns
    bake_cli(stage, out, "--seed", "1")
    second = record.texture_files(out)
    assert second[("/World/Top", "transfer")] == top and top.stat().st_mtime_ns == stamp
    assert second[("/World/Floor", "transfer")] != first[("/World/Floor", "transfer")]
    assert not first[("/World/Floor", "transfer")].exists()
    assert sorted(record.texture_folder(out).iterdir()) == sorted([*second.values(), record.record_path(out)])


# ----------------------------------------------------------------- the kill test

def _run(harness: Path, root: Path, n: int, when: str, *extra: str) -> tuple[int, list[str]]:
    log = root / "ops.log"
    log.unlink(missing_ok=True)
    args = [sys.executable, str(harness), str(n), when, str(root / "out"), str(log), "bake",
            str(root / "scene.usda"), "-o", str(root / "out" / "baked.usda"), *FLAGS, *extra]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, KILLED), proc.stderr
    return proc.returncode, log.read_text().splitlines() if log.exists() else []


def _leftovers(folder: Path, expected: dict[str, bytes]) -> set[str]:
    """Files under ``folder`` beyond ``expected`` that are not temporaries or content-named textures."""
    extra = set(files(folder)) - set(expected)
    return {k for k in extra if not (".tmp" in Path(k).name and Path(k).name.startswith("."))
            and not record.is_texture_name(Path(k).name)}


def _referenced(out: Path) -> set[str]:
    """The texture files the layer at ``out`` names, relative to its folder."""
    layer = Sdf.Layer.OpenAsAnonymous(str(out))
    found = set()

    def visit(path):
        spec = layer.GetAttributeAtPath(path) if path.IsPropertyPath() else None
        if spec is not None and isinstance(spec.default, Sdf.AssetPath) and spec.default.path.endswith(".exr"):
            found.add(os.path.normpath(spec.default.path))
    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return found


@pytest.mark.parametrize("previous", [True, False], ids=["over a previous OUT", "first bake"])
def test_a_bake_killed_anywhere_leaves_out_consistent(tmp_path, previous):
    harness = tmp_path / "harness.py"
    harness.write_text(HARNESS)
    # what an uninterrupted bake leaves: `before` (seed 0) and `after` (seed 1 over it)
    ref = tmp_path / "ref"
    write_stage(ref)
    if previous:
        bake_cli(ref / "scene.usda", ref / "out" / "baked.usda")
    before = files(ref / "out")
    template = tmp_path / "template"
    shutil.copytree(ref, template)
    code, ops = _run(harness, ref, 0, "never", "--seed", "1")
    after = files(ref / "out")
    assert code == 0 and set(after) != set(before)
    layer_op = ops.index("replace baked.usda")
    assert ops[layer_op + 1] == "replace baked.textures/bake.json"
    assert [o for o in ops[:layer_op] if o.startswith("replace")] and all(
        ".exr" in o for o in ops[:layer_op])
    if previous:
        assert ops[layer_op + 2:] and all(o.startswith("unlink baked.textures/") for o in ops[layer_op + 2:])
    points = [(n, "before") for n in range(1, len(ops) + 1)] + [(len(ops), "after")]
    if not previous:        # a first bake: just before and after the layer's rename
        points = [(layer_op + 1, "before"), (layer_op + 1, "after")]
    for n, when in points:
        root = tmp_path / f"kill-{n}-{when}"
        shutil.copytree(template, root)
        code, _ = _run(harness, root, n, when, "--seed", "1")
        assert code == KILLED
        out = root / "out" / "baked.usda"
        committed = n - 1 > layer_op or (n - 1 == layer_op and when == "after")
        now = files(root / "out")
        if not committed:
            # the previous OUT exactly: layer, record and every file they name (or no layer at all)
            assert {k: now.get(k) for k in before} == before, (n, when)
            assert not _leftovers(root / "out", before), (n, when)
            if not previous:
                assert not out.exists()
        else:
            # the new layer and every texture it names
            assert now["baked.usda"] == after["baked.usda"], (n, when)
            named = _referenced(out)
            assert named and {k: now.get(k) for k in named} == {k: after[k] for k in named}, (n, when)
        if out.exists():
            assert Usd.Stage.Open(str(out)) is not None
            assert check_exit(out) == 0, (n, when)
        bake_cli(root / "scene.usda", out, "--seed", "1")       # the re-run: exactly the uninterrupted result
        assert files(root / "out") == after, (n, when)


def test_record_paths_are_relative_to_out(tmp_path):
    stage = write_stage(tmp_path)
    out = tmp_path / "out" / "baked.usda"
    bake_cli(stage, out)
    doc = json.loads(record.record_path(out).read_text())
    for prim in doc["prims"].values():
        for info in prim["files"].values():
            assert info["path"].startswith("./baked.textures/") and record.is_texture_name(Path(info["path"]).name)


# ----------------------------------------------------------------- layers beside OUT

def test_a_crate_out_is_byte_stable_and_a_sibling_layer_keeps_its_textures(tmp_path):
    stage = write_stage(tmp_path)
    crate = tmp_path / "out" / "baked.usdc"
    bake_cli(stage, crate)
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(crate.parent.rglob("*")) if p.is_file()}
    res = CliRunner().invoke(main, ["bake", str(stage), "-o", str(crate), *FLAGS, "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["bytes"]["layerBytes"] == 0           # an unchanged crate is not rewritten
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(crate.parent.rglob("*"))
            if p.is_file()} == before
    # baked.usda would share baked.textures/ (and remove baked.usdc's textures): refused, nothing written
    res = CliRunner().invoke(main, ["bake", str(stage), "-o", str(crate.with_suffix(".usda")), *FLAGS])
    assert res.exit_code == 2 and "already owns" in res.output
    assert not crate.with_suffix(".usda").exists() and check_exit(crate) == 0


def test_a_record_one_bake_behind_its_layer_is_not_trusted(tmp_path):
    """The state a kill between the layer's and the record's renames leaves: the next bake re-bakes what
    the record does not describe (even outside --prim) and leaves every other prim fresh."""
    stage = write_stage(tmp_path)
    out = tmp_path / "out" / "baked.usda"
    bake_cli(stage, out)
    old_record = record.record_path(out).read_bytes()
    bake_cli(stage, out, "--seed", "5")                                   # every texture re-baked, new names
    record.record_path(out).write_bytes(old_record)                       # the record one bake behind
    res = CliRunner().invoke(main, ["bake", str(stage), "-o", str(out), *FLAGS, "--seed", "5",
                                    "--prim", "/World/Top", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    rebaked = {r["prim"]: r["reasons"] for r in doc["rebaked"] if r["texture"] == "transfer"}
    assert sorted(rebaked) == ["/World/Floor", "/World/Top"]
    assert any("one bake behind" in why for why in rebaked["/World/Floor"])
    assert check_exit(out) == 0
    states = inspection.inspect_stage(str(out))
    assert [p["prt"]["state"] for p in states["meshes"]] == ["fresh", "fresh"]
