"""The renderer against closed forms: albedo·L, orientation, rotations, Z-up, shadows, AOVs.

Stages come from prtusd.testing.stages; "baked" stages from
prtusd.testing.synthetic, whose transfer textures are closed forms (the
unshadowed clamped cosine) or a quadrature of an exact ray–sphere
visibility, so these tests do not depend on the bake. Every GL test runs
in one headless EGL context and asserts GL records no error.

Tolerances
----------
- FLOAT32: the shading is float32 arithmetic on O(1) values over ≤ 25 terms
  (rounding ≲ 25·6e-8 relative), plus the SH projection of the dome in
  float64: 1e-5 relative bounds it with room.
- HALF: RGBA16F transfer textures round each coefficient to 2^-11 relative.
- Shadow values: see test_fragment_keeps_the_shadow_vertex_loses_it.
"""

from __future__ import annotations

import numpy as np
import pytest

from prtusd.core.errors import PrtError
from prtusd.render.context import GLContext
from prtusd.render.engine import Renderer, RenderSettings
from prtusd.shmath import sh
from prtusd.testing import meshes, synthetic
from prtusd.testing import stages as stagegen

FLOAT32 = 1e-5
HALF = 2.0 ** -11 * 4   # a few coefficients' rounding add up


pytestmark = pytest.mark.usefixtures("no_gl_error")


def render(stage, gl, time=None, report=None, **kw):
    """(frame, {path: prim id}) of one frame."""
    with Renderer(stage, RenderSettings(**kw), report, gl=gl) as r:
        frame = r.render(time)
        ids = {m.path: m.prim_id for m in r.index.current.meshes}
    return frame, ids


def interior(frame, prim_id):
    """Pixels fully covered by ``prim_id`` (all samples: alpha 1)."""
    return (frame.aovs["primId"][..., 0] == prim_id) & (frame.color[..., 3] == 1.0)


# ------------------------------------------------------------------ closed forms

@pytest.mark.parametrize("baked", [True, False], ids=["unshadowed-texture", "unbaked-fallback"])
@pytest.mark.parametrize("precision", ["float", "half"])
def test_unoccluded_plane_renders_albedo_times_radiance(gl, stage_dir, sphere_over_plane, recorder, baked,
                                                        precision):
    L = np.array([0.7, 1.1, 1.6])
    albedo = np.array([0.5, 0.6, 0.3])
    stage = sphere_over_plane(radiance=L.tolist(), floor_color=albedo.tolist())
    if baked:
        stage = synthetic.write_overlay(stage, stage_dir / "baked.usda", {"/World/Floor": synthetic.unshadowed(5)},
                                        bands=5, resolution=16)
    frame, ids = render(stage, gl, report=recorder, width=96, texture_precision=precision)
    floor = interior(frame, ids["/World/Floor"])
    assert floor.sum() > 500
    rgb = frame.color[floor][:, :3]
    tol = FLOAT32 + (HALF if baked and precision == "half" else 0.0)
    np.testing.assert_allclose(rgb, np.broadcast_to(albedo * L, rgb.shape), rtol=tol)
    fallback = [w for w in recorder.warnings if "unshadowed SH irradiance" in w]
    assert fallback and "/World/Sphere" in fallback[0]
    assert ("/World/Floor" in fallback[0]) == (not baked)


def test_texture_orientation(gl, stage_dir, sphere_over_plane):
    """A texture with a different T0 per quadrant shows each quadrant where st says it is.

    The plane's st is (0, 0) at world (−s, 0, +s) and t grows toward −z
    (stagegen.plane), and USD's st (0, 0) is the image's lower-left: so the
    image's top-left quadrant (rows 0…R/2) belongs to u < ½, v > ½, i.e. the
    far-left quarter of the floor seen from the camera on +z.
    """
    half = 2.0
    stage = sphere_over_plane(half_size=half, radiance=1.0, floor_color=(1.0, 1.0, 1.0))
    level = {(0, 0): 0.2, (1, 0): 0.4, (0, 1): 0.6, (1, 1): 0.8}   # (u > ½, v > ½) → Lo

    def quadrants(positions, normals):
        u = (positions[:, 0] + half) / (2 * half)
        v = (half - positions[:, 2]) / (2 * half)
        lo = np.array([level[(int(a > 0.5), int(b > 0.5))] for a, b in zip(u, v)])
        t = np.zeros((len(lo), 25))
        t[:, 0] = lo * np.pi / (np.sqrt(4 * np.pi))   # Lo = √(4π)·T0 / π under radiance 1
        return t

    # Check the function's own orientation on the texture it writes: image row 0 is v ≈ 1.
    baked = synthetic.write_overlay(stage, stage_dir / "q.usda", {"/World/Floor": quadrants}, bands=5,
                                    resolution=32)
    from prtusd.store.textures import read_sh_texture

    tex = read_sh_texture(next((stage_dir / "q.textures").glob("*.exr"))).data[..., 0] * 2 / np.sqrt(np.pi)
    np.testing.assert_allclose([tex[0, 0], tex[0, -1], tex[-1, 0], tex[-1, -1]], [0.6, 0.8, 0.2, 0.4], rtol=1e-6)

    frame, ids = render(baked, gl, width=160)
    for (qu, qv), want in level.items():
        x = -half + half * (0.5 + qu)           # quadrant centre in world space
        z = half - half * (0.5 + qv)
        px, py = frame.view.project(np.array([[x, 0.0, z]]))[0]
        got = frame.color[int(py), int(px), :3]
        np.testing.assert_allclose(got, want, rtol=FLOAT32, err_msg=f"quadrant u>{qu} v>{qv}")


def test_fragment_keeps_the_shadow_vertex_loses_it(gl, stage_dir, sphere_over_plane):
    """The paper's Figure 2 on a 2-triangle floor under a constant dome.

    Directly below a sphere of radius r whose centre is d above the floor the
    sphere hides (r/d)² of the cosine-weighted hemisphere, so Lo = ρ·L·(1 −
    (r/d)²) = 0.75·ρ·L for r = 0.5, d = 1. The synthetic texture integrates the
    exact visibility with a product quadrature of order 100 (node spacing
    ≈ 1.8°, the cap's edge discretized to ~1 % of its cosine weight), so 2 %
    holds the fragment value. The floor's 4 corners are 2√2 from the sphere's
    axis: nearly unoccluded, so per-vertex shading interpolates ≈ ρ·L there.
    """
    r, d, albedo = 0.5, 1.0, 0.8
    stage = sphere_over_plane(radius=r, height=d, radiance=1.0, floor_color=(albedo,) * 3)
    transfer = synthetic.sphere_occluded([0.0, d, 0.0], r, bands=5, order=100)
    baked = synthetic.write_overlay(stage, stage_dir / "shadow.usda", {"/World/Floor": transfer}, bands=5,
                                    resolution=48)
    fragment, ids = render(baked, gl, width=160)
    vertex, _ = render(baked, gl, width=160, shading="vertex")
    px, py = (int(c) for c in fragment.view.project(np.array([[0.0, 0.0, 0.0]]))[0])
    assert fragment.aovs["primId"][py, px, 0] == ids["/World/Floor"]
    expected = albedo * (1 - synthetic.sphere_cap_fraction(d, r))
    np.testing.assert_allclose(fragment.color[py, px, :3], expected, rtol=0.02)
    assert vertex.color[py, px, :3].min() > 0.97 * albedo
    floor = interior(fragment, ids["/World/Floor"])
    from prtusd.tools import metrics

    err = metrics.relative_rmse(vertex.color[floor][:, None, :3], fragment.color[floor][:, None, :3])
    assert err > 0.03, f"vertex shading should be measurably worse on the floor, got {err:.4f}"


def test_dome_rotation_rotates_the_light_coefficients(gl, stage_builder, sky_exr):
    """A DomeLight rotated by R gives L' = D(R)·L (sh.rotation_matrix), exactly for a 90° turn about its pole."""
    from prtusd.shmath.lighting import light_coefficients
    from prtusd.usd.stage import read_scene

    scenes = []
    for angle in (0.0, 90.0):
        b = stage_builder(f"dome{int(angle)}.usda")
        b.mesh("Floor", meshes.plane(1.0))
        b.dome(texture=sky_exr, rotate_xyz=(0.0, angle, 0.0))
        scenes.append(read_scene(b.save()))
    base = light_coefficients(scenes[0].dome, 5)
    turned = light_coefficients(scenes[1].dome, 5)
    R = scenes[1].dome.to_world @ scenes[0].dome.to_world.T
    np.testing.assert_allclose(turned, sh.rotation_matrix(R, 5) @ base, atol=1e-9 * np.abs(base).max())
    assert np.abs(turned - base).max() > 0.05 * np.abs(base).max()   # the turn is visible in L


def _world(builder, angle: float, sky_exr, camera: bool = True):
    """Sphere over plane with every prim (dome and camera too) turned by ``angle`` about +Y."""
    c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    m = np.eye(4)
    m[:3, :3] = R
    sphere = np.eye(4)
    sphere[:3, :3] = R
    sphere[:3, 3] = R @ [0.3, 1.0, 0.0]
    builder.mesh("Floor", meshes.plane(2.0), transform=m, material=builder.material("F", diffuse_color=(0.8,) * 3))
    builder.mesh("Sphere", meshes.uv_sphere(0.5), transform=sphere,
                 material=builder.material("S", diffuse_color=(0.7, 0.5, 0.3)))
    builder.dome(texture=sky_exr, rotate_xyz=(0.0, angle, 0.0))
    if camera:
        builder.camera(eye=R @ [0.0, 2.5, 4.5], target=R @ [0.0, 0.5, 0.0])
    return builder.save()


def test_turning_the_whole_world_leaves_the_image_and_turning_the_dome_changes_it(gl, stage_builder, sky_exr):
    base, _ = render(_world(stage_builder("w0.usda"), 0.0, sky_exr), gl, width=128)
    turned, _ = render(_world(stage_builder("w1.usda"), 90.0, sky_exr), gl, width=128)
    # Rotated float32 vertices move silhouettes by < 1e-6 px: only edge pixels may differ, slightly.
    diff = np.abs(turned.color[..., :3] - base.color[..., :3])
    assert np.mean(diff) < 1e-4 and np.percentile(diff, 99) < 1e-3
    b = stage_builder("dome_only.usda")
    b.mesh("Floor", meshes.plane(2.0), material=b.material("F", diffuse_color=(0.8,) * 3))
    b.mesh("Sphere", meshes.uv_sphere(0.5), translate=(0.3, 1.0, 0.0),
           material=b.material("S", diffuse_color=(0.7, 0.5, 0.3)))
    b.dome(texture=sky_exr, rotate_xyz=(0.0, 90.0, 0.0))
    b.camera(eye=[0.0, 2.5, 4.5], target=[0.0, 0.5, 0.0])
    dome_only, _ = render(b.save(), gl, width=128)
    # Ten times the invariance bound above: the sky's sun moved by 90°.
    assert np.abs(dome_only.color[..., :3] - base.color[..., :3]).mean() > 1e-3


def test_zup_stage_renders_like_its_yup_twin(gl, stage_dir, sky_exr):
    frames = []
    for up in ("Y", "Z"):
        path = stagegen.sphere_over_plane(stage_dir / f"twin_{up}.usda", up_axis=up, environment=sky_exr)
        frames.append(render(path, gl, width=128)[0])
    y, z = frames
    diff = np.abs(y.color - z.color)
    assert np.mean(diff) < 1e-4 and np.percentile(diff, 99) < 1e-3
    np.testing.assert_array_equal(y.aovs["primId"][y.color[..., 3] == 1], z.aovs["primId"][y.color[..., 3] == 1])


# ------------------------------------------------------------------ AOVs, camera, multisampling

def test_aovs_depth_normal_prim(gl, sphere_over_plane):
    # msaa 1: the one sample sits at the pixel centre (with 4 samples the depth AOV is the nearest sample's).
    frame, ids = render(sphere_over_plane(), gl, width=96, msaa=1)
    floor = interior(frame, ids["/World/Floor"])
    np.testing.assert_allclose(frame.aovs["normal"][floor], np.broadcast_to([0, 1, 0], (floor.sum(), 3)), atol=1e-3)
    assert set(np.unique(frame.aovs["primId"])) == {-1, ids["/World/Floor"], ids["/World/Sphere"]}
    background = frame.aovs["primId"][..., 0] == -1
    assert np.all(np.isinf(frame.aovs["depth"][background])) and np.all(frame.color[background, 3] == 0)
    # Eye depth of a floor pixel: intersect the pixel-centre ray with y = 0.
    ys, xs = np.nonzero(floor)
    i = len(ys) // 2
    view = frame.view
    ndc = np.array([(xs[i] + 0.5) / view.width * 2 - 1, 1 - (ys[i] + 0.5) / view.height * 2])
    inv = np.linalg.inv(view.view_proj)
    near, far = (inv @ [*ndc, z, 1.0] for z in (-1.0, 1.0))
    near, far = near[:3] / near[3], far[:3] / far[3]
    hit = near + (far - near) * (near[1] / (near[1] - far[1]))
    want = -(view.view @ [*hit, 1.0])[2]
    # DEPTH24 quantizes the window depth by 2^-24; at these clipping planes (0.05, 1000) that is < 1e-3 of depth.
    np.testing.assert_allclose(frame.aovs["depth"][ys[i], xs[i], 0], want, rtol=1e-3)


def test_msaa_box_filter_gives_fractional_coverage_and_msaa_1_turns_it_off(gl, sphere_over_plane):
    stage = sphere_over_plane()
    on, _ = render(stage, gl, width=96, msaa=4)
    off, _ = render(stage, gl, width=96, msaa=1)
    assert set(np.unique(off.color[..., 3])) <= {0.0, 1.0}
    assert set(np.unique(on.color[..., 3])) <= {0.0, 0.25, 0.5, 0.75, 1.0}
    assert np.any((on.color[..., 3] > 0) & (on.color[..., 3] < 1))


def test_msaa_above_the_context_maximum_is_refused(gl, sphere_over_plane):
    with pytest.raises(PrtError, match=f"more than this OpenGL context offers \\({gl.max_samples} samples"):
        render(sphere_over_plane(), gl, width=32, msaa=gl.max_samples * 2)


def test_bounce_without_interreflection_textures_is_reported_and_adds_nothing(gl, sphere_over_plane, recorder):
    """--bounces 1 on a stage without T1 renders (tests/test_bounce.py covers T1 itself): every mesh is
    reported as getting no indirect light, and the frame is the 0-bounce frame exactly."""
    stage = sphere_over_plane()
    one, _ = render(stage, gl, report=recorder, width=32, bounces=1)
    zero, _ = render(stage, gl, width=32, bounces=0)
    assert one.unbounced_prims == ["/World/Floor", "/World/Sphere"] and zero.unbounced_prims == []
    assert any("no inter-reflection texture" in w and "/World/Floor, /World/Sphere" in w for w in recorder.warnings)
    np.testing.assert_array_equal(one.color, zero.color)
    with pytest.raises(PrtError, match="--bounces must be 0 or 1"):
        render(stage, gl, width=32, bounces=2)


def test_camera_choice(gl, stage_builder):
    b = stage_builder("cams.usda")
    b.mesh("Floor", meshes.plane(1.0))
    b.camera("Side", eye=[4.0, 1.0, 0.0], target=[0.0, 0.0, 0.0], primary=False)
    b.camera("Front", eye=[0.0, 1.0, 4.0], target=[0.0, 0.0, 0.0], primary=True)
    path = b.save()
    assert render(path, gl, width=32)[0].camera == "/World/Front"
    assert render(path, gl, width=32, camera="/World/Side")[0].camera == "/World/Side"
    with pytest.raises(PrtError, match="/World/Nope is not a camera"):
        render(path, gl, width=32, camera="/World/Nope")


@pytest.mark.parametrize("up", ["Y", "Z"])
def test_framing_camera_sees_every_mesh(gl, stage_dir, up):
    path = stagegen.sphere_over_plane(stage_dir / f"nocam_{up}.usda", up_axis=up, camera=False)
    frame, ids = render(path, gl, width=120, height=80)
    assert frame.camera == "<framing>" and frame.color.shape[:2] == (80, 120)
    assert set(ids.values()) <= set(np.unique(frame.aovs["primId"]))
    alpha = frame.color[..., 3]
    assert alpha[0].max() == 0 and alpha[-1].max() == 0 and alpha[:, 0].max() == 0 and alpha[:, -1].max() == 0


def test_width_alone_gives_height_from_the_aperture(gl, stage_builder):
    b = stage_builder("aspect.usda")
    b.mesh("Floor", meshes.plane(1.0))
    b.camera(eye=[0.0, 1.0, 4.0], target=[0.0, 0.0, 0.0], aperture=(36.0, 24.0))
    assert render(b.save(), gl, width=90)[0].color.shape[:2] == (60, 90)


# ------------------------------------------------------------------ change tracking, time, determinism

def test_only_dirty_prims_resync(gl, sphere_over_plane):
    from pxr import Gf, UsdLux

    from prtusd.usd.stage import open_stage

    stage = open_stage(sphere_over_plane(radiance=1.0))
    with Renderer(stage, RenderSettings(width=48), gl=gl) as r:
        first = r.render()
        stats = r.delegate.stats
        assert (stats.mesh_uploads, stats.light_projections) == (2, 1)
        r.render()                                              # nothing changed: no work
        assert (stats.mesh_uploads, stats.light_projections) == (2, 1)
        UsdLux.DomeLight(stage.GetPrimAtPath("/World/DomeLight")).GetIntensityAttr().Set(2.0)
        brighter = r.render()
        assert (stats.mesh_uploads, stats.light_projections) == (2, 2)
        covered = first.color[..., 3] == 1
        np.testing.assert_allclose(brighter.color[covered][:, :3], 2 * first.color[covered][:, :3], rtol=FLOAT32)
        stage.GetPrimAtPath("/World/Sphere").GetAttribute("xformOp:translate").Set(Gf.Vec3d(0.0, 1.5, 0.0))
        r.render()
        assert (stats.mesh_uploads, stats.light_projections) == (3, 2)


def test_animated_dome_reprojects_per_frame_and_uploads_geometry_once(gl, stage_builder, sky_exr):
    from pxr import UsdGeom

    b = stage_builder("anim.usda")
    b.mesh("Floor", meshes.plane(1.0))
    b.mesh("Sphere", meshes.uv_sphere(0.4), translate=(0.0, 0.6, 0.0))
    dome = b.dome(texture=sky_exr)
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath(dome)).AddRotateYOp()
    op.Set(0.0, 1.0)
    op.Set(180.0, 2.0)
    b.camera(eye=[0.0, 1.0, 3.0], target=[0.0, 0.3, 0.0])
    with Renderer(b.save(), RenderSettings(width=48), gl=gl) as r:
        a = r.render(1.0)
        c = r.render(2.0)
        again = r.render(1.0)
        assert r.delegate.stats.mesh_uploads == 2
        assert r.delegate.stats.light_projections == 3
    assert np.abs(a.color - c.color).max() > 1e-2
    np.testing.assert_array_equal(a.color, again.color)


def test_frames_are_deterministic(gl, tmp_path, sphere_over_plane):
    from prtusd.render.engine import render_to_files

    stage = sphere_over_plane()
    one = render_to_files(stage, tmp_path / "a.####.png", RenderSettings(width=64, frames=(1, 2, 1)), gl=gl)
    two = render_to_files(stage, tmp_path / "b.####.exr", RenderSettings(width=64, frames=(1, 2, 1)), gl=gl)
    again = render_to_files(stage, tmp_path / "c.####.exr", RenderSettings(width=64, frames=(1, 2, 1)), gl=gl)
    assert [p.name for p in one.files] == ["a.0001.png", "a.0002.png"]
    assert [p.read_bytes() for p in two.files] == [p.read_bytes() for p in again.files]
    assert one.cameras == ["/World/Camera"] * 2             # the camera each frame looked through


def test_moved_mesh_is_reported_stale(gl, stage_dir, sphere_over_plane, recorder):
    """A bake records an input hash; moving an occluder afterwards makes the floor stale (bake.py's hashing)."""
    from pxr import Gf

    from prtusd.store.provenance import OcclusionIndex as scene_hash
    from prtusd.store.provenance import transfer_input_hash as input_hash
    from prtusd.usd.stage import open_stage, read_scene

    stage = sphere_over_plane()
    baked = synthetic.write_overlay(stage, stage_dir / "b.usda", {"/World/Floor": synthetic.unshadowed(3)},
                                    bands=3, resolution=8)
    opened = open_stage(baked)
    scene = read_scene(opened)
    floor = next(m for m in scene.meshes if m.path == "/World/Floor")
    opened.GetPrimAtPath("/World/Floor").GetAttribute("prt:bake:inputHash").Set(
        input_hash(scene_hash(scene), floor, floor.primvars["prtUV"], {}))
    with Renderer(opened, RenderSettings(width=32), recorder, gl=gl) as r:
        assert r.render().stale_prims == []
        opened.GetPrimAtPath("/World/Sphere").GetAttribute("xformOp:translate").Set(Gf.Vec3d(0.0, 2.0, 0.0))
        assert r.render().stale_prims == ["/World/Floor"]
    assert any("changed since the bake" in w and "/World/Floor" in w for w in recorder.warnings)


def test_no_egl_is_one_clear_error(monkeypatch):
    import moderngl

    def broken(**kwargs):
        raise Exception("eglGetDisplay failed\nno device")

    monkeypatch.setattr(moderngl, "create_standalone_context", broken)
    with pytest.raises(PrtError, match=r"^cannot create a headless OpenGL 4\.3 context through EGL: "
                                       r"eglGetDisplay failed no device$"):
        GLContext()


@pytest.mark.parametrize("up", ["Y", "Z"])
def test_background_shows_the_dome_in_the_latlong_convention(gl, stage_builder, tmp_path, up):
    """Four constant colour columns: the pixel looking at a column's centre shows that column's colour.

    Column c of a W = 4 latlong holds u ∈ [c/4, (c+1)/4]; its centre direction in the light frame is
    (sin 2πu, 0, −cos 2πu) (u = ½ toward +Z, u = ¼ toward +X: prtusd.shmath.latlong.latlong_directions). The
    bilinear fetch at a texel centre returns the texel, so the match is exact to float32.
    """
    colours = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]], np.float32)
    image = np.repeat(colours[None], 4, axis=0)                         # (4, 4, 3), rows alike
    env = meshes.write_latlong_exr(tmp_path / "cols.exr", image, half=False)
    R = meshes.up_rotation(up)
    for c in range(4):
        u = (c + 0.5) / 4
        d = np.array([np.sin(2 * np.pi * u), 0.0, -np.cos(2 * np.pi * u)])
        b = stage_builder(f"bg{c}{up}.usda", up_axis=up)
        b.mesh("Floor", meshes.plane(0.1).transformed(R, R @ -d * 5))  # behind the camera
        b.dome(texture=env)
        b.camera(eye=[0.0, 0.0, 0.0], target=R @ d)
        frame, _ = render(b.save(), gl, width=33, height=33)
        np.testing.assert_allclose(frame.color[16, 16, :3], colours[c], atol=FLOAT32, err_msg=f"column {c}")


def _floor_points(frame, mask):
    """World points on the plane y = 0 seen through the centres of the pixels in ``mask`` (msaa 1)."""
    view = frame.view
    ys, xs = np.nonzero(mask)
    ndc = np.stack([(xs + 0.5) / view.width * 2 - 1, 1 - (ys + 0.5) / view.height * 2], axis=1)
    inv = np.linalg.inv(view.view_proj)
    ends = []
    for z in (-1.0, 1.0):
        q = np.c_[ndc, np.full(len(ndc), z), np.ones(len(ndc))] @ inv.T
        ends.append(q[:, :3] / q[:, 3:])
    a, b = ends
    return ys, xs, a + (b - a) * (a[:, 1:2] / (a[:, 1:2] - b[:, 1:2]))


def test_floor_matches_the_closed_form_direct_lighting_per_fragment_not_per_vertex(gl, stage_dir, sphere_over_plane):
    """The whole floor against an independent closed form (the "Done when" check, without a path tracer).

    Under a constant dome L, a floor point p sees a sphere (centre c, radius r, entirely above its
    horizon) with form factor (r/|c−p|)²·cos θ, θ between n and c − p, so Lo = ρ·L·(1 − (r/|c−p|)² cos θ).
    The synthetic texture's quadrature (order 100) measured 0.08 % relative RMSE against it at 48² texels:
    0.5 % bounds it. Per-vertex shading interpolates the 4 corners' values across the floor: 7 % measured,
    so more than 5 % — the paper's Figure 2, measured.
    """
    from prtusd.tools import metrics

    r, d, albedo = 0.5, 1.0, 0.8
    stage = sphere_over_plane(radius=r, height=d, radiance=1.0, floor_color=(albedo,) * 3)
    transfer = synthetic.sphere_occluded([0.0, d, 0.0], r, bands=5, order=100)
    baked = synthetic.write_overlay(stage, stage_dir / "cf.usda", {"/World/Floor": transfer}, bands=5, resolution=48)
    errors = {}
    for shading in ("fragment", "vertex"):
        frame, ids = render(baked, gl, width=160, msaa=1, shading=shading)
        ys, xs, p = _floor_points(frame, frame.aovs["primId"][..., 0] == ids["/World/Floor"])
        w = np.array([0.0, d, 0.0]) - p
        dist = np.linalg.norm(w, axis=1)
        want = albedo * (1 - (r / dist) ** 2 * (w[:, 1] / dist))
        errors[shading] = metrics.relative_rmse(frame.color[ys, xs, :3][:, None],
                                                np.repeat(want[:, None], 3, axis=1)[:, None])
    assert errors["fragment"] < 0.005, errors
    assert errors["vertex"] > 0.05, errors
