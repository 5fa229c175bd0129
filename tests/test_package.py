"""Packaging: what the wheel carries, where the package finds its data, and the refusals.

- pyproject.toml lists every folder of ``prtusd/`` as a package, maps the
  top-level ``schemas/`` and ``glsl/`` to ``prtusd.schemas`` and
  ``prtusd.glsl``, and its package data covers every file the code reads
  there; ``py.typed`` and the Apache-2.0 LICENSE exist.
- The usd-core lower bound is :data:`prtusd.MIN_USD_VERSION`, and the
  README and docs/conventions.md state it.
- ``prtusd plugin-path`` gives a plain ``pxr`` process (no prtusd import) the
  schema and its documentation.
- Without the schema (the plugin missing from the install, or USD's schema
  registry built before prtusd registered it) every command exits 2 in one
  line, and ``check`` never passes a stale bake; the library raises the same
  reason (``inspect_stage``, ``check_stage``, the renderer), never reading a
  baked prim as unbaked; without a usable ``pxr`` the command line says so in
  one line, exit 2, no traceback.

The end-to-end proof on a real wheel is ``.ci/wheel_smoke.sh`` (run by
``.ci/run``).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from pxr import Usd

import prtusd
from prtusd.render import shaders
from prtusd.testing.bakes import hand_bake, move_sphere
from prtusd.usd import plugin

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def _matches(name: str, patterns: list[str]) -> bool:
    return any(Path(name).match(p) for p in patterns)


# -- what the wheel carries ----------------------------------------------------


def test_every_package_folder_is_listed_and_data_folders_are_mapped():
    folders = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "prtusd").rglob("__init__.py")}
    assert set(SETUPTOOLS["packages"]) == folders | {"prtusd.schemas", "prtusd.glsl"}
    assert SETUPTOOLS["package-dir"] == {"prtusd.schemas": "schemas", "prtusd.glsl": "glsl"}


def test_package_data_covers_every_file_the_code_reads():
    data = SETUPTOOLS["package-data"]
    assert "py.typed" in data["prtusd"] and (ROOT / "prtusd" / "py.typed").is_file()
    for name in (*plugin.PLUGIN_FILES, "schema.usda"):
        assert _matches(name, data["prtusd.schemas"]), name
    shader_files = [p.name for p in (ROOT / "glsl").iterdir() if p.suffix in shaders.SHADER_SUFFIXES]
    assert len(shader_files) >= 10
    assert all(_matches(name, data["prtusd.glsl"]) for name in shader_files)
    # every file in glsl/ is a shader or the package marker: nothing is left out by the globs
    others = {p.name for p in (ROOT / "glsl").iterdir() if p.is_file()} - set(shader_files)
    assert others == {"__init__.py"}


def test_licence_and_build_backend():
    project = PYPROJECT["project"]
    assert project["license"] == "Apache-2.0" and project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert text.lstrip().startswith("Apache License") and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text and len(text.splitlines()) > 150
    (backend,) = PYPROJECT["build-system"]["requires"]
    assert re.fullmatch(r"setuptools>=(\d+)", backend) and int(backend.split(">=")[1]) >= 77


def test_usd_core_is_a_lower_bound_equal_to_the_runtime_minimum():
    (spec,) = [d for d in PYPROJECT["project"]["dependencies"] if d.startswith("usd-core")]
    m = re.fullmatch(r"usd-core>=(\d+)\.(\d+)", spec)
    assert m, f"usd-core must be a lower bound, not {spec!r}"
    assert (0, int(m.group(1)), int(m.group(2))) == prtusd.MIN_USD_VERSION
    assert Usd.GetVersion() >= prtusd.MIN_USD_VERSION and prtusd.PXR_UNUSABLE is None
    floor = ".".join(map(str, prtusd.MIN_USD_VERSION[1:]))
    assert f"usd-core`, **{floor} or newer**" in (ROOT / "README.md").read_text()
    assert f"**Supported USD: usd-core {floor}–" in (ROOT / "docs" / "conventions.md").read_text()


def test_readme_installs_every_dependency_but_usd_core_into_a_dcc():
    (line,) = [l for l in (ROOT / "README.md").read_text().splitlines()
               if l.startswith("DCC_PYTHON -m pip install ") and "--no-deps" not in l]
    listed = line.split("#")[0].split()[4:]
    required = [re.split(r"[<>=\[ ]", d)[0] for d in PYPROJECT["project"]["dependencies"]]
    assert sorted(listed) == sorted(d for d in required if d != "usd-core")


def test_data_is_found_through_the_installed_packages():
    folder = plugin.plugin_dir()
    assert all((folder / name).is_file() for name in plugin.PLUGIN_FILES)
    assert (shaders.GLSL_DIR / "mesh.vert").is_file() and (shaders.GLSL_DIR / "sh.glsl").is_file()
    assert plugin.registration_error() is None


# -- plugin-path ---------------------------------------------------------------


def _run(args, *, cwd, env=None, code=None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-c", textwrap.dedent(code)] if code else [sys.executable, "-m", "prtusd", *args]
    full_env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    full_env.update(env or {})
    return subprocess.run(command, cwd=cwd, env=full_env, capture_output=True, text=True, timeout=120)


PLAIN_PXR = """
    import json, sys
    from pxr import Usd, UsdGeom
    stage = Usd.Stage.CreateInMemory()
    prim = UsdGeom.Mesh.Define(stage, "/Mesh").GetPrim()
    applied = prim.ApplyAPI("PrtTransferAPI") if {apply} else False
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("PrtTransferAPI")
    doc = definition.GetPropertyDocumentation("prt:transfer:file") if definition else ""
    print(json.dumps({{"known": definition is not None, "applied": bool(applied), "doc": doc,
                      "prtusd": any(m.split(".")[0] == "prtusd" for m in sys.modules)}}))
"""


def test_plugin_path_gives_plain_pxr_the_schema_and_its_docs(tmp_path):
    proc = _run(["plugin-path"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    folder = Path(proc.stdout.strip())
    assert folder == plugin.plugin_dir() and (folder / "plugInfo.json").is_file()

    seen = json.loads(_run([], cwd=tmp_path, env={"PXR_PLUGINPATH_NAME": str(folder)},
                           code=PLAIN_PXR.format(apply=True)).stdout)
    assert seen["known"] and seen["applied"] and not seen["prtusd"]
    assert seen["doc"].startswith("Transfer texture T0")
    # the control: the same process without the variable does not know the schema
    unseen = json.loads(_run([], cwd=tmp_path, code=PLAIN_PXR.format(apply=False)).stdout)
    assert not unseen["known"] and unseen["doc"] == ""


def test_plugin_path_beside_import_prtusd_is_one_plugin(tmp_path):
    """The variable and ``import prtusd`` naming the same folder: one plugin, and prtusd is content."""
    code = """
        import prtusd
        from pxr import Plug
        from prtusd.usd import plugin
        print(len([p for p in Plug.Registry().GetAllPlugins() if p.name == "prtUsd"]), plugin.registration_error())
    """
    proc = _run([], cwd=tmp_path, env={"PXR_PLUGINPATH_NAME": str(plugin.plugin_dir())}, code=code)
    assert proc.stdout.split() == ["1", "None"], proc.stderr


# -- refusals ------------------------------------------------------------------

# A process whose installed package lacks the plugin, as a wheel built without schemas/ was.
NO_PLUGIN = """
    import pathlib, sys
    from importlib import resources
    files = resources.files
    resources.files = lambda package: pathlib.Path({empty!r}) if package == "prtusd.schemas" else files(package)
    from prtusd.cli import main
    main({args!r}, prog_name="prtusd")
"""

# A process that built USD's schema registry before prtusd registered the plugin.
REGISTRY_FIRST = """
    from pxr import Usd
    Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("PrtTransferAPI")
    from prtusd.cli import main
    main({args!r}, prog_name="prtusd")
"""


@pytest.fixture
def stale_bake(sphere_over_plane, stage_dir):
    src = sphere_over_plane()
    out = stage_dir / "out" / "baked.usda"
    hand_bake(src, out)
    move_sphere(src)
    return out


def test_check_fails_a_stale_bake_and_refuses_without_the_schema(stale_bake, tmp_path):
    # the schema known: the stale bake fails check (exit 1)
    proc = _run(["check", str(stale_bake)], cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "stale" in proc.stdout

    empty = tmp_path / "empty"
    empty.mkdir()
    cases = {
        "schema plugin is missing": NO_PLUGIN.replace("{empty!r}", repr(str(empty))),
        "schema registry was built before": REGISTRY_FIRST,
    }
    commands = [["check", str(stale_bake)], ["inspect", str(stale_bake)],
                ["render", str(stale_bake), "-o", str(tmp_path / "f.png"), "--width", "8"],
                ["bake", str(stale_bake), "-o", str(tmp_path / "b.usda")]]
    for cause, code in cases.items():
        for args in commands:
            proc = _run([], cwd=tmp_path, code=code.format(args=args))
            assert proc.returncode == 2, (cause, args, proc.stdout, proc.stderr)
            assert proc.stdout == "" and len(proc.stderr.splitlines()) == 1, (cause, args, proc.stderr)
            assert proc.stderr.startswith("prtusd: ") and cause in proc.stderr, proc.stderr
    assert not (tmp_path / "f.png").exists() and not (tmp_path / "b.usda").exists()

    # --version, --help and plugin-path still answer without the plugin (plugin-path says it is missing)
    no_plugin = cases["schema plugin is missing"]
    assert _run([], cwd=tmp_path, code=no_plugin.format(args=["--version"])).returncode == 0
    assert _run([], cwd=tmp_path, code=no_plugin.format(args=["check", "--help"])).returncode == 0
    proc = _run([], cwd=tmp_path, code=no_plugin.format(args=["plugin-path"]))
    assert proc.returncode == 2 and "schema plugin is missing" in proc.stderr
    proc = _run([], cwd=tmp_path, code=REGISTRY_FIRST.format(args=["plugin-path"]))
    assert proc.returncode == 0 and Path(proc.stdout.strip()) == plugin.plugin_dir()


def test_library_readers_raise_the_cause_without_the_schema(stale_bake, tmp_path):
    """A Python caller whose process built USD's schema registry before ``import prtusd``: PrtError, not "unbaked"."""
    code = f"""
        from pxr import Usd
        Usd.SchemaRegistry()
        Usd.Stage.Open({str(stale_bake)!r})
        from prtusd.core.errors import PrtError
        from prtusd.render.engine import RenderSettings, render_frames
        from prtusd.tools.check import check_stage
        from prtusd.tools.inspection import inspect_stage
        render = lambda path: render_frames(path, RenderSettings(width=8, msaa=1))
        for name, call in (("inspect", inspect_stage), ("check", check_stage), ("render", render)):
            try:
                call({str(stale_bake)!r})
            except PrtError as exc:
                print(name, "refused:", exc)
            else:
                print(name, "read it")
    """
    proc = _run([], cwd=tmp_path, code=code)
    lines = proc.stdout.splitlines()
    assert [line.split(" refused: ")[0] for line in lines] == ["inspect", "check", "render"], proc.stdout + proc.stderr
    assert all("its schema registry was built before prtusd registered" in line for line in lines), proc.stdout


def test_library_authoring_refuses_without_the_schema(tmp_path):
    code = """
        from pxr import Usd, UsdGeom
        stage = Usd.Stage.CreateInMemory()
        prim = UsdGeom.Mesh.Define(stage, "/Mesh").GetPrim()
        from prtusd.core.errors import PrtError
        from prtusd.usd import schema
        try:
            schema.apply_uv(prim, uv_primvar="prtUV", resolution=64, padding=2)
        except PrtError as exc:
            print("refused:", exc)
    """
    proc = _run([], cwd=tmp_path, code=code)
    assert proc.stdout.startswith("refused: USD does not know PrtTransferAPI"), proc.stdout + proc.stderr


@pytest.mark.parametrize("setup, message", [
    ("sys.modules['pxr'] = None", "cannot import pxr (USD's Python modules): install usd-core"),
    ("from pxr import Usd; Usd.GetVersion = lambda: (0, 23, 11)", "this pxr is USD 23.11 and prtusd needs 24.3"),
])
def test_without_a_usable_pxr_the_command_line_says_so_in_one_line(tmp_path, setup, message):
    code = f"""
        import runpy, sys
        {setup}
        sys.argv = ["prtusd", "check", "x.usda"]
        runpy.run_module("prtusd", run_name="__main__")
    """
    proc = _run([], cwd=tmp_path, code=code)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith(f"prtusd: {message}") and len(proc.stderr.splitlines()) == 1, proc.stderr
