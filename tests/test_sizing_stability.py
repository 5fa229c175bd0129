"""Default texture sizes are stable: a prim whose own inputs did not change keeps its size.

The reach scene (:mod:`prtusd.testing.reachscene`) is baked with the default
sizing (no ``--resolution``, no ``--texel-density``) and the stage's own UVs,
authored as packed for 4096² while the textures come out smaller (a
texture's size is not its UVs' packing size). Adding the far prim grows the
scene's diagonal about sevenfold, which used to shrink every size the bake
asked for; now the floor and the wall (which cannot reach it) are kept, the
sphere and the basement (closed: they reach it) are re-baked for that reason
alone at their old sizes, and the far prim is sized at the density the first
bake derived. Removing it again keeps the floor and the wall too.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from prtusd.bake import choices, sizing, work
from prtusd.bake import plan as planmod
from prtusd.bake.pipeline import bake_stage
from prtusd.bake.settings import BakeSettings
from prtusd.store import record
from prtusd.testing.reachscene import FAR, grid_uvs, write_reach_scene
from prtusd.tools import check, inspection
from prtusd.usd.stage import read_scene

FLOOR, SPHERE, BASEMENT, WALL = "/World/Floor", "/World/Sphere", "/World/Basement", "/World/Wall"
#: The stage's UVs are packed "for" this size, with padding enough for every size the bake picks.
UV_SIZE, UV_PADDING = 4096, 512
SETTINGS = dict(samples=8, bands=2)


def _uvs(root: Path) -> dict:
    scene = read_scene(write_reach_scene(root / "plain.usda", far=True))
    return {m.path: (grid_uvs(m, UV_SIZE), UV_SIZE, UV_PADDING) for m in scene.meshes}


def _write(root: Path, **kw) -> Path:
    return write_reach_scene(root / "scene.usda", uvs=_uvs(root), **kw)


def _plan(root: Path, **settings) -> dict:
    plan = planmod.build_plan(str(root / "scene.usda"), str(root / "out" / "baked.usda"),
                              BakeSettings(**{**SETTINGS, **settings}))
    return {w.path: w for w in plan.work}


def _sizes(out: Path) -> dict:
    return {p: sizing.recorded_size(r) for p, r in record.read_record(out).prims.items()}


def _decision(out: Path, path: str) -> dict:
    return json.loads(record.read_record(out).prims[path].record["decisions"])["resolution"]


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("sizing")
    _write(root)
    bake_stage(str(root / "scene.usda"), str(root / "out" / "baked.usda"), BakeSettings(**SETTINGS))
    return root


def _copy(baked: Path, tmp_path: Path) -> Path:
    root = tmp_path / "case"
    shutil.copytree(baked, root)
    return root


def test_an_unchanged_stage_with_its_own_uvs_bakes_nothing(baked):
    out = baked / "out" / "baked.usda"
    rec = record.read_record(out)
    sizes = _sizes(out)
    # the case: the texture sizes are not the size the stage's UVs were packed for
    assert all(r.uv_resolution == UV_SIZE for r in rec.prims.values())
    assert all(size < UV_SIZE for size in sizes.values()), sizes
    plan = _plan(baked)
    assert {p: w.t0 for p, w in plan.items()} == {p: work.KEEP for p in sizes}
    assert {p: w.resolution for p, w in plan.items()} == sizes


def test_a_far_prim_added_and_removed_keeps_every_size(baked, tmp_path):
    root = _copy(baked, tmp_path)
    out = root / "out" / "baked.usda"
    before = _sizes(out)
    density = _decision(out, FLOOR)["requested"]
    _write(root, far=True)
    # the scene-derived density would now be far lower: the old rule re-sized every prim
    assert choices.default_texel_density(read_scene(root / "scene.usda")) < density / 4
    plan = _plan(root)
    assert {p: w.resolution for p, w in plan.items() if p != FAR} == before
    assert {p for p, w in plan.items() if w.t0 == work.KEEP} == {FLOOR, WALL}
    for p in (SPHERE, BASEMENT):     # closed: they reach the far prim, and that is their only reason
        assert plan[p].t0_reasons == [f"occluder {FAR} appeared"], plan[p].t0_reasons
    # the new prim is sized at the density the first bake derived, as the others were
    far = plan[FAR].decisions["resolution"]
    assert far["requested"] == pytest.approx(density)
    assert plan[FAR].resolution == choices.nice_resolution(density * (far["area"] / far["uvFraction"]) ** 0.5)
    # inspect agrees with the plan on what is fresh before the bake
    states = {m["path"]: m["state"] for m in inspection.inspect_stage(str(out))["meshes"]}
    assert {p for p, s in states.items() if s == "fresh"} == {FLOOR, WALL}
    files = {p: r.files for p, r in record.read_record(out).prims.items()}
    bake_stage(str(root / "scene.usda"), str(out), BakeSettings(**SETTINGS))
    after = record.read_record(out)
    assert {p: after.prims[p].files for p in (FLOOR, WALL)} == {p: files[p] for p in (FLOOR, WALL)}
    assert _sizes(out) == {**before, FAR: plan[FAR].resolution}
    states = {m["path"]: m["state"] for m in inspection.inspect_stage(str(out))["meshes"]}
    assert set(states.values()) == {"fresh"}, states
    assert not [f for f in check.check_stage(str(out)).findings if f.severity == "ERROR"]
    # and removed again: the floor and the wall are kept, nothing is re-sized
    _write(root)
    plan = _plan(root)
    assert {p: w.resolution for p, w in plan.items()} == before
    assert {p for p, w in plan.items() if w.t0 == work.KEEP} == {FLOOR, WALL}
    for p in (SPHERE, BASEMENT):
        assert plan[p].t0_reasons == [f"occluder {FAR} was removed"], plan[p].t0_reasons


def test_an_explicit_density_is_used_as_given(baked, tmp_path):
    root = _copy(baked, tmp_path)
    density = _decision(root / "out" / "baked.usda", FLOOR)["requested"]
    plan = _plan(root, texel_density=density / 2)
    for w in plan.values():
        assert w.decisions["resolution"]["requested"] == pytest.approx(density / 2)
        assert "settings changed" in " ".join(w.t0_reasons)


def test_a_budget_that_cannot_hold_the_new_prim_resizes_all_and_says_so(tmp_path):
    # the budget just holds the first bake: the far prim at the same density does not fit beside it
    root = tmp_path / "tight"
    root.mkdir()
    _write(root)
    probe = _plan(root)
    used = sum(w.resolution ** 2 for w in probe.values()) * sizing.bytes_per_texel(BakeSettings(**SETTINGS))
    budget = used * 1.001 / 1e6
    bake_stage(str(root / "scene.usda"), str(root / "out" / "baked.usda"),
               BakeSettings(**SETTINGS, budget_mb=budget))
    assert _sizes(root / "out" / "baked.usda") == {p: w.resolution for p, w in probe.items()}
    _write(root, far=True)
    plan = _plan(root, budget_mb=budget)
    total = sum(w.resolution ** 2 for w in plan.values()) * sizing.bytes_per_texel(BakeSettings(**SETTINGS))
    assert total <= budget * 1e6
    for w in plan.values():
        entry = w.decisions["resolution"]
        assert "cannot hold 1 new or changed prim(s)" in entry["reason"] and not entry.get("kept")
    assert any("settings changed: resolution" in " ".join(plan[p].t0_reasons) for p in (FLOOR, WALL))


def test_a_forced_size_is_not_kept_once_the_density_decides(tmp_path):
    """A bake forced to --resolution 64, then a default bake: every prim is sized by the density again
    (a forced size is not one the density chose), none reads 'kept'."""
    _write(tmp_path)
    out = tmp_path / "out" / "baked.usda"
    bake_stage(str(tmp_path / "scene.usda"), str(out), BakeSettings(resolution=64, **SETTINGS))
    work = _plan(tmp_path)
    assert not any(w.decisions["resolution"].get("kept") for w in work.values())
    assert all("requested" in w.decisions["resolution"] for w in work.values())


def test_kept_sizes_that_outgrow_the_budget_are_sized_again(baked, tmp_path):
    """Kept sizes at --bounces 1 (4× the bytes per texel) over the budget: re-sized, under the budget,
    and the reason says why; at --bounces 0 the same budget keeps them."""
    per_texel0 = sizing.bytes_per_texel(BakeSettings(**SETTINGS))
    budget = 2.0 * sum(r * r for r in _sizes(baked / "out" / "baked.usda").values()) * per_texel0 / 1e6
    _write(tmp_path)
    bake_stage(str(tmp_path / "scene.usda"), str(tmp_path / "out" / "baked.usda"),
               BakeSettings(budget_mb=budget, **SETTINGS))              # fits: half the budget
    assert all(w.decisions["resolution"].get("kept") for w in _plan(tmp_path, budget_mb=budget).values())
    work = _plan(tmp_path, budget_mb=budget, bounces=1)
    per_texel1 = sizing.bytes_per_texel(BakeSettings(**SETTINGS, bounces=1))
    assert per_texel1 == 4 * per_texel0
    assert sum(int(w.resolution) ** 2 for w in work.values()) * per_texel1 <= budget * 1e6
    assert all("re-sized" in w.decisions["resolution"]["reason"] for w in work.values())
