"""GLSL sources from ``glsl/``: ``#include``, injected ``#define``s, errors by file and line.

Conventions
-----------
- Every stage file starts with ``#version``; the loader inserts the
  ``#define``s right after it (``SH_BANDS``, ``METHOD``, ``SHADING_VERTEX``,
  ``MSAA_SAMPLES``, ...), in sorted order so the same settings give the same
  text.
- The shaders are the data package ``prtusd.glsl`` (the repository's
  ``glsl/``, mapped by pyproject.toml), found with :mod:`importlib.resources`
  as :data:`GLSL_DIR`.
- ``#include "name"`` is resolved against the including file's folder, then
  against :data:`GLSL_DIR`. A file is included at most once per program
  (include-once, so ``common.glsl`` and ``sh.glsl`` need no guards); nesting
  deeper than :data:`MAX_INCLUDE_DEPTH` or a cycle is a :class:`PrtError`.
- The expanded text carries no ``#line`` directives (Mesa ignores their
  source-string number); instead :class:`ShaderSource` keeps the origin
  ``(file, line)`` of every expanded line, and :func:`compile_program`
  rewrites the compiler's ``0:LINE`` locations to ``file.glsl:LINE`` and
  raises :class:`ShaderError` (a :class:`PrtError`) naming the first failing
  file and line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import moderngl

from prtusd.core.errors import PrtError
from prtusd.render import gpu, methods

GLSL_PACKAGE = "prtusd.glsl"
"""The data package holding the shader files (the repository's ``glsl/``)."""


def _glsl_dir() -> Path:
    try:
        return Path(str(resources.files(GLSL_PACKAGE)))
    except ModuleNotFoundError:  # an install without the shaders: load_source says so
        return Path(__file__).resolve().parents[1] / "glsl"


GLSL_DIR = _glsl_dir()
"""The installed shader folder (``prtusd.glsl``; ``glsl/`` of a checkout in an editable install)."""

SHADER_SUFFIXES = (".glsl", ".vert", ".frag", ".comp")
"""The shader files of :data:`GLSL_DIR` (beside them: the package's ``__init__.py``)."""

MAX_INCLUDE_DEPTH = 8
"""Deepest ``#include`` nesting accepted; deeper is reported as an error."""

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_VERSION = re.compile(r"^\s*#\s*version\b")
# Mesa: "0:12(3): error: ..."; NVIDIA: "0(12) : error C...".
_MESA_LOC = re.compile(r"\b(\d+):(\d+)\((\d+)\)")
_NV_LOC = re.compile(r"\b(\d+)\((\d+)\)\s*:")


class ShaderError(PrtError):
    """A shader that does not compile or link; the message names file and line."""


@dataclass
class ShaderSource:
    """One stage's expanded text and where each of its lines came from."""

    name: str
    text: str = ""
    origins: list[tuple[str, int]] = field(default_factory=list)  # expanded line -> (file, line)

    def locate(self, line: int) -> str:
        """``file:LINE`` of expanded line ``line`` (1-based)."""
        if 1 <= line <= len(self.origins):
            f, n = self.origins[line - 1]
            return f"{f}:{n}"
        return f"{self.name}:?{line}"

    def describe_log(self, log: str) -> str:
        """The compiler log with its locations replaced by ``file:LINE``."""
        if _MESA_LOC.search(log):
            return _MESA_LOC.sub(lambda m: f"{self.locate(int(m.group(2)))}({m.group(3)})", log)
        return _NV_LOC.sub(lambda m: f"{self.locate(int(m.group(2)))} :", log)

    def first_location(self, log: str) -> str | None:
        """``file:LINE`` of the first located message in ``log``, if any."""
        m = _MESA_LOC.search(log) or _NV_LOC.search(log)
        return self.locate(int(m.group(2))) if m else None


def _format_define(name: str, value) -> str:
    if isinstance(value, bool):
        value = int(value)
    return f"#define {name} {value}"


def load_source(name: str, defines: dict | None = None, search_dir: Path | None = None) -> ShaderSource:
    """Expand ``name`` (a file under ``search_dir``) into one GLSL text.

    Parameters
    ----------
    name : str
        Stage file, e.g. ``"mesh.vert"``.
    defines : dict, optional
        ``{NAME: value}`` injected after ``#version`` (bools become 0/1),
        after the constants every shader gets: the methods of
        :func:`prtusd.render.methods.shader_constants` (``METHOD_DIFFUSE`` …)
        and the binding points and texture units of
        :func:`prtusd.render.gpu.shader_constants`.
    search_dir : Path, optional
        Shader folder; :data:`GLSL_DIR` by default.

    Returns
    -------
    ShaderSource
        The text and the origin of each of its lines.
    """
    root = Path(search_dir) if search_dir is not None else GLSL_DIR
    path = root / name
    if not path.is_file():
        hint = "" if search_dir is not None else ": this install lacks prtusd's shaders (reinstall prtusd)"
        raise ShaderError(f"shader {path} does not exist{hint}")
    src = ShaderSource(name=name)
    out: list[str] = []
    constants = {**methods.shader_constants(), **gpu.shader_constants()}
    header = [_format_define(k, v) for k, v in sorted({**constants, **(defines or {})}.items())]
    _expand(path, root, src, out, set(), stack=[], header=header)
    src.text = "\n".join(out) + "\n"
    return src


def _expand(path: Path, root: Path, src: ShaderSource, out: list[str], included: set[Path],
            stack: list[Path], header: list[str] | None = None) -> None:
    """Append ``path``'s lines to ``out`` (nothing when already included)."""
    path = path.resolve()
    shown = _display_name(path, root)
    if path in stack:
        chain = " -> ".join(_display_name(p, root) for p in stack + [path])
        raise ShaderError(f"#include cycle: {chain}")
    if len(stack) > MAX_INCLUDE_DEPTH:
        chain = " -> ".join(_display_name(p, root) for p in stack + [path])
        raise ShaderError(f"#include nesting deeper than {MAX_INCLUDE_DEPTH}: {chain}")
    if path in included:
        return
    included.add(path)
    lines = path.read_text().splitlines()
    is_stage = header is not None
    if is_stage:
        first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
        if first is None or not _VERSION.match(lines[first]):
            raise ShaderError(f"{shown}:1: a stage file must start with #version")
    for lineno, line in enumerate(lines, start=1):
        m = _INCLUDE.match(line)
        if m:
            target = _resolve_include(m.group(1), path, root)
            if target is None:
                raise ShaderError(f'{shown}:{lineno}: cannot find #include "{m.group(1)}"')
            _expand(target, root, src, out, included, stack + [path])
            continue
        out.append(line)
        src.origins.append((shown, lineno))
        if is_stage and _VERSION.match(line):
            for d in header:
                out.append(d)
                src.origins.append(("<defines>", len(out)))
            is_stage = False


def _display_name(path: Path, root: Path) -> str:
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def _resolve_include(name: str, including: Path, root: Path) -> Path | None:
    for folder in (including.parent, root):
        candidate = folder / name
        if candidate.is_file():
            return candidate
    return None


def compile_program(ctx, vertex: str, fragment: str, defines: dict | None = None,
                    search_dir: Path | None = None):
    """Build a ``moderngl.Program`` from two stage files.

    Parameters
    ----------
    ctx : moderngl.Context
    vertex, fragment : str
        Stage file names under ``glsl/``.
    defines : dict, optional
        Injected into both stages.

    Returns
    -------
    moderngl.Program

    Raises
    ------
    ShaderError
        Naming the first failing file and line, followed by the compiler's log
        with locations rewritten to ``file:LINE``.
    """
    stages = {
        "vertex_shader": load_source(vertex, defines, search_dir),
        "fragment_shader": load_source(fragment, defines, search_dir),
    }
    try:
        return ctx.program(vertex_shader=stages["vertex_shader"].text,
                           fragment_shader=stages["fragment_shader"].text)
    except moderngl.Error as exc:
        raise _shader_error(str(exc), stages) from None


def compile_compute(ctx, name: str, defines: dict | None = None, search_dir: Path | None = None):
    """A ``moderngl.ComputeShader`` from one stage file (errors as :func:`compile_program`'s)."""
    stages = {"compute_shader": load_source(name, defines, search_dir)}
    try:
        return ctx.compute_shader(stages["compute_shader"].text)
    except moderngl.Error as exc:
        raise _shader_error(str(exc), stages) from None


def _shader_error(message: str, stages: dict) -> ShaderError:
    # moderngl's message: "GLSL Compiler failed\n\n<stage name>\n=====\n<log>"
    lines = message.strip().splitlines()
    title = lines[0] if lines else "GLSL error"
    stage = next((name for name in stages if name in lines[:3]), None)
    body = lines[3:] if stage else lines[1:]
    log = "\n".join(ln for ln in body if ln.strip() and not set(ln.strip()) <= {"="})
    if stage is not None:
        src = stages[stage]
        where = src.first_location(log) or src.name
        first = next((ln for ln in src.describe_log(log).splitlines() if ln.strip()), "")
        return ShaderError(f"{where}: {title.lower()} ({src.name}): {first.strip()}")
    first = next((ln.strip() for ln in log.splitlines() if ln.strip() != "Program"), "")
    names = " + ".join(s.name for s in stages.values())
    return ShaderError(f"{names}: {title.lower()}: {first}")
