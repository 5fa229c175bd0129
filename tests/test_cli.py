"""The command line: bad input answers one line on stderr, exit 2, no output."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.tools import inspection

PRTUSD = [sys.executable, "-m", "prtusd"]


def run(*args, cwd=None):
    return subprocess.run([*PRTUSD, *map(str, args)], capture_output=True, text=True, cwd=cwd)


def files_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file())


def assert_bad_input(proc, needle: str):
    assert proc.returncode == 2, proc.stderr
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("prtusd: ") and needle in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


def write_mesh_stage(path: Path, points, counts, indices, dome=True):
    b = stagegen.StageBuilder(path)
    b.mesh("M", meshes.MeshData(points=np.asarray(points, float), face_vertex_counts=np.asarray(counts),
                                  face_vertex_indices=np.asarray(indices)))
    if dome:
        b.dome()
    return b.save()


QUAD = ([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], [4], [0, 1, 2, 3])


def bake_args(src, out):
    return ["bake", src, "-o", out, "--resolution", 32, "--samples", 4, "--bands", 2]


@pytest.mark.parametrize("case, needle", [
    ("missing", "does not exist"),
    ("unparsable", "cannot read stage"),
    ("nan", "NaN"),
    ("index", "out of range"),
    ("nomesh", "no renderable mesh"),
    ("dome_missing", "texture"),
    ("dome_unreadable", "texture"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, case, needle):
    src = tmp_path / "in.usda"
    if case == "unparsable":
        src.write_text("#usda 1.0\n(\n def ???\n")
    elif case == "nan":
        pts = np.array(QUAD[0], float)
        pts[1, 0] = np.nan
        write_mesh_stage(src, pts, *QUAD[1:])
    elif case == "index":
        write_mesh_stage(src, QUAD[0], QUAD[1], [0, 1, 2, 7])
    elif case == "nomesh":
        b = stagegen.StageBuilder(src)
        b.dome()
        b.save()
    elif case.startswith("dome"):
        tex = tmp_path / "sky.exr"
        if case == "dome_unreadable":
            tex.write_bytes(b"not an exr at all")
        b = stagegen.StageBuilder(src)
        b.mesh("M", meshes.plane(1.0))
        b.dome(texture=tex)
        b.save()
    out_dir = tmp_path / "out"
    proc = run(*bake_args(src, out_dir / "baked.usda"))
    assert_bad_input(proc, needle)
    assert not out_dir.exists() or files_under(out_dir) == []


def test_unwritable_output_folder(tmp_path, sphere_over_plane):
    if os.geteuid() == 0:
        # root writes anywhere: use a path below a regular file instead.
        blocker = tmp_path / "file"
        blocker.write_text("x")
        out = blocker / "sub" / "baked.usda"
    else:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        out = ro / "baked.usda"
    src = sphere_over_plane(segments=8, rings=4)
    assert_bad_input(run(*bake_args(src, out)), "output")


def test_zero_area_faces_are_skipped_with_a_warning(tmp_path):
    pts = QUAD[0] + [[2, 0, 0]]
    src = write_mesh_stage(tmp_path / "in.usda", pts, [4, 3], [0, 1, 2, 3, 1, 1, 4])
    out = tmp_path / "out" / "baked.usda"
    proc = run(*bake_args(src, out))
    assert proc.returncode == 0, proc.stderr
    assert "zero-area" in proc.stderr and out.is_file()


def test_debug_shows_the_traceback(tmp_path):
    proc = run(*bake_args(tmp_path / "missing.usda", tmp_path / "o.usda"), "--debug")
    assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_quiet_non_interactive_bake_prints_nothing_but_json(sphere_over_plane, tmp_path):
    import json

    src = sphere_over_plane(segments=8, rings=4)
    proc = run(*bake_args(src, tmp_path / "o" / "b.usda"), "--json", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    doc = json.loads(proc.stdout)
    assert doc["rays"] == doc["texels"] * 4 and len(doc["meshes"]) == 2


# --------------------------------------------------------------------------
# exit codes: 2 bad input, 3 a bug, 130 Ctrl-C, 141 a closed pipe (prtusd.core.errors)


def _raises(exc):
    def boom(*args, **kwargs):
        raise exc
    return boom


@pytest.mark.parametrize("exc, code, first", [
    (RuntimeError("boom\n  and a second line"), 3,
     "prtusd: internal error: RuntimeError: boom and a second line (a bug; rerun with --debug"),
    (KeyError("/World/Sphere"), 3, "prtusd: internal error: KeyError: '/World/Sphere'"),
    (PrtError("stage /x.usda does not exist"), 2, "prtusd: stage /x.usda does not exist"),
    (KeyboardInterrupt(), 130, "prtusd: interrupted"),
    (BrokenPipeError(32, "Broken pipe"), 141, None),
])
def test_exit_codes_tell_a_bug_from_bad_input(sphere_over_plane, monkeypatch, exc, code, first):
    monkeypatch.setattr(inspection, "inspect_stage", _raises(exc))
    result = CliRunner().invoke(main, ["inspect", str(sphere_over_plane(segments=8, rings=4))])
    assert result.exit_code == code, result.stderr
    lines = result.stderr.splitlines()
    assert lines == [] if first is None else len(lines) == 1 and lines[0].startswith(first), result.stderr
    assert result.stdout == ""
