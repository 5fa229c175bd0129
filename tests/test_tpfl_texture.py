"""Texture-space TPFL (``--method tpfl-texture``, prtusd/render/texspace.py) against per-fragment TPFL.

- The frame equals ``--method tpfl``'s (PSNR ≥ 60 dB; u is linear in T, so the
  two differ by float rounding only), with and without ``--bounces 1``, on a
  floor whose lobe keeps every band, on one whose lobe (roughness 1, cosⁿ with
  n = 0: zonal factor 0 at band 4) lets u drop band 4, and under a sharp sun
  (its shadow-map term added in the fragment as before).
- The baked meshes read u, the unbaked one is per-fragment TPFL and says why.
- The band rule is the lobe's closed form; u's bytes are 16·(3⌈B_u²/4⌉ + 1) a texel.
- A transfer texture drawn under two rotations is per-fragment TPFL; under one, one u.
- A light change recomputes u (and the frame is a fresh renderer's); ``defer`` keeps per-fragment TPFL.
"""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest
from pxr import Gf, UsdGeom, UsdLux, UsdShade

from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.glossy import glossy_material
from prtusd.render.texspace import TextureSpace, ggx_lobe_bands, lobe_bands, u_bytes_per_texel, u_layers
from prtusd.shmath.zonal import clamped_cosine_zonal
from prtusd.testing import stages as stagegen
from prtusd.testing import synthetic
from prtusd.usd.stage import open_stage, read_scene

pytestmark = pytest.mark.usefixtures("no_gl_error")
SKY = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "stages", "env", "sky.exr"))
SIZE = dict(width=80, height=48)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a[..., :3].astype(np.float64) - b[..., :3]) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(float(a[..., :3].max()) ** 2 / mse)


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    """Floor roughness 0.35 and 1.0; 4 bands; both meshes' T1 (constant indirect) on the second."""
    root = tmp_path_factory.mktemp("tpfl_texture")
    out = {}
    for name, roughness in (("sharp", 0.35), ("rough", 1.0), ("sun", 0.35)):
        src = stagegen.sphere_over_plane(root / f"{name}.usda", environment=SKY, roughness=0.4, metallic=1.0)
        stage = open_stage(src)
        if name == "sun":                       # a DistantLight: the sharp path's shadow map adds in the fragment
            sun = UsdLux.DistantLight.Define(stage, "/World/Sun")
            UsdLux.LightAPI(sun.GetPrim()).CreateIntensityAttr(3.0)
            sun.CreateAngleAttr(1.0)
            UsdGeom.Xformable(sun.GetPrim()).AddRotateXOp().Set(-60.0)
        floor = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/FloorMat/PreviewSurface"))
        floor.GetInput("roughness").Set(float(roughness))
        floor.GetInput("metallic").Set(0.5)
        floor.GetInput("diffuseColor").Set(Gf.Vec3f(0.7, 0.6, 0.5))
        stage.GetRootLayer().Save()
        bands = 5 if name == "rough" else 4
        transfer = synthetic.sphere_occluded([0.0, 1.0, 0.0], 0.5, bands=bands, order=12)
        out[name] = synthetic.write_overlay(
            src, root / f"{name}_baked.usda", {"/World/Floor": transfer}, bands=bands, resolution=24,
            interreflections={"/World/Floor": synthetic.constant_indirect((0.2, 0.15, 0.1), bands)})
    return out


def _frames(path, gl, bounces=0, lobe="ggx"):
    got = {}
    for method in ("tpfl", "tpfl-texture"):
        with Renderer(str(path), RenderSettings(method=method, bounces=bounces, lobe=lobe, **SIZE), gl=gl) as r:
            frame = r.render()
            got[method], got["suns"] = frame.color, frame.suns["lights"]
            space = r.delegate.texture_space
            if space is not None:
                got["space"] = (dict(space.per_fragment), {e.bands for e in space.entries.values()}, space.nbytes,
                                space.stats.updates)
    return got


@pytest.mark.parametrize("name, bounces, lobe", [("sharp", 0, "ggx"), ("sharp", 1, "ggx"), ("rough", 0, "ggx"),
                                                 ("rough", 1, "ggx"), ("sun", 0, "ggx"), ("rough", 0, "phong"),
                                                 ("sharp", 1, "phong")])
def test_frames_equal_per_fragment_tpfl(stages, gl, name, bounces, lobe):
    got = _frames(stages[name], gl, bounces, lobe)
    per_fragment, bands, nbytes, updates = got["space"]
    assert per_fragment == {"/World/Sphere": "no transfer texture (unshadowed fallback)"}
    materials = read_scene(open_stage(stages[name])).materials
    floor_mat = next(m for m in materials if str(m.path).endswith("FloorMat"))
    floor = glossy_material(floor_mat, 5)
    baked = 5 if name == "rough" else 4
    if lobe == "phong":
        assert bands == {min(baked, lobe_bands(floor.lobe_factors))}
        if name == "rough" and floor.exponent == 0:
            assert bands == {4}       # 5 bands baked; roughness 1's lobe (cosⁿ, n = 0) is 0 at band 4
    else:
        assert bands == {ggx_lobe_bands(floor_mat.roughness, baked)}
    assert nbytes == 24 * 24 * u_bytes_per_texel(max(bands)) and updates == 1
    assert list(got["suns"].values()) == (["sharp"] if name == "sun" else [])
    floor_lit = got["tpfl"][..., :3].max()
    assert floor_lit > 0.05
    assert _psnr(got["tpfl"], got["tpfl-texture"]) >= 60.0


def test_band_rule_and_bytes():
    # the uniform hemisphere lobe (cosⁿ with n = 0): factor ratios 1, 1/2, 0, −1/8, 0 (band 2 is 0, band 3 is not)
    assert lobe_bands(np.array([1.0, 0.5, 0.0, -0.125, 0.0])) == 4
    assert lobe_bands(np.sqrt(4 * np.pi / (2 * np.arange(5) + 1)) * clamped_cosine_zonal(5)) == 5
    assert lobe_bands(np.array([1.0, 1e-5, 0.0])) == 1
    assert lobe_bands(np.array([1.0, 0.0, 2e-4])) == 3
    assert [u_layers(b) for b in (1, 2, 3, 4, 5)] == [4, 4, 10, 13, 22]
    assert u_bytes_per_texel(5) == 352 and u_bytes_per_texel(5, "f2") == 176


def _fake(transfer, prim, key):
    rmesh = SimpleNamespace(prim_id=prim, path=f"/P{prim}")
    return SimpleNamespace(transfer=transfer, interreflection=None, rmesh=rmesh, draws=[]), key


def test_instances_under_two_rotations_are_per_fragment(gl):
    shared = SimpleNamespace(width=8, height=4, texture=None)
    lone = SimpleNamespace(width=4, height=4, texture=None)
    meshes, keys = zip(_fake(shared, 0, b"a"), _fake(shared, 1, b"b"), _fake(lone, 2, b"a"), _fake(lone, 3, b"a"))
    space = TextureSpace(gl, bands=3)
    space.update(list(meshes), [], SimpleNamespace(keys=list(keys)), light_version=1, defer=True)
    try:
        assert dict(space.per_fragment) == {"/P0": "its texture is drawn under 2 rotations",
                                            "/P1": "its texture is drawn under 2 rotations"}
        assert len(space.entries) == 1 and space.of_mesh[2] == space.of_mesh[3] is not None
        assert space.ready(2) is None and space.stats.deferred == 1       # deferred: not computed
    finally:
        space.release()


def test_a_light_change_recomputes_u(stages, gl):
    settings = RenderSettings(method="tpfl-texture", **SIZE)
    with Renderer(str(stages["sharp"]), settings, gl=gl) as r:
        r.render()
        r.delegate.defer_texture_space = True
        r.delegate.set_light_coefficients(r.delegate.light_sh * 0.5, r.delegate.light_scale * 0.5)
        deferred = r.render().color
        assert r.delegate.texture_space.stats.updates == 1 and r.delegate.texture_space.ready(0) is None
        r.delegate.defer_texture_space = False
        again = r.render().color
        assert r.delegate.texture_space.stats.updates == 2 and r.delegate.texture_space.ready(0) is not None
    assert _psnr(deferred, again) >= 60.0
    assert np.abs(deferred[..., :3]).max() > 0
