"""Transfer in the prim's own frame: the renderer rotates the light into each prim (prtusd/render/primlight.py).

- An object-frame bake of a rotated prim (its textures ``D(Rᵀ)·T``) renders
  the frame of the equivalent world-frame bake (``T``), for every method and
  both shadings: the per-prim light ``D(Rᵀ)·L``, the lobe at ``Rᵀr`` and the
  TPFL matrix of the rotated light undo the rotation exactly (the triple
  product is rotation-invariant), up to float32 rounding.
- A transfer dark toward the prim's local −X turns with the prim: rotating
  it 90° about Y under a sun puts the sun behind the dark side.
- A camera move computes no rotation; a prim rotation recomputes that
  prim's block only; the batched rotation equals ``rotation_matrix``.
- A mirrored object-frame prim that is stale is said once.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom

from prtusd.render import sceneindex
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.render.glossy import tpfl_block_bytes
from prtusd.render.gpu import light_block_bytes
from prtusd.render.primlight import PrimLightTable, lights_in_frames, rotation_key
from prtusd.shmath import sh, shrotation
from prtusd.shmath.zonal import clamped_cosine_zonal, rotate_zonal
from prtusd.testing import meshes, synthetic
from prtusd.testing import stages as stagegen
from prtusd.usd.xform import prim_frame

pytestmark = pytest.mark.usefixtures("no_gl_error")

BANDS = 4
SUN = np.array([1.0, 0.3, 1.0]) / np.linalg.norm([1.0, 0.3, 1.0])
BALL = "/World/Ball"
Q_XYZ = (20.0, 65.0, -30.0)          # the rotation of the equivalence test (degrees, rotateXYZ)


def _stage(stage_dir, name, rotate_xyz, scale=None):
    """A glossy ball (``st`` UVs) under a sky with a sun at SUN, its rotation authored as rotateXYZ."""
    sky = meshes.write_latlong_exr(stage_dir / "sun_sky.exr",
                                   meshes.sky_image(16, 32, sun_dir=SUN, sun_radiance=40.0, sun_angle_deg=12.0))
    b = stagegen.StageBuilder(stage_dir / name)
    mat = b.material("BallMat", diffuse_color=(0.7, 0.6, 0.5), roughness=0.3, metallic=0.5)
    b.mesh("Ball", meshes.uv_sphere(0.5, segments=16, rings=8, st=True), material=mat,
           translate=(0.0, 0.0, 0.0), rotate_xyz=rotate_xyz, scale=scale)
    b.dome(texture=sky)
    b.camera(eye=(1.2, 0.5, 1.6), target=(0.0, 0.0, 0.0))
    return b.save()


def _dark_toward_minus_x(frame_of):
    """T of max(n·ω, 0) with ω blocked where the prim-frame direction Rᵀω has x < 0 (by quadrature)."""
    dirs, weights = sh.quadrature(60)
    basis = sh.eval_basis(dirs, BANDS)
    open_ = (dirs @ frame_of) [:, 0] > 0.0           # row q: (Rᵀ ω_q)ᵀ = ω_qᵀ R

    def f(positions, normals):
        cos = np.maximum(normals @ dirs.T, 0.0) * open_[None, :]
        return (cos * weights[None, :]) @ basis

    return f


def _render(path, gl, method, shading, aovs=("color",), recorder=None):
    settings = RenderSettings(width=48, height=36, method=method, shading=shading, msaa=1, bands=BANDS)
    with Renderer(path, settings, report=recorder, gl=gl) as r:
        frame = r.render(aovs=aovs)
        return frame, r.delegate.prim_lights.stats


def _rotation(path):
    stage = Usd.Stage.Open(str(path))
    m = np.array(UsdGeom.Xformable(stage.GetPrimAtPath(BALL)).ComputeLocalToWorldTransform(0)).T
    return m[:3, :3]


@pytest.fixture(scope="module")
def rotated_bakes(tmp_path_factory):
    """The ball rotated by Q, baked twice: world frame (T) and object frame (D(Rᵀ)·T), same T."""
    folder = tmp_path_factory.mktemp("frame")
    stage = _stage(folder, "rotated.usda", Q_XYZ)
    R = _rotation(stage)
    fn = _dark_toward_minus_x(R)            # an occluder fixed to the prim: anything not rotation-invariant
    world = synthetic.write_overlay(stage, folder / "world.usda", {BALL: fn}, bands=BANDS, resolution=24)
    obj = synthetic.write_overlay(stage, folder / "object.usda", {BALL: fn}, bands=BANDS, resolution=24,
                                  frame="object")
    return world, obj, R


@pytest.mark.parametrize("shading", ["fragment", "vertex"])
@pytest.mark.parametrize("method", ["diffuse", "tp", "tpfl"])
def test_object_frame_bake_renders_as_the_world_frame_bake(gl, rotated_bakes, method, shading):
    world, obj, _ = rotated_bakes
    want, _ = _render(world, gl, method, shading)
    got, stats = _render(obj, gl, method, shading)
    a, b = want.color[..., :3], got.color[..., :3]
    covered = want.color[..., 3] > 0
    assert covered.mean() > 0.2 and a[covered].max() > 0.05
    assert stats.rotations == 1                          # the object-frame prim's light was rotated
    # float32 rounding of the rotated light, texture and lobe: ~1e-6 of the peak
    assert np.abs(a - b).max() <= 2e-5 * a.max(), np.abs(a - b).max() / a.max()



@pytest.mark.parametrize("shading", ["fragment", "vertex"])
def test_object_frame_interreflection_renders_as_the_world_frame_one(gl, tmp_path, shading):
    """T1 in the prim's frame (D(Rᵀ) per channel): the bounce's glossy term Σ T1_i ρ_i at Rᵀr is the same."""
    stage = _stage(tmp_path, "t1.usda", Q_XYZ)
    R = _rotation(stage)
    fn, t1 = _dark_toward_minus_x(R), {BALL: synthetic.constant_indirect((0.3, 0.5, 0.2), BANDS)}
    frames = {}
    for frame in ("world", "object"):
        baked = synthetic.write_overlay(stage, tmp_path / f"t1_{frame}.usda", {BALL: fn}, bands=BANDS,
                                        resolution=16, interreflections=t1, frame=frame)
        settings = RenderSettings(width=48, height=36, method="tp", shading=shading, msaa=1, bands=BANDS, bounces=1)
        with Renderer(baked, settings, gl=gl) as r:
            frames[frame] = r.render(aovs=("color",)).color[..., :3]
    a, b = frames["world"], frames["object"]
    assert a.max() > 0.05
    assert np.abs(a - b).max() <= 2e-5 * a.max(), np.abs(a - b).max() / a.max()


def test_the_object_frame_read_as_world_is_wrong(gl, rotated_bakes, monkeypatch):
    """The equivalence above can fail: ignoring the record's frame moves pixels by far more than rounding."""
    world, obj, _ = rotated_bakes
    want, _ = _render(world, gl, "tp", "fragment")
    monkeypatch.setattr(sceneindex, "record_frame", lambda record: "world")
    wrong, stats = _render(obj, gl, "tp", "fragment")
    assert stats.rotations == 0
    a = want.color[..., :3]
    assert np.abs(wrong.color[..., :3] - a).max() > 0.05 * a.max()


def test_the_dark_side_turns_with_the_prim(gl, stage_dir):
    """Baked unrotated (object frame = world), then rotated 90° about Y: the sun goes behind the dark side."""
    stage = _stage(stage_dir, "ball.usda", (0.0, 0.0, 0.0))
    baked = synthetic.write_overlay(stage, stage_dir / "ball_baked.usda", {BALL: _dark_toward_minus_x(np.eye(3))},
                                    bands=BANDS, resolution=24, frame="object")
    before, _ = _render(baked, gl, "diffuse", "fragment", aovs=("color", "normal"))
    src = Usd.Stage.Open(str(stage))
    op = [o for o in UsdGeom.Xformable(src.GetPrimAtPath(BALL)).GetOrderedXformOps()
          if o.GetOpType() == UsdGeom.XformOp.TypeRotateXYZ][0]
    op.Set(Gf.Vec3f(0.0, 90.0, 0.0))
    src.GetRootLayer().Save()
    after, _ = _render(baked, gl, "diffuse", "fragment", aovs=("color", "normal"))
    facing = (before.aovs["normal"] @ SUN > 0.6) & (before.color[..., 3] > 0)
    assert facing.sum() > 20
    lum = lambda f: f.color[..., :3].mean(axis=-1)   # noqa: E731
    # Before: local +X (open) faces the sun. After: Rᵀ·SUN has x < 0, the sun is behind the dark side.
    assert (meshes.rot_y(90).T @ SUN)[0] < 0
    assert lum(after)[facing].mean() < 0.5 * lum(before)[facing].mean()
    assert before.stale_prims == [] and after.stale_prims == []     # turning a prim keeps its bake fresh


def test_batched_light_rotation_is_the_rotation_matrix():
    rng = np.random.default_rng(3)
    light = rng.normal(size=(25, 3))
    q, _ = np.linalg.qr(rng.normal(size=(6, 3, 3)))
    q *= np.sign(np.linalg.det(q))[:, None, None]
    to_prim = np.concatenate([q, np.eye(3)[None]])
    got = lights_in_frames(light, to_prim)
    for i, r in enumerate(to_prim):
        # L'(ω) = L(R ω) with R = to_primᵀ: D(Rᵀ) L = rotation_matrix(to_prim) L
        np.testing.assert_allclose(got[i], sh.rotation_matrix(r, 5) @ light, atol=1e-12)
    assert np.array_equal(got[-1], light)                # identity: the light bit for bit
    # a lobe about d in the world is the same lobe about Rᵀ d in the prim's frame
    d = np.array([0.3, -0.4, 0.866])
    d /= np.linalg.norm(d)
    zonal = clamped_cosine_zonal(5)
    world = rotate_zonal(zonal, d[None])[0]
    np.testing.assert_allclose(lights_in_frames(world, q[:1])[0], rotate_zonal(zonal, (q[0] @ d)[None])[0],
                               atol=1e-12)


@pytest.mark.parametrize("count", [3, 40])      # the quadrature below 32 rotations, the recurrence from it
def test_band_recurrence_is_the_quadrature_rotation(count):
    q, _ = np.linalg.qr(np.random.default_rng(count).normal(size=(count, 3, 3)))
    q *= np.sign(np.linalg.det(q))[:, None, None]
    blocks = shrotation.band_rotation_matrices(q, 7)
    light = np.random.default_rng(1).normal(size=(49, 3))
    rotated = shrotation.rotate_coefficients(light, q)
    for i in range(count):
        d = sh.rotation_matrix(q[i], 7)
        for l, block in enumerate(blocks):
            np.testing.assert_allclose(block[i], d[l * l:(l + 1) ** 2, l * l:(l + 1) ** 2], atol=1e-12)
        np.testing.assert_allclose(rotated[i], d @ light, atol=1e-12)


def test_only_changed_rotations_are_recomputed(gl, rotated_bakes):
    _, obj, _ = rotated_bakes
    settings = RenderSettings(width=32, height=24, method="tpfl", msaa=1, bands=BANDS)
    stage = Usd.Stage.Open(str(obj))
    with Renderer(stage, settings, gl=gl) as r:
        r.render(aovs=("color",))
        stats = r.delegate.prim_lights.stats
        assert (stats.rotations, stats.tpfl_matrices) == (1, 1)
        cam = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Camera"))
        cam.AddTranslateOp(opSuffix="nudge").Set(Gf.Vec3d(0.05, 0.0, 0.0))
        r.render(aovs=("color",))
        assert (stats.rotations, stats.tpfl_matrices) == (1, 1)          # a camera move: nothing
        ball = UsdGeom.Xformable(stage.GetPrimAtPath(BALL))
        op = [o for o in ball.GetOrderedXformOps() if o.GetOpType() == UsdGeom.XformOp.TypeRotateXYZ][0]
        op.Set(Gf.Vec3f(0.0, 10.0, 0.0))
        r.render(aovs=("color",))
        assert (stats.rotations, stats.tpfl_matrices) == (2, 2)          # the prim turned: its block
        UsdGeom.Xformable(stage.GetPrimAtPath("/World/DomeLight")).AddRotateYOp().Set(30.0)
        r.render(aovs=("color",))
        assert (stats.rotations, stats.tpfl_matrices) == (3, 3)          # the light turned: every block


@pytest.mark.parametrize("shading", ["fragment", "vertex"])
@pytest.mark.parametrize("method", ["diffuse", "tp"])
def test_the_unshadowed_fallback_in_a_rotated_frame_is_the_world_one(gl, tmp_path, monkeypatch, method, shading):
    """An analytic or unbaked prim shaded in its own frame (L' and Rᵀn, Rᵀr) gives the world-frame image."""
    stage = _stage(tmp_path, "plain.usda", Q_XYZ)
    want, stats = _render(stage, gl, method, shading)
    assert stats.rotations == 0
    monkeypatch.setattr(sceneindex, "record_frame", lambda record: "object")
    got, stats = _render(stage, gl, method, shading)
    assert stats.rotations == 1
    a = want.color[..., :3]
    assert a.max() > 0.05 and np.abs(got.color[..., :3] - a).max() <= 2e-5 * a.max()


def test_a_mirrored_object_frame_prim_is_reported_once(gl, stage_dir, recorder):
    """Baked unmirrored, mirrored since (scale x = −1): stale, and the mirroring is named, once for two frames."""
    stage = _stage(stage_dir, "mirror.usda", (0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0))
    baked = synthetic.write_overlay(stage, stage_dir / "mirror_baked.usda", {BALL: _dark_toward_minus_x(np.eye(3))},
                                    bands=BANDS, resolution=16, frame="object")
    src = Usd.Stage.Open(str(stage))
    op = [o for o in UsdGeom.Xformable(src.GetPrimAtPath(BALL)).GetOrderedXformOps()
          if o.GetOpType() == UsdGeom.XformOp.TypeScale][0]
    op.Set(Gf.Vec3f(-1.0, 1.0, 1.0))
    src.GetRootLayer().Save()
    settings = RenderSettings(width=32, height=24, method="diffuse", msaa=1, bands=BANDS)
    with Renderer(baked, settings, report=recorder, gl=gl) as r:
        frame = r.render(aovs=("color",))
        r.render(time=1.0, aovs=("color",))
    assert frame.stale_prims == [BALL]
    mirrored = [w for w in recorder.warnings if "mirror" in w]
    assert len(mirrored) == 1 and BALL in mirrored[0], recorder.warnings


@pytest.mark.parametrize("alignment", [16, 256])
def test_the_table_holds_each_prims_block_at_its_aligned_offset(gl, alignment):
    """Prim n's LightSH block (its rotated light, scale and Rᵀ) at n·stride; TPFL's per distinct rotation."""
    rng = np.random.default_rng(5)
    light = rng.normal(size=(9, 3))
    q, _ = np.linalg.qr(rng.normal(size=(2, 3, 3)))
    q *= np.sign(np.linalg.det(q))[:, None, None]
    to_prim = np.stack([q[0], np.eye(3), q[1], q[0]])          # prims 0 and 3 share a rotation
    table = PrimLightTable(gl.ctx, 3, tpfl=True, alignment=alignment)
    try:
        table.update(light, (2.0, 1.0, 0.5), to_prim, light_version=1)
        data = table.buffer.read()
        assert table.stride % alignment == 0 and table.stride >= table.size
        for i, r in enumerate(to_prim):
            want = light_block_bytes(sh.rotation_matrix(r, 3) @ light, (2.0, 1.0, 0.5), r)
            got = np.frombuffer(data[i * table.stride:i * table.stride + table.size], np.float32)
            np.testing.assert_allclose(got, np.frombuffer(want, np.float32), atol=1e-6)
        assert table.tpfl_slot[0] == table.tpfl_slot[3] and len(set(table.tpfl_slot)) == 3
        mats = table.tpfl_buffer.read()
        for i, r in enumerate(to_prim):
            off = table.tpfl_slot[i] * table.tpfl_stride
            got = np.frombuffer(mats[off:off + table.tpfl_size], np.float32)
            want = np.frombuffer(tpfl_block_bytes(sh.rotation_matrix(r, 3) @ light), np.float32)
            np.testing.assert_allclose(got, want, atol=1e-5)
        # one prim turns: its block alone is written, one new TPFL matrix
        writes, mats_before = table.stats.block_writes, table.stats.tpfl_matrices
        to_prim[1] = q[1]
        table.update(light, (2.0, 1.0, 0.5), to_prim, light_version=1)
        assert table.stats.block_writes == writes + 1 and table.stats.tpfl_matrices == mats_before
        assert table.tpfl_slot[1] == table.tpfl_slot[2]
    finally:
        table.release()


def test_equal_orientations_share_a_rotation_key_despite_rounding():
    """Prims with one orientation under different uniform scales (their R carries float rounding) share
    one rotated light and one TPFL matrix; a turn of 1e-4 rad does not."""
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    keys = {rotation_key(prim_frame(q * s)[0].T) for s in rng.uniform(0.1, 10.0, 1000)}
    assert len(keys) == 1
    c, s = np.cos(1e-4), np.sin(1e-4)
    turned = q @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert rotation_key(prim_frame(turned)[0].T) not in keys
