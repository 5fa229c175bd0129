"""Numerical stability at the extremes of the parameter space.

Each test names the safeguard it protects; each was checked to fail with
that safeguard removed. Tests that
already exist elsewhere are not repeated:

- SH orthonormality by exact quadrature to 1e-10 at 1, 5, 10, 16 and 20
  bands, Unsöld's identity at 40 bands, exact poles and axes (6 bands, both
  evaluation paths), float32 within 2e-6 of float64 (B = 5):
  ``tests/test_sh.py``; the float32 GLSL ``sh_eval`` within 1e-5 of float64
  at 1, 3, 5 and 8 bands (the renderer's maximum), poles and axes included:
  ``tests/test_render_shaders.py::test_glsl_sh_matches_sh_py``.
- Lobe exponents to 1e6 without overflow (ratio recurrence, no Gamma
  function): ``tests/test_sh.py::test_cosine_power_integral_vs_gamma_form``;
  frames at roughness 0 and 1: ``tests/test_glossy.py::test_extreme_roughness_renders_finite``;
  windowed glossy lobes: ``tests/test_glossy.py::test_windowing_reduces_the_negative_lobe``.
- The same seed and settings give the same texture bytes whatever ``jobs``:
  ``tests/test_bake.py::test_same_seed_same_bytes_whatever_the_jobs``.

Bakes here are 32×32 texels, 16–64 rays, renders ≤ 64 px, references
≤ 8 spp: the properties are exact (bit-equal, or float32 rounding) or
finiteness, so no Monte Carlo tolerance is involved.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, Vt

import prtusd
from prtusd.bake import pipeline, uvlayer
from prtusd.bake import settings as bake
from prtusd.bake.settings import BakeSettings
from prtusd.core.errors import PrtError
from prtusd.core.progress import RecordingReporter
from prtusd.render.methods import GLOSSY_METHODS
from prtusd.shmath import latlong, sh, zonal
from prtusd.store import record, textures
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.testing.meshes import MeshData
from prtusd.usd import schema

GLOSSY = list(GLOSSY_METHODS)
# c(n) from a normal computed out of float32 points (direction error ≲ 1e-7 rad, |∇c| ≲ 2)
# and stored as float32 (half an ulp of 1.1, 7e-8).
F32_NORMAL = 1e-6
# One ray decided differently changes T_00 by (π/N)·y_00 ≥ 0.014 at N = 64: anything
# below 1e-6 means every ray was decided the same way.
SAME_RAYS = 1e-6


def texture_of(layer: Path, prim: str, kind: str = "transfer"):
    stage = Usd.Stage.Open(str(layer))
    rec = schema.read_transfer(stage.GetPrimAtPath(prim))
    return textures.read_sh_texture(rec.file if kind == "transfer" else rec.interreflection_file)


def all_textures(layer: Path) -> dict[str, tuple]:
    """prim path → (T0, T1 or None) of every baked prim."""
    out = {}
    stage = Usd.Stage.Open(str(layer))
    for prim in stage.Traverse():
        rec = schema.read_transfer(prim)
        if rec is not None:
            t1 = textures.read_sh_texture(rec.interreflection_file) if rec.interreflection_file else None
            out[str(prim.GetPath())] = (textures.read_sh_texture(rec.file), t1)
    return out


def floor_coverage(layer: Path, prim: str = "/World/Floor") -> np.ndarray:
    """(R, R) bool: the texels the bake's G-buffer covers on ``prim`` (before dilation)."""
    from prtusd.geometry import gbuffer
    from prtusd.usd import stage as scenemod

    stage = Usd.Stage.Open(str(layer))
    rec = schema.read_transfer(stage.GetPrimAtPath(prim))
    mesh = next(m for m in scenemod.read_scene(stage).meshes if m.path == prim)
    size = textures.read_sh_texture(rec.file).data.shape[0]
    return gbuffer.rasterize(mesh, mesh.primvars[rec.uv_primvar], size).mask


def render_frame(layer, method="diffuse", **kw):
    from prtusd.render.engine import Renderer, RenderSettings

    with Renderer(str(layer), RenderSettings(method=method, msaa=1, **kw)) as r:
        return r.render(aovs=("color",)).color


# ------------------------------------------------------------------ SH far beyond the factorial range

def _naive_sectoral(dirs, bands):
    """The unstable textbook form y_mm ∝ K_mm (2m−1)!! sin^m θ: factorials, unnormalized Legendre."""
    with np.errstate(all="ignore"):
        s = np.sqrt(1 - dirs[:, 2] ** 2)
        m = bands - 1
        double_fact = np.prod(np.arange(2 * m - 1, 0, -2, dtype=np.float64))       # (2m−1)!!
        k = math.sqrt((2 * m + 1) / (4 * math.pi)) / np.sqrt(np.prod(np.arange(1, 2 * m + 1, dtype=np.float64)))
        return math.sqrt(2) * k * double_fact * s ** m


def test_sh_basis_far_beyond_the_factorial_range():
    """200 bands (l + m up to 398, (2l−1)!! ≈ 1e436): finite, Unsöld's Σ_m y_lm² = (2l+1)/(4π) to
    1e-12 in every band, exact at the poles (y_l0(±Z) = (±1)^l √((2l+1)/(4π)), every m ≠ 0 exactly 0).

    Safeguard: ``sh._eval_general`` builds each normalization by ratios (Holmes–Featherstone) and
    never forms a factorial or an unnormalized P_l^m; the textbook form overflows (checked below).
    """
    rng = np.random.default_rng(3)
    d = rng.normal(size=(40, 3))
    axes = np.vstack([np.eye(3), -np.eye(3)])
    near_pole = np.array([[1e-9, 0.0, 1.0], [0.0, -1e-12, -1.0]])
    d = np.vstack([axes, near_pole, d])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for bands in (16, 200):
        y = sh.eval_basis(d, bands)
        assert np.all(np.isfinite(y))
        for l in range(bands):
            band = y[:, l * l:(l + 1) ** 2]
            np.testing.assert_allclose((band ** 2).sum(1), (2 * l + 1) / (4 * np.pi), rtol=1e-12)
            for sign, row in ((1, 2), (-1, 5)):                                        # +Z, −Z
                assert y[row, l * l + l] == pytest.approx(sign ** l * math.sqrt((2 * l + 1) / (4 * np.pi)),
                                                          rel=1e-13)
                assert np.all(np.delete(band[row], l) == 0.0)
    # The unstable form is not finite at this band count: the test above would catch it.
    assert not np.all(np.isfinite(_naive_sectoral(d, 200)))


# ------------------------------------------------------------------ a 10^6 : 1 environment

SUN_TEXEL = (10, 40)


def sun_sky(height=32, width=64, sun=1e6):
    """Sky of radiance 1 and a one-texel sun of ``sun``: a 10^6 dynamic range."""
    img = np.ones((height, width, 3), np.float32)
    img[SUN_TEXEL] = sun
    return img


def plane_and_box(path, env=None, albedo=0.8):
    b = stagegen.StageBuilder(path)
    m = b.material("M", diffuse_color=(albedo,) * 3, roughness=0.3, metallic=0.5)
    b.mesh("Floor", meshes.plane(1.0), material=m)
    b.mesh("Box", meshes.box(0.3), material=m, translate=(0.0, 0.3, 0.0))
    b.dome(texture=env)
    b.camera(eye=(0.0, 1.5, 2.5), target=(0.0, 0.2, 0.0))
    return b.save()


def test_sun_environment_projects_exactly_and_stays_finite_through_bake_render_reference(tmp_path):
    """A one-texel sun 10^6 times the sky, stored as a float EXR: L_00 equals the exactly summed
    (math.fsum) integral to 1e-12 relative (float64 accumulation), at 5 and 16 bands nothing is
    NaN/Inf, and the bake (T0 and T1), the diffuse and glossy frames and the reference are finite.

    Safeguards: float64 accumulation in ``sh.project_latlong`` (in float32, L_00 is off by 8e-6
    relative: the sky's share is lost to the sun's rounding); T1 stored as float where it leaves
    the half range (``pipeline.store_texture``, tested on its own below).
    """
    from prtusd.reference import ReferenceSettings, render

    img = sun_sky()
    omega = latlong.latlong_solid_angles(*img.shape[:2])
    exact = math.fsum((img[..., 0].astype(np.float64) * omega[:, None]).ravel()) / math.sqrt(4 * math.pi)
    for bands in (5, 16):
        L = latlong.project_latlong(img, np.eye(3), bands)
        assert np.all(np.isfinite(L))
        assert L[0, 0] == pytest.approx(exact, rel=1e-12)
    env = meshes.write_latlong_exr(tmp_path / "sun.exr", img, half=False)
    stage = plane_and_box(tmp_path / "sun.usda", env)
    out = tmp_path / "baked" / "sun.usda"
    pipeline.bake_stage(str(stage), str(out), BakeSettings.fixed(resolution=32, samples=16, bands=5, bounces=1, jobs=2))
    for t0, t1 in all_textures(out).values():
        assert np.all(np.isfinite(t0.data)) and np.all(np.isfinite(t1.data))
        assert np.abs(t1.data).max() > 100.0                                           # the sun is in T1
    for method in ["diffuse"] + GLOSSY:
        frame = render_frame(out, method, width=48)
        assert np.all(np.isfinite(frame)) and frame[..., :3].max() > 100.0
    ref = render(str(stage), ReferenceSettings(width=32, spp=8, jobs=2))
    assert np.all(np.isfinite(ref.color)) and np.all(np.isfinite(ref.stderr))


def test_sun_ringing_is_measured_and_windowing_reduces_it():
    """Documented behaviour (docs/tradeoffs.md): at 5 bands the sun's SH rings. Measured on a
    degree-60 quadrature: the reconstructed radiance dips to −15 % of its peak with 50 % of the
    positive mass negative; the unshadowed irradiance Σ L_i c_i(n) of a surface facing away from
    the sun is −3.2 % of the peak irradiance (the truth is the sky's +π, ≥ 0): PRT shades such
    surfaces negative. Hann (Lanczos) σ-factors cut the radiance's negative mass to 8 % (14 %) and
    the irradiance dip to −1.7 % (−1.4 %). The renderer does not window the light.
    """
    L = latlong.project_latlong(sun_sky(), np.eye(3), 5)[:, 0]
    dirs, w = sh.quadrature(60)
    Y = sh.eval_basis(dirs, 5)
    C = zonal.rotate_zonal(zonal.clamped_cosine_zonal(5), dirs)
    figures = {}
    for kind in ("none", "hann", "lanczos"):
        Lw = L * sh.expand_bands(zonal.window(5, kind))
        f, E = Y @ Lw, C @ Lw
        figures[kind] = (-(np.maximum(-f, 0) * w).sum() / (np.maximum(f, 0) * w).sum(), E.min() / E.max())
        assert np.all(np.isfinite(f)) and np.all(np.isfinite(E))
    neg_mass, dip = figures["none"]
    assert neg_mass < -0.4 and dip < -0.025                      # the ringing is there ...
    for kind in ("hann", "lanczos"):
        assert figures[kind][0] > 0.35 * neg_mass                # ... windows cut the negative mass
        assert figures[kind][1] > 0.6 * dip                      # ... and the irradiance dip


def test_sun_beyond_half_in_the_environment_file_is_refused(tmp_path):
    """The same sun in a *half* EXR overflows to Inf: bake and reference refuse it with one clear
    PrtError naming the texture, instead of NaN textures and frames.

    Safeguard: ``scene._read_latlong`` rejects non-finite texels. Without it a T0 bake (which reads
    no light) succeeds on the broken dome, and only the ValueErrors of ``sh.project_latlong`` and
    ``envmap.Environment`` stop the renderer and the reference: an internal error, not a message.
    """
    from prtusd.reference import ReferenceSettings, render

    env = meshes.write_latlong_exr(tmp_path / "sun_half.exr", sun_sky(), half=True)
    stage = plane_and_box(tmp_path / "sun_half.usda", env)
    with pytest.raises(PrtError, match="sun_half.exr.*(NaN|infinite)"):
        pipeline.bake_stage(str(stage), str(tmp_path / "b" / "out.usda"), BakeSettings.fixed(resolution=32, samples=4))
    with pytest.raises(PrtError, match="sun_half.exr"):
        render(str(stage), ReferenceSettings(width=8, spp=1))


# ------------------------------------------------------------------ half-float storage

def test_interreflection_beyond_half_is_stored_as_float_with_a_warning(tmp_path):
    """A dome of radiance 10^6 (intensity 1: T1 is per unit *scale*, so the image's own radiance
    enters it): T1 reaches ≈ 3e5 > 65504. The bake warns per mesh, writes T1 as 32-bit float with
    its true values and no Inf; T0 (bounded, |T_i| ≲ 1.5) stays half.

    Safeguard: ``pipeline.store_texture`` checks ``textures.needs_float`` (behind it the writers'
    ``HalfOverflow`` would fail the bake rather than write Inf).
    """
    env = meshes.write_latlong_exr(tmp_path / "huge.exr", np.full((4, 8, 3), 1e6, np.float32), half=False)
    stage = plane_and_box(tmp_path / "huge.usda", env)
    report = RecordingReporter()
    out = tmp_path / "baked" / "huge.usda"
    pipeline.bake_stage(str(stage), str(out), BakeSettings.fixed(resolution=32, samples=16, bands=3, bounces=1, jobs=2),
                    report=report)
    baked = all_textures(out)
    assert set(baked) == {"/World/Floor", "/World/Box"}
    for prim, (t0, t1) in baked.items():
        assert f"{prim}: interreflection values exceed the half-float range; stored as 32-bit float" \
            in report.warnings
        assert t1.precision == "float" and np.all(np.isfinite(t1.data))
        assert np.abs(t1.data).max() > textures.HALF_MAX
        assert t0.precision == "half" and np.abs(t0.data).max() < 1.5


# ------------------------------------------------------------------ scene scale

#: The open-floor tests tilt the floor and move it off the origin, so that every coordinate of
#: every texel's surface point carries float32 rounding (an axis-aligned floor at y = 0 is exact
#: in y and hides acne).
TILT = np.array([[0.9396926, -0.3213938, 0.1169778],
                 [0.3420201, 0.8830222, -0.3213938],
                 [0.0, 0.3420201, 0.9396926]])           # Rz(20°) · Rx(20°)
OFFSET = np.array([0.3, 0.7, -0.2])


def floor_stage(path, scale, occluder=None, meters_per_unit=1.0, tilt=False):
    """A 2-triangle floor of half-size 2·scale, alone, with a box 100·scale below it (never visible
    from above: the scene is 50× larger, so is ε), or with a sphere of radius scale/2 at height
    scale; ``tilt`` rotates and moves everything by TILT and OFFSET·scale."""
    R, t = (TILT, OFFSET * scale) if tilt else (np.eye(3), np.zeros(3))
    b = stagegen.StageBuilder(path, meters_per_unit=meters_per_unit)
    m = b.material("M")
    b.mesh("Floor", meshes.plane(2.0).transformed(scale=scale).transformed(R, t), material=m)
    if occluder == "far":
        b.mesh("Box", meshes.box(0.5).transformed(scale=scale, translation=(0, -100 * scale, 0))
               .transformed(R, t), material=m)
    elif occluder == "near":
        b.mesh("Sphere", meshes.uv_sphere(0.5, segments=24, rings=12).transformed(
            scale=scale, translation=(0, scale, 0)).transformed(R, t), material=m)
    return b.save()


@pytest.mark.parametrize("occluder", [None, "far"])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_open_floor_is_exactly_the_clamped_cosine_at_every_scale(tmp_path, scale, occluder):
    """Through a real bake: every non-empty texel of an unoccluded (tilted, off-centre) floor is
    c(n), the clamped cosine's closed-form coefficients about its normal, to float32 rounding of
    the normal and the storage (1e-6). A single self-hit (acne) would move a coefficient by
    π/N·|y| ≈ 0.05.

    Safeguard: ray origins lifted by ε = max(1e-5·scene size, 64 ulp(max |coordinate|))
    (``raytrace``), relative to the scene, never an absolute constant.
    """
    stage = floor_stage(tmp_path / "floor.usda", scale, occluder, tilt=True)
    out = tmp_path / "baked" / "floor.usda"
    pipeline.bake_stage(str(stage), str(out), BakeSettings.fixed(resolution=32, samples=16, bands=5, precision="float",
                                                       jobs=2))
    data = texture_of(out, "/World/Floor").data
    expected = zonal.rotate_zonal(zonal.clamped_cosine_zonal(5), TILT[:, 1][None])[0]
    covered = floor_coverage(out)
    assert covered.mean() > 0.7                                  # the G-buffer's texels of the floor
    assert np.abs(data[covered] - expected).max() < F32_NORMAL   # every one of them, exactly
    dilated = ~covered & (np.abs(data).sum(-1) > 0)              # and the dilation copies them
    assert np.abs(data[dilated] - expected).max() < F32_NORMAL


def test_shadowed_bake_is_identical_from_a_millimetre_to_ten_kilometres(tmp_path):
    """Floor and floating sphere at scales 1e-3, 1 and 1e4 with the same UVs (authored once): both
    textures are equal at every scale, i.e. every ray is decided the same way — no acne on the floor
    or the faceted sphere, no light leaking under the sphere. Measured: bit-identical.

    Safeguard: as above, ε relative to the scene (an absolute ε is 2 % of the millimetre scene and
    below float32's ulp of 1e4).
    """
    uv_layer = tmp_path / "uv.usda"
    uvlayer.uv_layer(str(floor_stage(tmp_path / "s1.usda", 1.0, "near")), str(uv_layer), resolution=32)
    baked = {}
    for scale in (1.0, 1e-3, 1e4):
        src = floor_stage(tmp_path / f"s{scale:g}.usda", scale, "near")
        with_uvs = tmp_path / f"uv{scale:g}.usda"
        layer = Sdf.Layer.CreateNew(str(with_uvs))
        layer.TransferContent(Sdf.Layer.FindOrOpen(str(uv_layer)))
        layer.subLayerPaths.clear()
        layer.subLayerPaths.append("./" + os.path.relpath(src, tmp_path))
        layer.Save()
        out = tmp_path / f"b{scale:g}" / "baked.usda"
        result = pipeline.bake_stage(str(with_uvs), str(out), BakeSettings.fixed(resolution=32, samples=64, bands=5,
                                                                       precision="float", jobs=2))
        assert not any(m.uv_generated for m in result.meshes)
        baked[scale] = {p: t0.data for p, (t0, _) in all_textures(out).items()}
    for scale in (1e-3, 1e4):
        for prim, data in baked[1.0].items():
            assert np.abs(data).sum(-1).astype(bool).sum() > 300, prim
            assert np.abs(baked[scale][prim] - data).max() < SAME_RAYS, (scale, prim)


def test_meters_per_unit_does_not_change_the_bake(tmp_path):
    """metersPerUnit 0.01 and 1: byte-identical textures (the bake works in stage units; every
    distance tolerance is relative to the scene)."""
    digests = []
    for mpu in (0.01, 1.0):
        stage = floor_stage(tmp_path / f"m{mpu:g}.usda", 1.0, "near", meters_per_unit=mpu)
        out = tmp_path / f"b{mpu:g}" / "baked.usda"
        pipeline.bake_stage(str(stage), str(out), BakeSettings.fixed(resolution=32, samples=16, bands=3, jobs=2))
        assert Usd.Stage.Open(str(out)).GetMetadata("metersPerUnit") == mpu
        folder = record.texture_folder(out)
        digests.append({p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.exr"))})
    assert digests[0] == digests[1] and len(digests[0]) == 2


# ------------------------------------------------------------------ grazing views, roughness 0 and 1

@pytest.mark.parametrize("roughness", [0.0, 1.0])
def test_grazing_views_shade_finite_and_as_the_float64_model(roughness):
    """n·v from 1 through 1e-6 and 0 to −0.5 (interpolated normals turn away at silhouettes), the
    mirror limit (exponent 1e6, far sharper than 5 bands resolve) and the roughest lobe: the GLSL of
    TP and TPFL is finite and within 1e-5 (relative to the light's scale) of brdf.shade_reference.

    Safeguards: Schlick's n·v clipped to [0, 1] in ``glsl/material.glsl`` as in ``brdf.schlick``
    (unclipped, n·v = −0.5 gives F = 2.3 for this metal); the exponent clipped to 1e6 and the
    lobe's ratio recurrence (``sh.roughness_to_exponent``, ``sh.cosine_power_integral``).
    """
    from prtusd.render.context import GLContext
    from prtusd.shmath import brdf
    from prtusd.testing.probe import shade_points
    from prtusd.usd.material import Material

    rng = np.random.default_rng(5)
    L = np.zeros((25, 3))
    L[0], L[1:4], L[4:] = 3.0, 0.5, rng.normal(size=(21, 3)) * 0.1
    cos_nv = np.array([1.0, 0.5, 1e-3, 1e-6, 0.0, -1e-6, -1e-3, -0.5])
    views = np.stack([np.sqrt(1 - cos_nv ** 2), np.zeros_like(cos_nv), cos_nv], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (len(cos_nv), 1))
    T = np.tile(zonal.rotate_zonal(zonal.clamped_cosine_zonal(5), normals[:1])[0], (len(cos_nv), 1))
    mat = Material(path=None, diffuse_color=np.array([0.8, 0.8, 0.8]), roughness=roughness, metallic=1.0)
    want = brdf.shade_reference(L, T, normals, views, mat)
    assert np.all(np.isfinite(want))
    scale = np.abs(L).sum()
    with GLContext() as gl:
        for method in GLOSSY:
            got = shade_points(gl, L, T, normals, views, mat, method=method, lobe="phong")["lo"]
            assert np.all(np.isfinite(got)), method
            assert np.abs(got - want).max() < 1e-5 * scale, method


def test_grazing_camera_frames_are_finite(tmp_path):
    """A camera 1e-4 above the floor looking along it (n·v → 0 over the whole floor), mirror and
    Lambertian-rough materials: finite frames with every method."""
    out = {}
    for roughness in (0.0, 1.0):
        b = stagegen.StageBuilder(tmp_path / f"g{roughness:g}.usda")
        m = b.material("M", diffuse_color=(0.7, 0.7, 0.7), roughness=roughness, metallic=1.0)
        b.mesh("Floor", meshes.plane(2.0), material=m)
        b.mesh("Box", meshes.box(0.2), material=m, translate=(0.0, 0.2, -1.0))
        b.dome(intensity=1.0)
        b.camera(eye=(0.0, 1e-4, 1.9), target=(0.0, 1e-4, -2.0), clipping_range=(1e-3, 100.0))
        stage = b.save()
        baked = tmp_path / f"b{roughness:g}" / "baked.usda"
        pipeline.bake_stage(str(stage), str(baked), BakeSettings.fixed(resolution=32, samples=16, bands=5, jobs=2))
        for method in ["diffuse"] + GLOSSY:
            frame = render_frame(baked, method, width=64, height=32)
            assert np.all(np.isfinite(frame)), (roughness, method)
            out[roughness, method] = frame
    assert all((f[..., 3] > 0).any() for f in out.values())        # the floor is in view


# ------------------------------------------------------------------ degenerate geometry

def degenerate_stage(path):
    """A floor and the geometry that breaks naive code: one mesh with a quad, a quad sharing a
    duplicated point (with zero-length authored normals), a 1e-6-high sliver, a collinear triangle
    and a triangle repeating a vertex; a closed box whose authored normals point inward; a box
    declared ``leftHanded`` (inside out)."""
    b = stagegen.StageBuilder(path)
    m = b.material("M")
    b.mesh("Floor", meshes.plane(2.0), material=m)
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                    [1, 0, 0], [2, 0, 0], [2, 1, 0],
                    [3, 0, 0], [4, 0, 0], [3.5, 1e-6, 0],
                    [5, 0, 0], [6, 0, 0], [7, 0, 0]], float) + [0.0, 0.5, 0.0]
    fvi = [0, 1, 2, 3, 4, 5, 6, 2, 7, 8, 9, 10, 11, 12, 0, 0, 1]
    normals = np.tile([0.0, 0.0, 1.0], (len(fvi), 1))
    normals[4:8] = 0.0                                             # zero-length authored normals
    b.mesh("Junk", MeshData(pts, np.array([4, 4, 3, 3, 3]), np.array(fvi), normals=normals,
                            normals_interpolation="faceVarying"), material=m)
    box = meshes.box(0.3)
    quads = np.asarray(box.face_vertex_indices).reshape(-1, 4)
    centres = np.asarray(box.points)[quads].mean(1)
    inward = np.repeat(-centres / np.linalg.norm(centres, axis=1, keepdims=True), 4, axis=0)
    b.mesh("Inverted", replace(box, normals=inward, normals_interpolation="faceVarying"), material=m,
           translate=(-1.0, 0.3, 0.0))
    b.mesh("LeftHanded", meshes.box(0.2), material=m, translate=(1.0, 0.2, -1.0), orientation="leftHanded")
    b.dome(intensity=1.0)
    return b.save()


def collapse_uvs(uv_layer: Path, prim: str, corners: slice, to=(0.25, 0.25)) -> None:
    """Give some corners of ``prim``'s authored transfer UVs one point: a UV chart of zero area."""
    layer = Sdf.Layer.FindOrOpen(str(uv_layer))
    attr = layer.GetAttributeAtPath(f"{prim}.primvars:{bake.UV_PRIMVAR}")
    uv = np.array(attr.default, dtype=np.float32)
    uv[corners] = to
    attr.default = Vt.Vec2fArray.FromNumpy(uv)
    layer.Save()


def test_degenerate_geometry_bakes_and_renders_without_nan(tmp_path):
    """Slivers, zero-area faces, duplicate points, inverted normals, an inside-out box and a UV chart
    of zero area: every texel of T0 and T1 is finite, frames are finite, the skipped faces are
    warned about. Inside-out boxes shoot their rays into themselves: T = 0 there (fully occluded).

    Safeguard: zero-length normals replaced by the face normal (``scene._unit``'s fallback; without
    it the glossy frames are NaN). Zero-area faces (dropped by ``scene.finish_mesh``) and triangles
    of zero UV area (skipped by ``gbuffer.nondegenerate``) are layered: with either or both checks
    removed the G-buffer's NaN-safe coverage tests still leave every texel finite.
    """
    src = degenerate_stage(tmp_path / "degenerate.usda")
    uv_layer = tmp_path / "uv.usda"
    report = RecordingReporter()
    uvlayer.uv_layer(str(src), str(uv_layer), resolution=32, report=report)
    collapse_uvs(uv_layer, "/World/Junk", slice(4, 8))          # the quad sharing the duplicated point
    out = tmp_path / "baked" / "degenerate.usda"
    result = pipeline.bake_stage(str(uv_layer), str(out), BakeSettings.fixed(resolution=32, samples=16, bands=3,
                                                                   bounces=1, jobs=2), report=report)
    assert not any(m.uv_generated for m in result.meshes)
    assert "2 zero-area face(s) of mesh /World/Junk skipped." in report.warnings
    baked = all_textures(out)
    assert set(baked) == {"/World/Floor", "/World/Junk", "/World/Inverted", "/World/LeftHanded"}
    for prim, (t0, t1) in baked.items():
        assert np.all(np.isfinite(t0.data)) and np.all(np.isfinite(t1.data)), prim
    assert np.abs(baked["/World/Junk"][0].data).sum(-1).astype(bool).sum() > 50
    for prim in ("/World/Inverted", "/World/LeftHanded"):
        assert np.all(baked[prim][0].data == 0.0), prim
    for method in ["diffuse"] + GLOSSY:
        assert np.all(np.isfinite(render_frame(out, method, width=48))), method


def test_triangles_without_uv_area_are_warned_about(tmp_path):
    """Triangles whose transfer UVs have no area get no texels of their own (they show whatever
    texel their collapsed UV lands on): that data is skipped, so it should be said."""
    src = degenerate_stage(tmp_path / "degenerate.usda")
    uv_layer = tmp_path / "uv.usda"
    uvlayer.uv_layer(str(src), str(uv_layer), resolution=32)
    collapse_uvs(uv_layer, "/World/Junk", slice(4, 8))
    report = RecordingReporter()
    pipeline.bake_stage(str(uv_layer), str(tmp_path / "b" / "out.usda"), BakeSettings.fixed(resolution=32, samples=4,
                                                                                  bands=2), report=report)
    assert any("/World/Junk" in w and "UV" in w for w in report.warnings), report.warnings


# ------------------------------------------------------------------ reproducibility

def test_bake_records_its_settings_and_version_in_the_layer(tmp_path):
    """``prt:bake:settings`` (canonical JSON of what changes a texture) and ``prt:bake:version`` are
    authored on every baked prim; identical bytes for the same seed and settings are
    tests/test_bake.py::test_same_seed_same_bytes_whatever_the_jobs."""
    stage = floor_stage(tmp_path / "s.usda", 1.0, "near")
    settings = BakeSettings.fixed(resolution=32, samples=8, bands=3, seed=7, jobs=2)
    out = tmp_path / "b" / "baked.usda"
    pipeline.bake_stage(str(stage), str(out), settings)
    layer = Sdf.Layer.FindOrOpen(str(out))
    for prim in ("/World/Floor", "/World/Sphere"):
        spec = layer.GetPrimAtPath(prim)
        recorded = spec.attributes["prt:bake:settings"].default
        assert json.loads(recorded) == settings.hashed()
        assert recorded == json.dumps(settings.hashed(), sort_keys=True, separators=(",", ":"))
        assert spec.attributes["prt:bake:version"].default == prtusd.__version__
        assert spec.attributes["prt:bake:seed"].default == 7
