"""The house rules of docs/architecture.md, checked on the source tree.

- The layer list of docs/architecture.md is the import contract of
  pyproject.toml (which ``make test`` runs with ``lint-imports``).
- No import of prtusd's own code hides inside a function (the only
  function-local imports are the optional dependencies, and the CLI's
  commands, which import what they run when they run, for startup).
- No module is over 600 lines; every module says what it is.
- Code, comments, messages and docs cite no issue numbers and no design file
  outside the repository.
- The method registry drives the CLI's choices and the shaders' constants.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

from prtusd.cli import main
from prtusd.render import gpu, methods
from prtusd.render.shaders import SHADER_SUFFIXES, load_source
from prtusd.tools import bench_plan

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "prtusd"
MAX_LINES = 600
OPTIONAL = {"dask", "distributed", "matplotlib"}

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_docs_layers_are_the_import_contract():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    block = re.search(r"<!-- layers:.*?-->\s*```\n(.*?)```", doc, flags=re.S)
    assert block, "docs/architecture.md lost its layer block"
    documented = [line.strip() for line in block.group(1).splitlines() if line.strip()]
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    assert documented == layers
    forbidden = next(c for c in config["contracts"] if c["type"] == "forbidden")
    assert forbidden["forbidden_modules"] == ["prtusd.testing"]
    assert sorted(forbidden["source_modules"]) == sorted(p.strip() for layer in layers for p in layer.split("|"))
    assert any(c["type"] == "acyclic_siblings" and c["ancestors"] == ["prtusd"] for c in config["contracts"])
    assert not config.get("exclude_type_checking_imports"), "a cycle must not hide behind TYPE_CHECKING"
    # every subpackage is in a layer or is prtusd.testing
    packages = {f"prtusd.{p.name}" for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    placed = {p.strip() for layer in layers for p in layer.split("|")}
    assert packages - placed == {"prtusd.testing"}


def test_no_function_local_imports_of_our_own_code():
    """The library imports at the top; the CLI alone imports a command's library when it runs (startup)."""
    found = []
    for path in modules():
        if path == PACKAGE / "cli.py":
            continue
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom):
                    name = node.module or ""
                elif isinstance(node, ast.Import):
                    name = node.names[0].name
                else:
                    continue
                if name.split(".")[0] not in OPTIONAL:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {name}")
    assert not found, "\n".join(found)


def test_modules_are_short_and_documented():
    long, bare = [], []
    for path in modules():
        text = path.read_text()
        if len(text.splitlines()) > MAX_LINES:
            long.append(f"{path.relative_to(ROOT)}: {len(text.splitlines())} lines")
        doc = ast.get_docstring(ast.parse(text))
        if path.name != "__main__.py" and (not doc or doc.startswith("TODO") or len(doc) < 40):
            bare.append(str(path.relative_to(ROOT)))
    assert not long, long
    assert not bare, bare


CITED = re.compile(r"DESIGN\.md|\.\./shared|\bissues? #?\d+\b|\bthe [\w/]+ issue\b", re.IGNORECASE)


@pytest.mark.parametrize("folder", ["prtusd", "tests", "benchmarks", "glsl", "docs", "schemas", "stages"])
def test_no_issue_numbers_or_outside_design_files(folder):
    hits = []
    for path in sorted((ROOT / folder).rglob("*")):
        if path.suffix not in (".py", ".md", ".glsl", ".frag", ".vert", ".usda", ".json") or \
                path.name == Path(__file__).name:
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if CITED.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_the_method_registry_drives_cli_and_shaders():
    render = main.commands["render"]
    option = next(p for p in render.params if p.name == "method")
    assert tuple(option.type.choices) == methods.METHOD_NAMES
    bench = main.commands["bench"]
    assert next(p for p in bench.params if p.name == "methods").default == ",".join(bench_plan.BENCH_METHODS)
    assert bench_plan.BENCH_METHODS[:len(methods.METHOD_NAMES)] == methods.METHOD_NAMES
    for path in sorted(p for p in (ROOT / "glsl").iterdir() if p.suffix in SHADER_SUFFIXES):
        text = path.read_text()
        assert not re.search(r"#define\s+(METHOD_|BINDING_|UNIT_)\w+\s+\d", text), \
            f"{path.name}: method constants, binding points and texture units come from prtusd/render/"
        if not path.name.endswith("_probe.frag"):      # test targets bind their inputs where they like
            assert not re.search(r"binding\s*=\s*\d", text), f"{path.name}: a binding by number, not by name"

    text = load_source("shade.frag", {"METHOD": methods.by_name("tpfl").define}).text
    for m in methods.METHODS:
        assert f"#define {m.define_name} {m.define}" in text
    for name, value in gpu.shader_constants().items():
        assert f"#define {name} {value}" in text
    assert [m.define for m in methods.METHODS] == list(range(len(methods.METHODS)))
    assert {m.reference_model for m in methods.METHODS} <= {"full", "diffuse"}
