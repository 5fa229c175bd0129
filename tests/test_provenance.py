"""One freshness rule: the bake's plan, ``inspect``, ``check`` and the renderer agree on every edit.

The scene is :mod:`prtusd.testing.reachscene`'s (a floor, a sphere above it, a
basement below it, a wall, and an anchor far below that holds the scene's
box), baked once with one bounce. Each edit below is
applied to a copy of the stage, then the four readers say which textures are
stale (or missing):

- the plan of a re-bake (:func:`prtusd.bake.plan.build_plan`): what it would re-bake;
- :func:`prtusd.tools.inspection.inspect_stage`: ``state`` of T0 and of T1;
- :func:`prtusd.tools.check.check_stage`: its stale-texture errors;
- the renderer's scene index: ``stale_prims`` and ``stale_interreflection_prims()``.

All four must give the set the reach rule predicts (written out per edit
below, so a rule that went lax or strict in all four at once still fails);
``check`` reports a T1 whose own T0 is not fresh through that T0 alone. The
readers judge the baked overlay; the plan re-plans the same OUT from the
edited stage.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from prtusd.bake import plan as planmod
from prtusd.bake import work
from prtusd.bake.pipeline import bake_stage
from prtusd.bake.settings import BakeSettings
from prtusd.geometry.uv_atlas import default_padding
from prtusd.render.sceneindex import SceneIndex
from prtusd.store import provenance, record
from prtusd.testing.reachscene import ANCHOR, FAR, grid_uvs, write_reach_scene
from prtusd.testing.reachscene import PRIMS as SCENE_PRIMS
from prtusd.tools import check, inspection
from prtusd.usd import schema
from prtusd.usd.stage import open_stage, read_scene

SETTINGS = dict(resolution=32, samples=8, bands=2, bounces=1)
PRIMS = (*SCENE_PRIMS, ANCHOR)
FLOOR, SPHERE, BASEMENT, WALL = SCENE_PRIMS
T0, T1 = "transfer", "interreflection"


def both(*prims):
    return {(p, T0) for p in prims} | {(p, T1) for p in prims}


def t1(*prims):
    return {(p, T1) for p in prims}


def _rigid() -> np.ndarray:
    """A rotation about an oblique axis by 1.1 rad, then a translation (column-vector 4×4)."""
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(1.1) * k + (1 - np.cos(1.1)) * (k @ k)
    m[:3, 3] = (3.0, -2.0, 5.0)
    return m


#: edit name -> (scene changes, overlay record edit, what goes stale)
#: T1 reads every mesh its rays reach and every material, and the light's distribution (not its
#: scale); T0 reads the geometry its rays reach. The anchor reaches nothing and only the closed
#: meshes (sphere, basement) reach it.
EDITS = {
    "nothing": ({}, None, set()),
    # geometry of the sphere: itself, and the floor and basement whose rays reach it; T1 of each
    # of those (own T0); the wall reaches nothing: fresh.
    "geometry": (dict(sphere_y=1.1), None, both(SPHERE, FLOOR, BASEMENT)),
    # a neighbour out of the floor's reach moves: the basement and the sphere (closed: reaches it)
    # go stale; the floor's T0 stays fresh, its T1 sees the sphere's new T0.
    "neighbour out of reach": (dict(basement_x=0.5), None, both(BASEMENT, SPHERE) | t1(FLOOR)),
    # ... and one that rises into the floor's reach: the floor's T0 now sees it.
    "neighbour enters reach": (dict(basement_y=-0.2), None, both(BASEMENT, SPHERE, FLOOR)),
    # the floor's own UVs: its T0, and T1 of whatever sees the floor.
    "uvs": ({"uv_shift": 1e-3}, None, {(FLOOR, T0)} | t1(FLOOR, SPHERE, BASEMENT)),
    # a material: the T1 of every mesh whose rays reach the sphere, and its own (a mesh's T1 hashes
    # the materials of itself and its reach set), no T0.
    "material": (dict(sphere_color=(0.2, 0.8, 0.2)), None, t1(FLOOR, SPHERE, BASEMENT)),
    # the light's distribution: every T1, no T0.
    "light": (dict(dome_rotate_y=30.0), None, t1(*PRIMS)),
    # the light's scale: nothing (T1 is stored per unit light scale).
    "light scale": (dict(intensity=2.0), None, set()),
    # the settings the textures are judged with: the overlay says seed 1, the textures were
    # baked with seed 0 (and the plan is asked for seed 1).
    "settings": ({}, {"seed": 1}, both(*PRIMS)),
    # another file in place of the floor's T0 (its size differs from the bake record's): its T0 and
    # the T1 built on it; what sees the floor reads the floor's inputs, which did not change.
    "texture replaced": ({"replace": FLOOR}, None, both(FLOOR)),
    # the whole scene (dome included) rotated and moved: transfer is stored in each prim's own
    # frame and hashed relative to it, so nothing changes.
    "rigid motion of everything": (dict(world=_rigid()), None, set()),
    # a far-away prim only the closed meshes reach: they (and the floor's T1, which sees the
    # sphere) go stale; the floor, wall and anchor keep T0 (ε is relative to a prim's reach set).
    "far prim added": (dict(far=True), None, both(SPHERE, BASEMENT) | t1(FLOOR)),
    # a non-uniform scale of the wall: its own transfer, and every mesh whose rays reach it.
    "wall scaled": (dict(wall_scale=(1.0, 1.5, 1.0)), None, both(WALL, FLOOR, SPHERE, BASEMENT)),
    # the wall turned about its normal: its T0 (nothing in reach) stays; its T1 holds the light in its
    # frame and goes stale; what reaches the wall sees it moved.
    "wall turned": (dict(wall_turn=30.0), None, {(WALL, T1)} | both(FLOOR, SPHERE, BASEMENT)),
}


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("baked")
    uvs = _uvs(root)
    stage = write_reach_scene(root / "scene.usda", uvs=uvs, anchor=True)
    out = root / "out" / "baked.usda"
    bake_stage(str(stage), str(out), BakeSettings.fixed(**SETTINGS))
    return root


def _uvs(root: Path, shift: float = 0.0) -> dict:
    scene = read_scene(write_reach_scene(root / "plain.usda", anchor=True, far=True))
    res = SETTINGS["resolution"]
    out = {}
    for m in scene.meshes:
        uv = grid_uvs(m, res)
        if m.path == FLOOR and shift:
            uv = uv * (1.0 - 2 * shift) + shift         # stays inside [0, 1]
        out[m.path] = (uv, res, default_padding(res))
    return out


def _edit(baked: Path, tmp_path: Path, changes: dict, settings_edit: dict | None) -> tuple[Path, Path]:
    root = tmp_path / "case"
    shutil.copytree(baked, root)
    changes = dict(changes)
    shift = changes.pop("uv_shift", 0.0)
    replace = changes.pop("replace", None)
    write_reach_scene(root / "scene.usda", uvs=_uvs(root, shift), anchor=True, **changes)
    out = root / "out" / "baked.usda"
    if replace:
        texture = record.texture_files(out)[(replace, T0)]
        texture.write_bytes(texture.read_bytes() + b"\0" * 64)     # still a readable EXR
    if settings_edit:
        from pxr import Sdf

        layer = Sdf.Layer.FindOrOpen(str(out))
        for prim in PRIMS:
            attr = layer.GetAttributeAtPath(f"{prim}.{schema.BAKE_SETTINGS}")
            attr.default = schema.settings_json({**json.loads(attr.default), **settings_edit})
        layer.Save()
    return root / "scene.usda", out


def _plan(stage: Path, out: Path, settings_edit: dict | None) -> set:
    s = BakeSettings.fixed(**SETTINGS)
    if settings_edit:
        s = BakeSettings.fixed(**{**SETTINGS, **settings_edit})
    plan = planmod.build_plan(str(stage), str(out), s)
    return ({(w.path, T0) for w in plan.work if w.t0 == work.BAKE}
            | {(w.path, T1) for w in plan.work if w.t1 == work.BAKE})


def _inspect(out: Path) -> set:
    doc = inspection.inspect_stage(str(out))
    found = set()
    for m in doc["meshes"]:
        if m["state"] in ("stale", "missing"):
            found.add((m["path"], T0))
        t1_doc = (m.get("prt") or {}).get("interreflection")
        if t1_doc and t1_doc["state"] in ("stale", "missing"):
            found.add((m["path"], T1))
    return found


def _check(out: Path) -> set:
    result = check.check_stage(str(out))
    kinds = {"prtusd:TransferInputHash": T0, "prtusd:InterreflectionInputHash": T1}
    return {(f.path, kinds[f.validator]) for f in result.findings
            if f.validator in kinds and f.severity == "ERROR"}


def _render(out: Path) -> set:
    index = SceneIndex(open_stage(str(out)))
    try:
        scene, _ = index.sync(None)
        return {(p, T0) for p in scene.stale_prims} | {(p, T1) for p in scene.stale_interreflection_prims()}
    finally:
        index.close()


@pytest.mark.parametrize("edit", list(EDITS))
def test_plan_inspect_check_and_renderer_agree(baked, tmp_path, edit):
    changes, settings_edit, expected = EDITS[edit]
    stage, out = _edit(baked, tmp_path, changes, settings_edit)
    # a prim the bake never saw is unbaked for the readers and a new bake for the plan
    plan = {(p, kind) for p, kind in _plan(stage, out, settings_edit) if p != FAR}
    readers = {"inspect": _inspect(out), "render": _render(out), "plan": plan}
    for name, found in readers.items():
        assert found == expected, f"{name} on edit {edit!r}: {sorted(found)} != {sorted(expected)}"
    # check reports a T1 whose own T0 is not fresh through that T0 alone (one cause, one error)
    through_t0 = {(p, T1) for p, kind in expected if kind == T0}
    assert _check(out) == expected - through_t0, f"check on edit {edit!r}"


def test_a_missing_texture_is_missing_everywhere_and_its_t1_still_judged(baked, tmp_path):
    """A deleted T0 file: missing for the readers, re-baked by the plan; the T1 that sees it stays fresh
    (its expected hash is still computed: the texture a re-bake gives is the same)."""
    stage, out = _edit(baked, tmp_path, {}, None)
    record.texture_files(out)[(SPHERE, T0)].unlink()
    doc = {m["path"]: m for m in inspection.inspect_stage(str(out))["meshes"]}
    assert doc[SPHERE]["state"] == "missing" and "not found" in doc[SPHERE]["reason"]
    assert doc[FLOOR]["prt"]["interreflection"]["state"] == "fresh"
    assert _plan(stage, out, None) == {(SPHERE, T0), (SPHERE, T1)}


def test_reasons_name_what_changed_from_the_bake_record(baked, tmp_path):
    """With the bake record beside the textures, inspect's reasons are the plan's: specific."""
    stage, out = _edit(baked, tmp_path, dict(sphere_y=1.1), None)
    doc = {m["path"]: m for m in inspection.inspect_stage(str(out))["meshes"]}
    assert doc[SPHERE]["reason"].startswith(provenance.MOVED)
    assert doc[FLOOR]["reason"].startswith(f"occluder {SPHERE} moved")
    plan = planmod.build_plan(str(stage), str(out), BakeSettings.fixed(**SETTINGS))
    reasons = {w.path: w.t0_reasons for w in plan.work}
    assert reasons[SPHERE] == [provenance.MOVED]
    assert reasons[FLOOR] == [f"occluder {SPHERE} moved"]


def test_one_digest():
    """SHA-256 over the parts in order; arrays by dtype, shape and bytes; mappings by sorted key."""
    import hashlib

    a = np.arange(4, dtype=np.float32)
    h = hashlib.sha256()
    for part in (b"float32", b"(4,)", a.tobytes(), b"\0", repr("x").encode(), b"\0"):
        h.update(part)
    assert provenance.digest(a, "x") == h.hexdigest()
    assert provenance.digest({"b": 1, "a": a}) == provenance.digest({"a": a, "b": 1})
    assert provenance.digest({"a": a}) != provenance.digest({"a": a + 1})
    assert provenance.digest(a) != provenance.digest(a.astype(np.float64))


def test_every_digest_goes_through_provenance():
    """One hash function, one home: hashlib appears only in provenance and the digest it re-exports
    (store/digests.py, below provenance so the light hashes can use it) (and the RNG's key derivation,
    which must keep its SHA-256 bytes so rays stay the same, and the asset reader, which names its cache
    copies by content and streams the bytes ``provenance.file_digest`` hashes through USD's resolver)."""
    root = Path(__file__).resolve().parents[1] / "prtusd"
    users = sorted(str(p.relative_to(root)) for p in root.rglob("*.py") if "hashlib" in p.read_text())
    assert users == ["shmath/sampling.py", "store/digests.py", "store/provenance.py", "usd/assets.py"]
    assert "blake2" not in "".join(p.read_text() for p in root.rglob("*.py"))


def test_scale_and_reach_reasons_are_named(baked, tmp_path):
    """A non-uniform scale says so; a prim that rises into reach is named."""
    stage, out = _edit(baked, tmp_path, dict(wall_scale=(1.0, 1.5, 1.0)), None)
    doc = {m["path"]: m for m in inspection.inspect_stage(str(out))["meshes"]}
    assert doc[WALL]["reason"].startswith(provenance.SCALE_CHANGED)
    plan = planmod.build_plan(str(stage), str(out), BakeSettings.fixed(**SETTINGS))
    assert {w.path: w.t0_reasons for w in plan.work}[WALL] == [provenance.SCALE_CHANGED]
    stage, out = _edit(baked, tmp_path / "b", dict(basement_y=-0.2), None)
    plan = planmod.build_plan(str(stage), str(out), BakeSettings.fixed(**SETTINGS))
    assert f"{BASEMENT} came within reach" in {w.path: w.t0_reasons for w in plan.work}[FLOOR]
