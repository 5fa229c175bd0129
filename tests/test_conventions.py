"""One home per convention: each is implemented once in the package, and its GLSL twin agrees with it.

=====================  =========================================  ==========================================
convention             Python home                                GLSL twin (what the GPU does)
=====================  =========================================  ==========================================
latlong mapping        ``prtusd/shmath/latlong.py`` (latlong_uv,   ``latlong_st`` in glsl/common.glsl (the
                       latlong_texel, latlong_bilinear)            background of glsl/dome.frag)
bilinear lookup        ``prtusd/shmath/texlookup.py`` (bilinear,  GL ``texture()`` with ``LINEAR`` on the
                       sample_st)                                 delegate's uploads (transfer_fetch, u_env)
sRGB                   ``prtusd/shmath/color.py``                 none: the shaders write linear radiance
unit vector            ``prtusd/shmath/vec.py`` (unit)            ``unit`` in glsl/common.glsl
light → SH             ``prtusd/shmath/lighting.py``              none: the delegate uploads the CPU
                       (light_coefficients)                       projection (LightSH block); SH evaluation
                                                                  is tests/test_render_shaders.py's
=====================  =========================================  ==========================================

Part (a) reads the package source with :mod:`ast` (function names, module
aliases, calls, float constants) and the GLSL text, so a re-implementation
under another name in another module fails here. Part (b) runs the GLSL on
the ``gl`` fixture's headless context (a one-row fragment-shader probe, as
tests/test_render_shaders.py does) and compares with the Python home; each
tolerance says where it comes from.
"""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from prtusd.render import shaders
from prtusd.render.gpu import light_block_bytes
from prtusd.render.packing import gl_rows
from prtusd.shmath import color, latlong, lighting, texlookup, vec
from prtusd.usd.light import DomeLight

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "prtusd"

F32_ULP1 = 2.0 ** -23   # float32 spacing at 1.0
F32_EPS = 2.0 ** -24    # float32 unit roundoff (half an ulp, relative)


def _sources() -> dict[str, ast.Module]:
    return {p.relative_to(REPO).as_posix(): ast.parse(p.read_text(), filename=str(p))
            for p in sorted(PACKAGE.rglob("*.py"))}


SOURCES = _sources()
GLSL_FILES = sorted(p for p in shaders.GLSL_DIR.iterdir() if p.suffix in shaders.SHADER_SUFFIXES)


def _glsl_code(text: str) -> str:
    """GLSL without comments (the code only: comments may name what they replace)."""
    return re.sub(r"//[^\n]*", "", re.sub(r"/\*.*?\*/", "", text, flags=re.S))


GLSL = {p.name: _glsl_code(p.read_text()) for p in GLSL_FILES}


def _defined_names(tree: ast.Module):
    """Every function or method defined in ``tree``, and every module-level name bound by assignment or import."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno
    for node in tree.body:
        if isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    yield target.id, node.lineno
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for alias in node.names:
                if alias.asname:          # ``from x import f as g``: a second name for f
                    yield alias.asname, node.lineno


def _called(node: ast.Call) -> str | None:
    f = node.func
    return f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None


def _calls(name: str) -> dict[str, list[int]]:
    """{module: lines} of every call of a function called ``name`` (plain or attribute)."""
    found: dict[str, list[int]] = {}
    for module, tree in SOURCES.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and _called(node) == name:
                found.setdefault(module, []).append(node.lineno)
    return found


# ---------------------------------------------------------------- (a) one definition

#: convention → (home module, names that only the home may define, the pattern such names match)
CONVENTIONS = {
    "latlong": ("prtusd/shmath/latlong.py", {"latlong_uv", "latlong_texel", "latlong_bilinear", "latlong_directions"},
                r"^_?latlong_|^_?(dirs?|directions?)_to_(uv|st|latlong)|^_?(uv|st)_to_(dirs?|directions?)$|equirect"),
    "bilinear": ("prtusd/shmath/texlookup.py", {"bilinear", "sample_st", "st_to_texel"},
                 r"^(?!latlong_).*bilinear|^_?sample_st$|^_?st_to_texel$|^_?(sample|fetch|lookup)_(st|uv|texture)$"),
    "srgb": ("prtusd/shmath/color.py", {"srgb_encode", "srgb_decode"},
             r"(?i)srgb|^_?(linear_to_|to_linear|gamma_(de|en)code|(de|en)code_gamma)"),
    "unit vector": ("prtusd/shmath/vec.py", {"unit"},
                    r"^_?(unit|unit_vec(tor)?s?|unitize|normali[sz]e[ds]?|normali[sz]e_rows|safe_normali[sz]e)$"),
    "light to SH": ("prtusd/shmath/lighting.py", {"light_coefficients"},
                    r"^_?(light_sh|unit_light|light_coeff(icient)?s|light_to_sh|sh_light|dome_sh|dome_coeff(icient)?s|"
                    r"project_dome|project_light)$"),
}


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_each_convention_is_defined_in_its_home_only(convention):
    home, canonical, pattern = CONVENTIONS[convention]
    rx = re.compile(pattern)
    home_names = {name for name, _ in _defined_names(SOURCES[home])}
    assert canonical <= home_names, f"{home} no longer defines {sorted(canonical - home_names)}"
    strays = [f"{module}:{line} {name}" for module, tree in SOURCES.items() if module != home
              for name, line in _defined_names(tree) if rx.search(name)]
    assert not strays, f"{convention} is implemented in {home}; other definitions: {strays}"


def test_patterns_catch_the_removed_duplicates():
    """The name patterns above match every duplicate this module was written against (they cannot pass vacuously)."""
    removed = {"latlong": ["latlong_uv"], "bilinear": ["sample_bilinear", "fetch_bilinear"],
               "srgb": ["srgb_to_linear", "_srgb"], "unit vector": ["_unit", "normalize"],
               "light to SH": ["light_sh", "unit_light"]}
    for convention, names in removed.items():
        rx = re.compile(CONVENTIONS[convention][2])
        assert all(rx.search(n) for n in names), convention
    # ... and not the package's legitimate neighbours.
    assert not re.search(CONVENTIONS["latlong"][2], "write_latlong_exr")
    assert not re.search(CONVENTIONS["latlong"][2], "_read_latlong")
    assert not re.search(CONVENTIONS["unit vector"][2], "to_unit")     # hashes → [0, 1), not vectors


def test_srgb_constants_appear_only_in_color_py():
    """IEC 61966-2-1's breakpoints and slope: an inline sRGB curve anywhere else carries one of them."""
    constants = {0.04045, 12.92, 1.055, 0.0031308}
    home = CONVENTIONS["srgb"][0]
    strays = [f"{module}:{node.lineno} {node.value}" for module, tree in SOURCES.items() if module != home
              for node in ast.walk(tree)
              if isinstance(node, ast.Constant) and isinstance(node.value, float) and node.value in constants]
    assert not strays, f"sRGB transfer function outside {home}: {strays}"
    seen = {node.value for node in ast.walk(SOURCES[home]) if isinstance(node, ast.Constant)}
    assert constants <= seen


def test_latlong_trigonometry_lives_in_latlong_py():
    """Longitude is atan2, latitude asin: a second direction → latlong mapping needs one of them."""
    home = CONVENTIONS["latlong"][0]
    for fn in ("arctan2", "atan2", "arcsin", "asin"):
        elsewhere = {m: lines for m, lines in _calls(fn).items() if m != home}
        assert not elsewhere, f"{fn} outside {home}: {elsewhere}"
    assert home in _calls("arctan2")
    # GLSL: inverse trigonometry only in common.glsl (latlong_st); sh.glsl evaluates without angles.
    for name, text in GLSL.items():
        if name != "common.glsl":
            assert not re.search(r"\b(atan|acos|asin)\s*\(", text), name
    assert len(re.findall(r"\batan\s*\(", GLSL["common.glsl"])) == 2


def test_texture_lookups_go_through_sample_st():
    """Texel-coordinate filtering only in texlookup.py (and the latlong lookup built on it);
    the renderer's per-vertex fetch, the T1 bake's T0 fetch and the albedo sampling call sample_st."""
    allowed = {"prtusd/shmath/texlookup.py", "prtusd/shmath/latlong.py"}
    for fn in ("bilinear", "st_to_texel"):
        elsewhere = {m: lines for m, lines in _calls(fn).items() if m not in allowed}
        assert not elsewhere, f"{fn} called outside {sorted(allowed)}: {elsewhere}"
    callers = set(_calls("sample_st"))
    assert {"prtusd/render/delegate.py", "prtusd/bake/interreflection.py", "prtusd/usd/material.py"} <= callers


def _is_row_norm(node) -> bool:
    return isinstance(node, ast.Call) and _called(node) == "norm" and any(k.arg == "axis" for k in node.keywords)


def _divisors_with_row_norms(tree: ast.Module):
    """Lines dividing by a row norm: ``x / …norm(x, axis=…)…``, or by a name bound to one in the same scope
    (``length = norm(x, axis=1); x / np.where(length > 0, length, 1)``): rows normalized by hand."""
    scopes = [tree] + [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    lines = set()
    for scope in scopes:
        lengths = {t.id for n in ast.walk(scope) if isinstance(n, ast.Assign) and _is_row_norm(n.value)
                   for t in n.targets if isinstance(t, ast.Name)}
        for node in ast.walk(scope):
            divisor = None
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
                divisor = node.right
            elif isinstance(node, ast.AugAssign) and isinstance(node.op, ast.Div):
                divisor = node.value
            if divisor is not None and any(_is_row_norm(sub) or (isinstance(sub, ast.Name) and sub.id in lengths)
                                           for sub in ast.walk(divisor)):
                lines.add(node.lineno)
    return sorted(lines)


def test_rows_are_normalized_by_unit():
    """Arrays of vectors become unit vectors through vec.unit only.

    Lone vectors (``v / np.linalg.norm(v)`` without ``axis``) are left alone
    on purpose: numpy takes a BLAS dot product there and a row reduction in
    ``unit``, which round differently in ~10 % of cases, and the sky
    generator and the test-stage cameras (committed files,
    ``stages/generate.py --check``) must keep their bits.
    """
    home = CONVENTIONS["unit vector"][0]
    strays = [f"{module}:{line}" for module, tree in SOURCES.items() if module != home
              for line in _divisors_with_row_norms(tree)]
    assert not strays, f"rows normalized by hand (use prtusd.shmath.vec.unit): {strays}"
    assert _divisors_with_row_norms(SOURCES[home]), "the detector no longer sees unit's own division"
    for by_hand in ("n = n / np.linalg.norm(n, axis=1, keepdims=True)",
                    "n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)",
                    "def f(g):\n    length = np.linalg.norm(g, axis=1, keepdims=True)\n"
                    "    return g / np.where(length > 0, length, 1.0)"):
        assert _divisors_with_row_norms(ast.parse(by_hand)), by_hand


def test_light_is_projected_by_light_coefficients_only():
    home = CONVENTIONS["light to SH"][0]
    assert set(_calls("project_latlong")) == {home}
    assert {"prtusd/render/delegate.py", "prtusd/bake/executor.py"} <= set(_calls("light_coefficients"))


def test_shaders_have_no_srgb():
    """The sRGB curve has no GLSL twin: frames are linear and 8-bit output is encoded by color.srgb_encode."""
    for name, text in GLSL.items():
        assert not re.search(r"12\.92|0\.04045|1\.055|0\.0031308|\b2\.4\b", text), name
        assert "srgb" not in text.lower(), name
    for path in sorted((PACKAGE / "render").glob("*.py")):  # no sRGB framebuffer either
        assert "FRAMEBUFFER_SRGB" not in path.read_text(), path.name


# ---------------------------------------------------------------- (b) GLSL twins on the GPU

PROBE_UNIT = 5      # texture unit of the probe's input (free in common.glsl: 0, 1, 2, 7 are taken)


def _probe(gl, tmp_path, body: str, inputs: np.ndarray, *, declarations: str = "", includes=("common.glsl",),
           defines=None, bind=(), groups: int = 1) -> np.ndarray:
    """Run ``body`` (reads ``vec4 x``, writes ``vec4 o_value``; ``u_group`` = 0 … groups−1) per row of ``inputs``.

    Returns (groups, N, 4) float32.
    """
    import moderngl

    ctx = gl.ctx
    n = len(inputs)
    lines = ["#version 430 core"]
    # Absolute includes: load_source resolves against the probe's own folder first.
    lines += [f'#include "{(shaders.GLSL_DIR / name).as_posix()}"' for name in includes]
    lines += [f"layout(binding = {PROBE_UNIT}) uniform sampler2D u_probe_input;", "uniform int u_group;",
              declarations, "layout(location = 0) out vec4 o_value;", "void main() {",
              "    vec4 x = texelFetch(u_probe_input, ivec2(gl_FragCoord.xy), 0);", body, "}"]
    (tmp_path / "probe.frag").write_text("\n".join(lines) + "\n")
    frag = shaders.load_source("probe.frag", {"SH_BANDS": 1, **(defines or {})}, search_dir=tmp_path)
    prog = ctx.program(vertex_shader=shaders.load_source("fullscreen.vert").text, fragment_shader=frag.text)
    data = np.zeros((n, 4), np.float32)
    data[:, :inputs.shape[1]] = inputs
    tex = ctx.texture((n, 1), 4, data.tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    target = ctx.texture((n, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    vao = ctx.vertex_array(prog, [])
    out = np.zeros((groups, n, 4), np.float32)
    fbo.use()
    ctx.viewport = (0, 0, n, 1)
    tex.use(location=PROBE_UNIT)
    for unit_index, texture in bind:
        texture.use(location=unit_index)
    for g in range(groups):
        if "u_group" in prog:
            prog["u_group"].value = g
        vao.render(moderngl.TRIANGLES, vertices=3)
        out[g] = np.frombuffer(target.read(), np.float32).reshape(n, 4)
    gl.park()
    for obj in (vao, prog, fbo, target, tex):
        obj.release()
    assert ctx.error == "GL_NO_ERROR"
    return out


def _directions(n: int = 2000, seed: int = 3) -> np.ndarray:
    """Float32 directions: the axes (poles, seam, image centre) and random ones."""
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d = np.vstack([np.eye(3), -np.eye(3), [[1e-3, 0.0, -1.0], [-1e-3, 0.0, -1.0]], d])
    return vec.unit(d).astype(np.float32)


# latlong_st evaluates two float32 atan's. The floor is float32 resolution
# (u, t ∈ [0, 1]: 2^-23 spacing, each operation rounding by 2^-24); GPU atan
# is a float32 minimax polynomial good to about 2^-18 rad (llvmpipe: 3e-6 rad
# measured, i.e. 5e-7 in u and 1e-6 in t). 2^-17 = 64 float32 ulps of 1.0
# bounds both with margin (still 1/128 texel of a 1024-wide latlong).
# Mesa's acos, for comparison, is off by 1.6e-4 rad (5e-5 in t) and would fail.
LATLONG_TOLERANCE = 2.0 ** -17


def test_glsl_latlong_st_is_latlong_uv(gl, tmp_path):
    d32 = _directions()
    got = _probe(gl, tmp_path, "o_value = vec4(latlong_st(x.xyz), 0.0, 0.0);", d32)[0]
    # The Python home of exactly the float32 directions the shader reads (renormalized: latlong_uv wants unit).
    u, v = latlong.latlong_uv(vec.unit(d32.astype(np.float64)))
    du = np.abs(got[:, 0] - u)
    du = np.minimum(du, 1.0 - du)                                   # u wraps: 0 and 1 are the seam
    pole = (d32[:, 0] == 0) & (d32[:, 2] == 0)                     # atan(0, 0): u undefined in GLSL
    assert pole.sum() == 2
    assert du[~pole].max() <= LATLONG_TOLERANCE, du[~pole].max()
    np.testing.assert_allclose(got[:, 1], 1.0 - v, atol=LATLONG_TOLERANCE, rtol=0)
    # The axes as the convention states them: centre +Z, u = ¼ at +X, top row (t = 1) +Y.
    np.testing.assert_allclose(got[[2, 0, 1, 4]], [[0.5, 0.5, 0, 0], [0.25, 0.5, 0, 0], [got[1, 0], 1.0, 0, 0],
                                                   [got[4, 0], 0.0, 0, 0]], atol=LATLONG_TOLERANCE)


def test_latlong_bilinear_is_sample_st_at_latlong_st():
    """The background lookup is the st lookup at (u, 1 − v), repeat in s, clamp in t: what u_env does in GL."""
    img = np.random.default_rng(4).uniform(0, 2, (8, 16, 3))
    d = _directions().astype(np.float64)
    d = vec.unit(d)
    u, v = latlong.latlong_uv(d)
    want = texlookup.sample_st(img, np.c_[u, 1.0 - v], wrap_s=True)
    # (1 − (1 − v))·H differs from v·H by float64 rounding only.
    np.testing.assert_allclose(latlong.latlong_bilinear(img, d), want, atol=1e-12, rtol=0)
    row, col = latlong.latlong_texel(d, 8, 16)
    assert np.array_equal(row, np.minimum((v * 8).astype(int), 7)) and np.array_equal(col, np.floor(u * 16) % 16)


def _dyadic_st(h: int, w: int, n: int, seed: int) -> np.ndarray:
    """st whose texel coordinates are exact multiples of 1/256, inside and up to 3 texels outside the image.

    GPUs filter with 8 fractional bits of texel position: at these points
    the quantized weights are exact, so GL and numpy weigh the same texels
    alike and only float32 arithmetic separates them.
    """
    rng = np.random.default_rng(seed)
    x = rng.integers(-3, w + 3, n) + rng.integers(0, 256, n) / 256.0        # x = s·W − ½
    y = rng.integers(-3, h + 3, n) + rng.integers(0, 256, n) / 256.0        # GL rows, bottom-up: y = t·H − ½
    return np.c_[(x + 0.5) / w, (y + 0.5) / h]


def _bilinear_tolerance(image: np.ndarray) -> float:
    # Three lerps (two per row, one between rows), each two products and a
    # sum rounded to float32: ≤ 3 roundings of the largest texel magnitude
    # per lerp, so 8 · 2^-24 · max|texel| bounds the float32 result.
    return 8 * F32_EPS * float(np.abs(image).max())


@pytest.mark.parametrize("wrap", [False, True])
def test_gl_linear_filter_is_sample_st(gl, tmp_path, wrap):
    """A texture uploaded as the renderer does (gl_rows) and read with texture(): sample_st's twin."""
    import moderngl

    h, w = 8, 16
    img = np.random.default_rng(5).uniform(-1.0, 3.0, (h, w, 4)).astype(np.float32)
    st = _dyadic_st(h, w, 3000, seed=6)
    tex = gl.ctx.texture((w, h), 4, gl_rows(img).tobytes(), dtype="f4")
    tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    tex.repeat_x = tex.repeat_y = wrap
    try:
        got = _probe(gl, tmp_path, "o_value = texture(u_tex, x.xy);", st.astype(np.float32),
                     declarations="layout(binding = 0) uniform sampler2D u_tex;", bind=[(0, tex)])[0]
    finally:
        tex.release()
    want = texlookup.sample_st(img, st, wrap_s=wrap, wrap_t=wrap)
    np.testing.assert_allclose(got, want, atol=_bilinear_tolerance(img), rtol=0)
    # The test can fail: a half-texel shift or an unflipped upload is far outside the tolerance.
    assert np.abs(texlookup.sample_st(img[::-1], st, wrap_s=wrap, wrap_t=wrap) - got).max() > 0.1


@pytest.fixture
def delegate(gl):
    from prtusd.render.delegate import RenderDelegate

    d = RenderDelegate(gl, "diffuse", "vertex", 3)
    yield d
    d.release()


def test_fragment_transfer_fetch_is_the_vertex_fetch(gl, tmp_path, delegate):
    """transfer.glsl's transfer_fetch on the delegate's T0 upload vs sample_st, the per-vertex fetch."""
    h, w, k = 16, 8, delegate.k
    data = np.random.default_rng(7).normal(size=(h, w, k)).astype(np.float32)
    padded = np.zeros((h, w, 4 * delegate.vec4s), np.float32)
    padded[..., :k] = data
    uploaded = delegate._upload_layers(padded, delegate.bands, keep=True)
    st = _dyadic_st(h, w, 2000, seed=8)
    try:
        got = _probe(gl, tmp_path, "vec4 t[SH_VEC4];\n    transfer_fetch(x.xy, t);\n    o_value = t[u_group];",
                     st.astype(np.float32), includes=("common.glsl", "transfer.glsl"),
                     defines={"SH_BANDS": delegate.bands}, bind=[(0, uploaded.texture)], groups=delegate.vec4s)
    finally:
        uploaded.texture.release()
    got = np.concatenate(list(got), axis=1)[:, :k]               # layer j holds coefficients 4j … 4j+3
    np.testing.assert_allclose(got, texlookup.sample_st(data, st), atol=_bilinear_tolerance(data), rtol=0)


def _sky_dome() -> DomeLight:
    img = np.random.default_rng(9).uniform(0.0, 4.0, (8, 16, 3)).astype(np.float32)
    c, s = math.cos(0.4), math.sin(0.4)
    return DomeLight(path="/World/Sky", image=img, scale=np.array([2.0, 1.0, 0.5]),
                     to_world=np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))


def test_gl_environment_is_latlong_bilinear(gl, tmp_path, delegate):
    """The delegate's dome texture at st: the latlong filter (repeat in u, clamp in t), rows oriented as latlong_uv's v."""
    dome = _sky_dome()
    delegate._sync_light(SimpleNamespace(dome=dome))
    st = _dyadic_st(8, 16, 2000, seed=10)
    got = _probe(gl, tmp_path, "o_value = texture(u_env, x.xy);", st.astype(np.float32),
                 declarations="layout(binding = UNIT_ENV) uniform sampler2D u_env;",
                 bind=[(2, delegate.env_texture)])[0]
    want = texlookup.sample_st(dome.image, st, wrap_s=True, wrap_t=False)
    np.testing.assert_allclose(got[:, :3], want, atol=_bilinear_tolerance(dome.image), rtol=0)


def test_gl_light_block_holds_light_coefficients(delegate):
    """No second projection on the GL side: the LightSH block is light_coefficients(dome), packed."""
    dome = _sky_dome()
    delegate._sync_light(SimpleNamespace(dome=dome))
    expected = light_block_bytes(lighting.light_coefficients(dome, delegate.bands), dome.scale)
    assert delegate.light_block.read()[:len(expected)] == expected
    np.testing.assert_array_equal(delegate.light_sh, lighting.light_coefficients(dome, delegate.bands))


# normalize(v) = v · inversesqrt(dot(v, v)): the dot product rounds ≤ 3 times
# (relative 2^-24 each; ½ of that in the root), inversesqrt is good to
# 2 ulp (GLSL 4.x precision table), the product rounds once: ≤ ~4 ulp of a
# component, and components of a unit vector are < 1 (ulp ≤ 2^-24).
UNIT_TOLERANCE = 8 * F32_EPS


def test_glsl_unit_is_vec_unit(gl, tmp_path):
    rng = np.random.default_rng(11)
    v = rng.normal(size=(2000, 3)) * 10.0 ** rng.uniform(-6, 6, (2000, 1))
    v[:4] = 0.0
    v[4] = [0.0, -3.0, 0.0]
    v32 = v.astype(np.float32)
    got = _probe(gl, tmp_path, "o_value = vec4(unit(x.xyz), 0.0);", v32)[0, :, :3]
    want = vec.unit(v32.astype(np.float64))
    assert np.array_equal(got[:4], np.zeros((4, 3)))             # no length → 0 on both sides, never NaN
    np.testing.assert_array_equal(got[4], [0.0, -1.0, 0.0])
    np.testing.assert_allclose(got, want, atol=UNIT_TOLERANCE, rtol=0)


def test_srgb_home_round_trips_and_decodes_as_the_readers_do():
    """color.srgb_decode is what the texture and dome readers apply (both precisions they use)."""
    x = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(color.srgb_decode(color.srgb_encode(x)), x, atol=1e-12)
    # The dome reader's float32 evaluation of the same curve: (x + a) and / 1.055 round once each
    # (2^-24), pow multiplies the base's relative error by 2.4 and adds its own ulp: ≤ ~7 · 2^-24.
    x32 = x.astype(np.float32)
    decoded32 = color.srgb_decode(x32, np.float32)
    assert decoded32.dtype == np.float32
    np.testing.assert_allclose(decoded32, color.srgb_decode(x32), rtol=16 * F32_EPS, atol=0)
    assert color.srgb_decode(0.5) == pytest.approx(0.21404114048223255, rel=1e-12)   # IEC 61966-2-1
