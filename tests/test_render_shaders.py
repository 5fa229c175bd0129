"""The GLSL loader (includes, defines, errors by file and line) and glsl/sh.glsl against prtusd.shmath.sh.

GL tests run on a headless EGL context (Mesa llvmpipe here) and assert that
GL records no error before and after each test.
"""

from __future__ import annotations

import numpy as np
import pytest

from prtusd.render import gpu, shaders
from prtusd.render.methods import by_name, shader_constants
from prtusd.shmath import sh


@pytest.fixture
def ctx(gl):
    assert gl.ctx.error == "GL_NO_ERROR"
    yield gl.ctx
    assert gl.ctx.error == "GL_NO_ERROR"


def _write(folder, files: dict) -> None:
    for name, text in files.items():
        (folder / name).write_text(text)


# ------------------------------------------------------------------ loader

def test_defines_come_right_after_version_in_sorted_order(tmp_path):
    """The given defines and the constants every shader gets (methods, binding points, texture units),
    sorted, right after ``#version``."""
    _write(tmp_path, {"a.frag": "#version 430 core\nvoid main() {}\n"})
    src = shaders.load_source("a.frag", {"SH_BANDS": 5, "METHOD": 0, "FLAG": True}, search_dir=tmp_path)
    lines = src.text.splitlines()
    given = {"FLAG": 1, "METHOD": 0, "SH_BANDS": 5, **shader_constants(), **gpu.shader_constants()}
    assert lines[:1 + len(given)] == ["#version 430 core"] + [f"#define {k} {v}" for k, v in sorted(given.items())]


def test_include_is_expanded_once_and_lines_map_back(tmp_path):
    _write(tmp_path, {
        "a.frag": '#version 430 core\n#include "b.glsl"\n#include "c.glsl"\nvoid main() {}\n',
        "b.glsl": '#include "c.glsl"\nfloat b() { return c(); }\n',
        "c.glsl": "float c() { return 1.0; }\n",
    })
    src = shaders.load_source("a.frag", {"X": 1}, search_dir=tmp_path)
    assert src.text.count("float c()") == 1          # include-once
    line = src.text.splitlines().index("float b() { return c(); }") + 1
    assert src.locate(line) == "b.glsl:2"
    main = src.text.splitlines().index("void main() {}") + 1
    assert src.locate(main) == "a.frag:4"


def test_include_depth_limit(tmp_path):
    depth = shaders.MAX_INCLUDE_DEPTH + 2
    files = {"a.frag": '#version 430 core\n#include "i0.glsl"\n'}
    for i in range(depth):
        files[f"i{i}.glsl"] = f'#include "i{i + 1}.glsl"\n'
    files[f"i{depth}.glsl"] = "\n"
    _write(tmp_path, files)
    with pytest.raises(shaders.ShaderError, match="nesting deeper than"):
        shaders.load_source("a.frag", search_dir=tmp_path)


def test_include_cycle_is_an_error(tmp_path):
    _write(tmp_path, {"a.frag": '#version 430 core\n#include "x.glsl"\n',
                      "x.glsl": '#include "y.glsl"\n', "y.glsl": '#include "x.glsl"\n'})
    with pytest.raises(shaders.ShaderError, match="cycle"):
        shaders.load_source("a.frag", search_dir=tmp_path)


def test_missing_include_names_file_and_line(tmp_path):
    _write(tmp_path, {"a.frag": '#version 430 core\n\n#include "nope.glsl"\n'})
    with pytest.raises(shaders.ShaderError, match=r'a\.frag:3: cannot find #include "nope.glsl"'):
        shaders.load_source("a.frag", search_dir=tmp_path)


def test_stage_without_version_is_refused(tmp_path):
    _write(tmp_path, {"a.frag": "void main() {}\n"})
    with pytest.raises(shaders.ShaderError, match="must start with #version"):
        shaders.load_source("a.frag", search_dir=tmp_path)


def test_compile_error_names_the_included_file_and_line(ctx, tmp_path):
    _write(tmp_path, {
        "v.vert": "#version 430 core\nvoid main() { gl_Position = vec4(0.0); }\n",
        "f.frag": '#version 430 core\n#include "broken.glsl"\nout vec4 c;\nvoid main() { c = vec4(f()); }\n',
        "broken.glsl": "// a helper\n\nfloat f() { return undefined_name; }\n",
    })
    with pytest.raises(shaders.ShaderError) as err:
        shaders.compile_program(ctx, "v.vert", "f.frag", {"A": 1}, search_dir=tmp_path)
    message = str(err.value)
    assert message.startswith("broken.glsl:3:"), message
    assert "undefined_name" in message


@pytest.mark.parametrize("method", ["diffuse"])
@pytest.mark.parametrize("vertex", [0, 1])
def test_shipped_programs_compile(ctx, method, vertex):
    defines = {"SH_BANDS": 5, "METHOD": by_name(method).define, "SHADING_VERTEX": vertex}
    for frag in ("shade.frag", "depth.frag"):
        shaders.compile_program(ctx, "mesh.vert", frag, defines).release()
    for samples in (1, 4):
        shaders.compile_program(ctx, "fullscreen.vert", "resolve.frag",
                                {"SH_BANDS": 5, "MSAA_SAMPLES": samples}).release()


def test_unimplemented_method_fails_at_its_error_directive(ctx):
    with pytest.raises(shaders.ShaderError, match=r"prt\.glsl:\d+"):
        shaders.compile_program(ctx, "mesh.vert", "shade.frag", {"SH_BANDS": 5, "METHOD": 7})


# ------------------------------------------------------------------ sh.glsl vs sh.py

def _glsl_basis(gl, dirs: np.ndarray, bands: int) -> np.ndarray:
    """Render sh_eval(d) for each direction into an RGBA32F target, 4 coefficients per pass."""
    import moderngl

    ctx = gl.ctx
    n = dirs.shape[0]
    k = bands * bands
    tex = ctx.texture((n, 1), 4, np.c_[dirs, np.zeros(n)].astype(np.float32).tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    target = ctx.texture((n, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    prog = shaders.compile_program(ctx, "fullscreen.vert", "sh_probe.frag", {"SH_BANDS": bands})
    vao = ctx.vertex_array(prog, [])
    out = np.zeros((n, 4 * ((k + 3) // 4)), dtype=np.float32)
    fbo.use()
    ctx.viewport = (0, 0, n, 1)
    tex.use(location=0)
    for group in range((k + 3) // 4):
        prog["u_group"].value = group
        vao.render(moderngl.TRIANGLES, vertices=3)
        out[:, 4 * group:4 * group + 4] = np.frombuffer(target.read(), dtype=np.float32).reshape(n, 4)
    gl.park()
    for obj in (vao, prog, fbo, target, tex):
        obj.release()
    return out[:, :k]


# float32 evaluation: each recurrence step rounds once (2^-24 ≈ 6e-8 relative)
# and values stay below ~2 for B ≤ 8, so ~40 chained steps stay far below 1e-5.
GLSL_SH_TOLERANCE = 1e-5


@pytest.mark.parametrize("bands", [1, 3, 5, 8])
def test_glsl_sh_matches_sh_py(gl, ctx, bands):
    rng = np.random.default_rng(7)
    d = rng.normal(size=(509, 3))
    axes = np.vstack([np.eye(3), -np.eye(3)])                 # poles and axes: the exact cases
    d = np.vstack([axes, d / np.linalg.norm(d, axis=1, keepdims=True)])
    got = _glsl_basis(gl, d, bands)
    want = sh.eval_basis(d, bands, np.float64)
    np.testing.assert_allclose(got, want, atol=GLSL_SH_TOLERANCE, rtol=0)


def test_glsl_sh_sign_convention(gl, ctx):
    """No Condon–Shortley phase: y_1,-1 = +c·y, y_1,0 = +c·z, y_1,1 = +c·x."""
    c = np.sqrt(3 / (4 * np.pi))
    got = _glsl_basis(gl, np.eye(3), 2)
    np.testing.assert_allclose(got[:, 1:4], [[0, 0, c], [c, 0, 0], [0, c, 0]], atol=GLSL_SH_TOLERANCE)
