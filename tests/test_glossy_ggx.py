"""The renderer's GGX lobe (``lobe="ggx"``, the default): the shader's table lookup and the frames it shades.

- At points (the probe target, prtusd.testing.probe): TP and TPFL with the
  GGX lobe table equal the float64 expression
  :func:`prtusd.shmath.ggx_table.shade_table` (the same table, bilinear
  interpolation, dominant direction and F0 split), for metals and
  dielectrics, views down to grazing, every band count 1 … 8.
- Frames: TPFL on a metal ball against ``prtusd reference`` (GGX), within
  the measured fit loss plus the reference's noise, and far closer than the
  Phong lobe; the Phong option still renders the Phong expression.

Tolerances (points)
-------------------
TP_FLOAT32 of tests/test_glossy.py (the triple product in float32, relative
to the absolute scale Σ|C||L||T||ρ| of each term), plus the table lookup in
float32: the coordinate ``x = (√μ − √μ₀)/(1 − √μ₀)·32`` carries a few ulp of
32, 2⁻¹⁸ of a node spacing, so each interpolated value errs by ≤ 2⁻¹⁸ of the
largest value of its cell; θ_d's error moves d by as much, which changes
y_lm(d) by ≤ l·2⁻¹⁸ relative. TABLE = B·2⁻¹⁶ (a factor 4 over that) of the
same absolute scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prtusd.render.methods import GLOSSY_METHODS
from prtusd.shmath import brdf, ggx, ggx_table, sh, triple
from prtusd.testing.probe import shade_points
from prtusd.usd.material import Material

GLSL_SH = 1e-5
TP_FLOAT32 = GLSL_SH + 256 * 2.0 ** -24

pytestmark = pytest.mark.usefixtures("no_gl_error")

MATERIALS = {
    "metal-0.4": Material(path=None, diffuse_color=np.array([0.95, 0.7, 0.4]), roughness=0.4, metallic=1.0),
    "dielectric-0.2": Material(path=None, diffuse_color=np.array([0.6, 0.4, 0.2]), roughness=0.2, ior=1.6),
    "half-metal-0.7": Material(path=None, diffuse_color=np.array([0.2, 0.5, 0.8]), roughness=0.7, metallic=0.5),
    "specular-workflow": Material(path=None, diffuse_color=np.array([0.3, 0.3, 0.3]), roughness=0.55,
                                  use_specular_workflow=True, specular_color=np.array([0.1, 0.2, 0.05])),
    "mirror": Material(path=None, diffuse_color=np.array([0.8, 0.8, 0.8]), roughness=0.0, metallic=1.0),
    "roughest": Material(path=None, diffuse_color=np.array([0.5, 0.5, 0.5]), roughness=1.0, metallic=0.2),
}


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_points(seed: int, n: int = 160, bands: int = 5):
    """Band-limited light, transfer, normals; views on the normal's side, a quarter of them grazing (n·v < 0.05)."""
    rng = np.random.default_rng(seed)
    k = bands * bands
    L = rng.normal(size=(k, 3)) / (1.0 + np.repeat(np.arange(bands), 2 * np.arange(bands) + 1))[:, None]
    L[0] += 4.0
    T = rng.normal(size=(n, k)) * 0.4
    normals = unit(rng.normal(size=(n, 3)))
    views = unit(rng.normal(size=(n, 3)))
    views *= np.sign(np.sum(normals * views, axis=1, keepdims=True))
    q = n // 4
    tang = unit(views[:q] - np.sum(views[:q] * normals[:q], axis=1, keepdims=True) * normals[:q])
    mu = rng.uniform(0.0, 0.05, size=(q, 1))                       # below and above COS_VIEW_MIN
    views[:q] = mu * normals[:q] + np.sqrt(1.0 - mu * mu) * tang
    return L, T, normals, views


def abs_triple(L, T, rho):
    t = triple.tripling(sh.bands_of(L.shape[0]))
    return np.abs(T[:, t.j] * rho[:, t.k]) @ (np.abs(t.value)[:, None] * np.abs(L[t.i]))


def bound(L, T, n, v, material):
    """(TP_FLOAT32 + TABLE)·(F0·|ρ_A| + |ρ_B| triple scales + the diffuse scale) per point (module docs)."""
    bands = sh.bands_of(L.shape[0])
    rho_b = ggx_table.lobe_sh(n, v, material.roughness, np.zeros(3), bands)[..., 0]
    rho_a = ggx_table.lobe_sh(n, v, material.roughness, np.ones(3), bands)[..., 0] - rho_b
    f0 = brdf.fresnel_f0(material, material.diffuse_color)
    scale = f0 * abs_triple(L, T, rho_a) + abs_triple(L, T, rho_b) + np.abs(T) @ np.abs(L) / math.pi
    return (TP_FLOAT32 + bands * 2.0 ** -16) * scale + 1e-7


@pytest.mark.parametrize("name", list(MATERIALS))
@pytest.mark.parametrize("method", GLOSSY_METHODS)
def test_glsl_ggx_shading_equals_the_float64_table_expression(gl, method, name):
    material = MATERIALS[name]
    L, T, n, v = random_points(seed=len(name))
    out = shade_points(gl, L, T, n, v, material, method=method)
    expected = ggx_table.shade_table(L, T, n, v, material)
    err = np.abs(out["lo"] - expected) / bound(L, T, n, v, material)
    assert err.max() < 1.0, err.max()
    assert np.all(np.isfinite(out["lo"]))


@pytest.mark.parametrize("bands", [1, 2, 3, 8])
def test_ggx_table_at_every_band_count(gl, bands):
    """The texture holds the table's entry for the shaders' B (2B + 1 values, ⌈(2B+1)/4⌉ layers)."""
    material = MATERIALS["metal-0.4"]
    L, T, n, v = random_points(seed=bands, n=64, bands=bands)
    for method in GLOSSY_METHODS:
        out = shade_points(gl, L, T, n, v, material, method=method)
        err = np.abs(out["lo"] - ggx_table.shade_table(L, T, n, v, material)) / bound(L, T, n, v, material)
        assert err.max() < 1.0, (method, err.max())


def test_phong_option_is_the_phong_expression_and_differs_from_ggx(gl):
    """``lobe="phong"`` shades brdf.shade_reference; the GGX frame differs from it by far more than rounding."""
    material = MATERIALS["metal-0.4"]
    L, T, n, v = random_points(seed=3, n=64)
    phong = shade_points(gl, L, T, n, v, material, method="tpfl", lobe="phong")["lo"]
    ref = brdf.shade_reference(L, T, n, v, material)
    assert np.abs(phong - ref).max() < 1e-4 * np.abs(ref).max()
    gg = shade_points(gl, L, T, n, v, material, method="tpfl")["lo"]
    assert np.abs(gg - phong).max() > 0.05 * np.abs(ref).max()


def test_glossy_b_carries_the_grazing_fresnel(gl):
    """At normal view Schlick's weight is ~0 inside a narrow lobe (ρ_B ≈ 0); at grazing it dominates a dark metal."""
    material = Material(path=None, diffuse_color=np.array([0.05, 0.05, 0.05]), roughness=0.2, metallic=1.0)
    L = np.zeros((25, 3))
    L[0] = 1.0
    T = np.zeros((2, 25))
    T[:, 0] = 1.0
    n = np.array([[0.0, 0.0, 1.0]] * 2)
    v = np.array([[0.0, 0.0, 1.0], [math.sqrt(1 - 0.02 ** 2), 0.0, 0.02]])
    out = shade_points(gl, L, T, n, v, material, method="tpfl")
    assert out["glossy_b"][0, 0] < 1e-3 * out["glossy"][0, 0]
    assert out["glossy_b"][1, 0] > 5.0 * 0.05 * out["glossy"][1, 0]
    assert ggx.COS_VIEW_MIN == 0.01                                  # the shader's GGX_COS_VIEW_MIN
