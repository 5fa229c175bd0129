"""Scene reading: USD stage → world-space meshes, materials, dome, cameras.

Every expected value here comes from the USD schema's documented meaning
(fan triangulation, orientation, interpolation, ComputeBoundMaterial, the
UsdLux latlong convention), worked out by hand in the test. Tolerances:
points and normals are authored as float32, so 1e-6 relative.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Sdf, UsdGeom, UsdLux, Vt

from prtusd.core.errors import PrtError
from prtusd.shmath import latlong
from prtusd.testing import meshes
from prtusd.testing import stages as G
from prtusd.usd import material
from prtusd.usd import mesh as mesh_m
from prtusd.usd import stage as S

F32 = 1e-6  # float32 authoring


def read(builder_or_path, recorder=None, **kw) -> S.Scene:
    path = builder_or_path.save() if isinstance(builder_or_path, G.StageBuilder) else builder_or_path
    return S.read_scene(path, report=recorder, **kw)


def mesh_named(sc: S.Scene, path: str) -> mesh_m.Mesh:
    found = [m for m in sc.meshes if m.path == path]
    assert found, f"{path} not in {[m.path for m in sc.meshes]}"
    return found[0]


def tri_cross(m: mesh_m.Mesh) -> np.ndarray:
    t = m.triangle_positions()
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def pentagon() -> meshes.MeshData:
    ang = np.pi / 2 + 2 * np.pi * np.arange(5) / 5
    pts = np.stack([np.cos(ang), np.zeros(5), -np.sin(ang)], 1)  # CCW seen from +Y
    return meshes.MeshData(pts, np.array([5]), np.arange(5))


# -- geometry ----------------------------------------------------------------


def test_world_transform_applies_translate_rotate_scale(stage_builder):
    b = stage_builder()
    b.xform("Group", translate=(1, 2, 3), rotate_xyz=(0, 90, 0))
    b.mesh("Box", meshes.box(0.5), parent="/World/Group", translate=(0, 0, 2), scale=(2, 1, 1))
    m = mesh_named(read(b), "/World/Group/Box")
    # local p → scale → +(0,0,2) → Ry(90): (x, y, z) ↦ (z, y, −x) → +(1,2,3)
    local = meshes.box(0.5).points
    q = local * [2, 1, 1] + [0, 0, 2]
    expect = np.stack([q[:, 2], q[:, 1], -q[:, 0]], 1) + [1, 2, 3]
    np.testing.assert_allclose(m.points, expect, atol=F32)
    homog = np.c_[local, np.ones(len(local))] @ m.local_to_world.T
    np.testing.assert_allclose(homog[:, :3], expect, atol=F32)


def test_fan_triangulation_over_corners(stage_builder):
    b = stage_builder()
    b.mesh("Penta", pentagon())
    m = read(b).meshes[0]
    np.testing.assert_array_equal(m.triangles, [[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    np.testing.assert_array_equal(m.tri_face, [0, 0, 0])
    assert (tri_cross(m) @ [0, 1, 0] > 0).all()          # CCW from +Y: front is +Y
    np.testing.assert_allclose(m.normals, np.tile([0, 1, 0], (5, 1)), atol=F32)


@pytest.mark.parametrize("orientation, mirror, front", [
    ("rightHanded", False, +1), ("leftHanded", False, -1),
    ("rightHanded", True, +1), ("leftHanded", True, -1)])
def test_winding_honours_orientation_and_mirroring(stage_builder, orientation, mirror, front):
    # A mirror about x keeps the plane's geometric normal (+Y stays +Y under
    # diag(-1, 1, 1)) but reverses the points' order; the reader must undo it.
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0), orientation=orientation, scale=(-1, 1, 1) if mirror else None)
    m = read(b).meshes[0]
    assert (np.sign(tri_cross(m) @ [0, 1, 0]) == front).all()
    assert (np.sign(m.normals @ [0, 1, 0]) == front).all()
    flipped = (orientation == "leftHanded") != mirror
    assert m.triangles.tolist() == ([[0, 2, 1], [3, 5, 4]] if flipped else [[0, 1, 2], [3, 4, 5]])


def test_generated_shapes_are_outward_and_closed(stage_builder):
    b = stage_builder()
    for name, data in [("Sphere", meshes.uv_sphere(1.0, segments=12, rings=6)),
                       ("Torus", meshes.torus(0.4, 0.15, segments=12, sides=8)),
                       ("Box", meshes.box(0.5))]:
        b.mesh(name, data)
    for m in read(b).meshes:
        cross = tri_cross(m)
        centroid = m.triangle_positions().mean(1)
        outward = centroid if m.path != "/World/Torus" else \
            centroid - 0.4 * (centroid * [1, 0, 1]) / np.linalg.norm(centroid * [1, 0, 1], axis=1)[:, None]
        assert (np.einsum("ij,ij->i", cross, outward) > 0).all(), m.path
        # closed surface: the area vectors sum to zero
        assert np.linalg.norm(cross.sum(0)) < 1e-6 * np.linalg.norm(cross, axis=1).sum()


# -- normals -------------------------------------------------------------------


def _tilted_plane() -> meshes.MeshData:
    """Unit quad spanned by (1,0,0) and (0,1,-1): normal (0,1,1)/√2."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, -1], [0, 1, -1]], float)
    return meshes.MeshData(pts, np.array([4]), np.arange(4))


@pytest.mark.parametrize("interp", ["vertex", "faceVarying", "uniform", "constant"])
def test_authored_normals_any_interpolation_inverse_transpose(stage_builder, interp):
    n = np.array([0, 1, 1]) / np.sqrt(2)
    count = {"vertex": 4, "faceVarying": 4, "uniform": 1, "constant": 1}[interp]
    data = _tilted_plane()
    data.normals, data.normals_interpolation = np.tile(n, (count, 1)), interp
    b = stage_builder()
    b.mesh("Tilted", data, scale=(1, 2, 1))
    m = read(b).meshes[0]
    assert m.normals_source == "authored"
    # scale (1,2,1): tangents (1,0,0), (0,2,-1) → normal ∝ (0,1,2) (inverse transpose)
    np.testing.assert_allclose(m.normals, np.tile([0, 1, 2] / np.sqrt(5), (4, 1)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1, atol=1e-6)


def test_indexed_normals_and_plain_normals_attribute(stage_builder):
    b = stage_builder()
    path = b.mesh("Tent", meshes.MeshData(
        np.array([[0, 0, 0], [1, 0, 0], [1, 1, -1], [0, 1, -1], [1, 2, 0], [0, 2, 0]], float),
        np.array([4, 4]), np.array([0, 1, 2, 3, 3, 2, 4, 5])))
    pv = UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(path)).CreatePrimvar(
        "normals", Sdf.ValueTypeNames.Normal3fArray, UsdGeom.Tokens.faceVarying)
    pv.Set(Vt.Vec3fArray([Gf.Vec3f(0, 1, 1), Gf.Vec3f(0, 1, -1)]))
    pv.SetIndices(Vt.IntArray([0, 0, 0, 0, 1, 1, 1, 1]))
    path2 = b.mesh("Plain", _tilted_plane(), translate=(3, 0, 0))
    m2 = UsdGeom.Mesh(b.stage.GetPrimAtPath(path2))
    m2.CreateNormalsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 1, 1)] * 4))
    m2.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    sc = read(b)
    tent = mesh_named(sc, "/World/Tent")
    s = 1 / np.sqrt(2)
    np.testing.assert_allclose(tent.normals, [[0, s, s]] * 4 + [[0, s, -s]] * 4, atol=F32)
    plain = mesh_named(sc, "/World/Plain")
    assert plain.normals_source == "authored"
    np.testing.assert_allclose(plain.normals, [[0, s, s]] * 4, atol=F32)


def test_computed_normals_faceted_for_none_smooth_for_subdivision(stage_builder, recorder):
    b = stage_builder()
    b.mesh("Faceted", meshes.box(0.5))
    smooth = meshes.box(0.5)
    smooth.subdivision_scheme = "catmullClark"
    b.mesh("Smooth", smooth, translate=(3, 0, 0))
    sc = read(b, recorder)
    faceted = mesh_named(sc, "/World/Faceted")
    # every corner normal is its face's axis
    assert np.allclose(np.abs(faceted.normals).max(1), 1, atol=F32)
    assert np.allclose(np.sort(np.abs(faceted.normals), 1)[:, :2], 0, atol=F32)
    sm = mesh_named(sc, "/World/Smooth")
    corner_dir = meshes.box(0.5).points[sm.face_vertex_indices]
    np.testing.assert_allclose(sm.normals, corner_dir / np.linalg.norm(corner_dir, axis=1)[:, None],
                               atol=F32)   # three equal faces meet at every corner: (±1,±1,±1)/√3
    cage = [w for w in recorder.warnings if "baked on the cage" in w]
    assert len(cage) == 1 and "/World/Smooth" in cage[0]
    assert sc.warnings == recorder.warnings


# -- primvars ------------------------------------------------------------------


def test_uv_primvars_expand_to_corners(stage_builder):
    b = stage_builder()
    path = b.mesh("Quad2", meshes.plane(1.0))      # 2 triangle faces, 4 points, vertex st
    pvapi = UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(path))
    fv = pvapi.CreatePrimvar("uvfv", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    fv.Set(Vt.Vec2fArray([Gf.Vec2f(i, -i) for i in range(6)]))
    ix = pvapi.CreatePrimvar("uvix", Sdf.ValueTypeNames.Float2Array, UsdGeom.Tokens.faceVarying)
    ix.Set(Vt.Vec2fArray([Gf.Vec2f(0, 0), Gf.Vec2f(5, 5)]))
    ix.SetIndices(Vt.IntArray([1, 0, 0, 1, 1, 0]))
    un = pvapi.CreatePrimvar("uvun", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.uniform)
    un.Set(Vt.Vec2fArray([Gf.Vec2f(1, 2), Gf.Vec2f(3, 4)]))
    co = pvapi.CreatePrimvar("uvco", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.constant)
    co.Set(Vt.Vec2fArray([Gf.Vec2f(7, 8)]))
    pvapi.CreatePrimvar("notuv", Sdf.ValueTypeNames.Float3Array, "vertex").Set(
        Vt.Vec3fArray([Gf.Vec3f(0)] * 4))
    m = read(b).meshes[0]
    assert set(m.primvars) == {"st", "uvfv", "uvix", "uvun", "uvco"}
    fvi = [0, 1, 2, 0, 2, 3]
    st = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
    np.testing.assert_array_equal(m.primvars["st"], st[fvi])
    np.testing.assert_array_equal(m.primvars["uvfv"][:, 0], np.arange(6))
    np.testing.assert_array_equal(m.primvars["uvix"][:, 0], [5, 0, 0, 5, 5, 0])
    np.testing.assert_array_equal(m.primvars["uvun"], [[1, 2]] * 3 + [[3, 4]] * 3)
    np.testing.assert_array_equal(m.primvars["uvco"], [[7, 8]] * 6)
    assert all(v.dtype == np.float32 and v.shape == (6, 2) for v in m.primvars.values())


def test_primvar_of_wrong_length_is_warned_and_dropped(stage_builder, recorder):
    b = stage_builder()
    path = b.mesh("Quad", meshes.plane(1.0))
    UsdGeom.PrimvarsAPI(b.stage.GetPrimAtPath(path)).CreatePrimvar(
        "short", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying).Set(
        Vt.Vec2fArray([Gf.Vec2f(0, 0)] * 5))
    m = read(b, recorder).meshes[0]
    assert "short" not in m.primvars
    assert any("primvars:short" in w and "/World/Quad" in w for w in recorder.warnings)


# -- materials -------------------------------------------------------------------


def test_bound_material_constants_and_dedup(stage_builder):
    b = stage_builder()
    mat = b.material("Gold", diffuse_color=(1.0, 0.8, 0.3), roughness=0.25, metallic=1.0,
                     ior=1.8, opacity=0.5, specular_color=(0.2, 0.3, 0.4))
    b.mesh("A", meshes.box(0.5), material=mat)
    b.mesh("B", meshes.box(0.5), material=mat, translate=(2, 0, 0))
    sc = read(b)
    assert len(sc.materials) == 1
    m = sc.materials[0]
    assert m.path == "/World/Looks/Gold" and m.source == "UsdPreviewSurface"
    np.testing.assert_allclose(m.diffuse_color, [1.0, 0.8, 0.3], atol=F32)
    assert (m.roughness, m.metallic, m.opacity) == pytest.approx((0.25, 1.0, 0.5))
    assert m.ior == pytest.approx(1.8) and m.use_specular_workflow
    np.testing.assert_allclose(m.specular_color, [0.2, 0.3, 0.4], atol=F32)
    assert all((mesh.face_material == 0).all() for mesh in sc.meshes)


def test_geom_subset_bindings(stage_builder):
    b = stage_builder()
    base, top, sides = (b.material(n, diffuse_color=c) for n, c in
                        [("Base", (1, 0, 0)), ("Top", (0, 1, 0)), ("Sides", (0, 0, 1))])
    # box faces: +x, -x, +y, -y, +z, -z
    b.mesh("Box", meshes.box(0.5), material=base,
           subsets=[("TopFace", [2], top), ("XSides", [0, 1], sides), ("Unbound", [5], None)])
    sc = read(b)
    names = [sc.materials[i].path.rsplit("/", 1)[1] for i in mesh_named(sc, "/World/Box").face_material]
    # an unbound subset inherits the mesh's binding (ComputeBoundMaterial walks up)
    assert names == ["Sides", "Sides", "Top", "Base", "Base", "Base"]


def test_subsets_without_mesh_binding_fall_back_per_face(stage_builder):
    b = stage_builder()
    top = b.material("Top", diffuse_color=(0, 1, 0))
    b.mesh("Box", meshes.box(0.5), subsets=[("TopFace", [2], top)])
    sc = read(b)
    fm = mesh_named(sc, "/World/Box").face_material
    assert sc.materials[fm[2]].path == "/World/Looks/Top"
    assert {sc.materials[i].source for i in np.delete(fm, 2)} == {"default"}


def test_display_color_fallback_then_grey(stage_builder):
    b = stage_builder()
    b.mesh("Red", meshes.box(0.5), display_color=(1, 0, 0))
    path = b.mesh("Vertex", meshes.plane(1.0), translate=(3, 0, 0))
    colors = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)]
    UsdGeom.Mesh(b.stage.GetPrimAtPath(path)).CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(
        Vt.Vec3fArray([Gf.Vec3f(*c) for c in colors]))
    b.mesh("Plain", meshes.box(0.5), translate=(6, 0, 0))
    sc = read(b)
    red = sc.materials[mesh_named(sc, "/World/Red").face_material[0]]
    assert red.source == "displayColor" and red.path is None
    np.testing.assert_allclose(red.diffuse_color, [1, 0, 0])
    vert = sc.materials[mesh_named(sc, "/World/Vertex").face_material[0]]
    np.testing.assert_allclose(vert.diffuse_color, np.array(colors)[[0, 1, 2, 0, 2, 3]].mean(0),
                               atol=F32)   # mean over corners
    grey = sc.materials[mesh_named(sc, "/World/Plain").face_material[0]]
    assert grey.source == "default"
    np.testing.assert_allclose(grey.diffuse_color, [material.DEFAULT_GREY] * 3)


def _write_png(path, rgb=(0.5, 0.25, 1.0)):
    import OpenImageIO as oiio

    img = np.ones((4, 4, 3), np.float32) * np.array(rgb, np.float32)
    buf = oiio.ImageBuf(img)
    assert buf.write(str(path), "uint8")
    return path


def test_uv_texture_is_recorded(stage_builder, stage_dir):
    (stage_dir / "tex").mkdir()
    tex = _write_png(stage_dir / "tex" / "albedo.png")
    b = stage_builder()
    mat = b.material("Tex", diffuse_color=(0.3, 0.3, 0.3), diffuse_texture=tex, st_primvar="uv2",
                     texture_output="g", source_color_space="raw", texture_scale=(2, 2, 2, 1),
                     texture_bias=(0.1, 0, 0, 0), wrap="repeat", texture_fallback=(0.9, 0.8, 0.7, 1))
    b.mesh("Floor", meshes.plane(1.0), material=mat)
    text = b.save().read_text()
    assert "@./tex/albedo.png@" in text             # relative asset path in the layer
    m = read(b).materials[0]
    t = m.diffuse_texture
    assert t is not None and t.file == str(tex.resolve())
    assert (t.st_primvar, t.wrap_s, t.wrap_t, t.source_color_space, t.output) == \
        ("uv2", "repeat", "repeat", "raw", "g")
    np.testing.assert_allclose(t.scale, [2, 2, 2, 1])
    np.testing.assert_allclose(t.bias, [0.1, 0, 0, 0], atol=F32)
    np.testing.assert_allclose(t.fallback, [0.9, 0.8, 0.7, 1], atol=F32)
    np.testing.assert_allclose(m.diffuse_color, [0.9, 0.8, 0.7], atol=F32)  # the fallback's rgb


def test_missing_uv_texture_warns_and_uses_the_constant(stage_builder, stage_dir, recorder):
    b = stage_builder()
    mat = b.material("Lost", diffuse_color=(0.3, 0.4, 0.5), diffuse_texture=stage_dir / "nope.png")
    b.mesh("Floor", meshes.plane(1.0), material=mat)
    m = read(b, recorder).materials[0]
    assert m.diffuse_texture is None
    np.testing.assert_allclose(m.diffuse_color, [0.3, 0.4, 0.5], atol=F32)
    assert any("nope.png" in w and "/World/Looks/Lost" in w for w in recorder.warnings)


# -- dome light ------------------------------------------------------------------


def test_dome_scale_is_intensity_exposure_color(stage_builder):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(intensity=2.0, exposure=1.0, color=(1.0, 0.5, 0.25))
    d = read(b).dome
    assert d.image is None and not d.is_default and d.path == "/World/DomeLight"
    np.testing.assert_allclose(d.scale, [4.0, 2.0, 1.0])
    np.testing.assert_allclose(d.radiance(np.eye(3)), [[4.0, 2.0, 1.0]] * 3)


def test_dome_color_temperature_multiplies_blackbody(stage_builder):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(intensity=3.0, color=(1.0, 1.0, 0.5), color_temperature=3000.0)
    d = read(b).dome
    bb = np.array(UsdLux.BlackbodyTemperatureAsRgb(3000.0))
    np.testing.assert_allclose(d.scale, 3.0 * np.array([1, 1, 0.5]) * bb, rtol=1e-6)
    assert bb[0] > bb[1] > bb[2]      # 3000 K is warm


def test_no_dome_gives_default_environment_and_warning(sphere_over_plane, stage_builder, recorder):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    sc = read(b, recorder)
    assert sc.dome.is_default and sc.dome.image is None and sc.dome.path is None
    np.testing.assert_allclose(sc.dome.scale, 1.0)
    assert any("no DomeLight" in w for w in recorder.warnings)


def _marker_env(path, h=16, w=32):
    """Latlong with markers at hand-derived texels of the UsdLux convention.

    u = col/w, v = row/h; φ = π(1 − 2u), θ = π(½ − v). On the equator
    (v = ½, between rows 7 and 8): +X at u = ¼ (between cols 7 and 8), +Z at
    u = ½ (cols 15/16), −X at u = ¾ (cols 23/24), −Z at u = 0 (cols 31/0).
    Each marker fills the 2×2 texels whose shared corner is its direction,
    so rounding cannot move a lookup off it. +Y is row 0, −Y row h−1.
    """
    img = np.ones((h, w, 3), np.float32)
    for c, v in {8: 10, 16: 20, 24: 30, 0: 40}.items():
        img[7:9, [c - 1, c]] = v
    img[0], img[-1] = 50, 60
    return meshes.write_latlong_exr(path, img, half=False)


MARKERS = {(1, 0, 0): 10, (0, 0, 1): 20, (-1, 0, 0): 30, (0, 0, -1): 40, (0, 1, 0): 50, (0, -1, 0): 60}


def _lookup(dome, mapping):
    """For each light-frame marker direction, the radiance at world dir ``mapping(d)``."""
    return {d: float(dome.radiance(np.array([mapping(np.array(d, float))]))[0, 0]) for d in MARKERS}


def test_dome_texture_follows_latlong_convention(stage_builder, stage_dir):
    env = _marker_env(stage_dir / "markers.exr")
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(texture=env, intensity=2.0)
    d = read(b).dome
    assert d.texture_file == str(env.resolve()) and d.image.shape == (16, 32, 3)
    assert d.image.dtype == np.float32 and (d.image[0] == 50).all()       # row 0 = top
    got = _lookup(d, lambda v: v)
    assert got == {k: 2.0 * v for k, v in MARKERS.items()}


def test_dome_transform_rotation_only(stage_builder, stage_dir):
    env = _marker_env(stage_dir / "markers.exr")
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    path = b.dome(texture=env, rotate_xyz=(0, 90, 0))
    UsdGeom.Xformable(b.stage.GetPrimAtPath(path)).AddScaleOp().Set(Gf.Vec3f(3, 3, 3))
    d = read(b).dome
    # Ry(+90°): light +Z → world +X, light +X → world −Z; the scale is dropped
    Ry = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)
    np.testing.assert_allclose(d.to_world, Ry, atol=1e-6)
    assert _lookup(d, lambda v: Ry @ v) == MARKERS
    np.testing.assert_allclose(d.directions_to_light(np.array([[1.0, 0, 0]])), [[0, 0, 1]], atol=1e-6)


@pytest.mark.parametrize("up_axis, pole, rotated", [
    ("Y", "Z", True), ("Y", "Y", False), ("Y", "scene", False),
    ("Z", "scene", True), ("Z", "Y", False), ("Z", "Z", True)])
def test_dome_light_1_pole_axis(stage_builder, stage_dir, up_axis, pole, rotated):
    env = _marker_env(stage_dir / "markers.exr")
    b = stage_builder(up_axis=up_axis)
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(texture=env, pole_axis=pole)
    d = read(b).dome
    assert d.pole_axis == pole
    Rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)   # light +Y → +Z, +Z → −Y
    R = Rx if rotated else np.eye(3)
    np.testing.assert_allclose(d.to_world, R, atol=1e-6)
    assert _lookup(d, lambda v: R @ v) == MARKERS


def test_unoriented_dome_on_z_up_stage_is_warned_not_rotated(stage_builder, recorder):
    b = stage_builder(up_axis="Z")
    b.mesh("Floor", meshes.plane(1.0, up_axis="Z"))
    b.dome(orient_to_up_axis=False)
    sc = read(b, recorder)
    np.testing.assert_allclose(sc.dome.to_world, np.eye(3))     # UsdLux: pole is +Y regardless
    assert any("/World/DomeLight" in w and "OrientToStageUpAxis" in w for w in recorder.warnings)
    b2 = stage_builder("oriented.usda", up_axis="Z")
    b2.mesh("Floor", meshes.plane(1.0, up_axis="Z"))
    b2.dome()
    assert read(b2).warnings == []


def test_dome_texture_errors(stage_builder, stage_dir):
    bad = stage_dir / "bad.exr"
    bad.write_bytes(b"this is not an image")
    for texture, fmt, words in [(stage_dir / "missing.exr", None, "was not found"),
                                (bad, None, "could not be read"),
                                (_marker_env(stage_dir / "ok.exr"), "angular",
                                 "texture:format 'angular' is not supported yet")]:
        b = stage_builder(f"dome_{words[:8].replace(' ', '_')}.usda")
        b.mesh("Floor", meshes.plane(1.0))
        b.dome(texture=texture, texture_format=fmt)
        with pytest.raises(PrtError, match="/World/DomeLight") as exc:
            read(b)
        assert words in str(exc.value) and "\n" not in str(exc.value)


def test_two_domes_add_and_other_lights_warn(stage_builder, recorder):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    b.dome(name="DomeA", intensity=2.0)
    b.dome(name="DomeB", intensity=5.0)
    b.light("SphereLight", "Bulb")
    b.light("PortalLight", "Portal")
    b.light("DistantLight", "Sun")
    inst = UsdGeom.PointInstancer.Define(b.stage, "/World/Scatter")
    b.mesh("Proto", meshes.box(0.1), parent="/World/Scatter")
    inst.CreatePrototypesRel().SetTargets(["/World/Scatter/Proto"])
    UsdGeom.Sphere.Define(b.stage, "/World/Ball")
    sc = read(b, recorder)
    assert sc.dome.path == "/World/DomeA" and sc.dome.scale[0] == 2.0     # the background: the first dome
    assert [light.path for light in sc.lights.lights] == ["/World/DomeA", "/World/DomeB", "/World/Sun", "/World/Bulb"]
    w = recorder.warnings
    assert not any("/World/Sun" in x or "DomeB" in x for x in w)          # both are read (and add up)
    for path in ("/World/Portal", "/World/Ball"):
        hits = [x for x in w if path + " " in x]
        assert len(hits) == 1 and "not supported yet" in hits[0], path
    assert not any("/World/Scatter" in x for x in w)          # a PointInstancer is read (tests/test_instancer.py)
    assert [m.path for m in sc.meshes] == ["/World/Floor"]   # its prototype is no prim of its own; no positions


def test_latlong_helpers_agree():
    d = latlong.latlong_directions(8, 16)
    got_u, got_v = latlong.latlong_uv(d.reshape(-1, 3))
    u = (np.arange(16) + 0.5) / 16
    v = (np.arange(8) + 0.5) / 8
    np.testing.assert_allclose(got_u, np.tile(u, 8), atol=1e-12)
    np.testing.assert_allclose(got_v, np.repeat(v, 16), atol=1e-12)
    assert latlong.latlong_solid_angles(8, 16).sum() * 16 == pytest.approx(4 * np.pi, rel=1e-12)


# -- up axis, cameras, time ---------------------------------------------------------


def test_z_up_stage_is_the_y_up_one_rotated(sphere_over_plane, sky_exr):
    y = read(sphere_over_plane("y.usda", environment=sky_exr, segments=12, rings=6))
    z = read(sphere_over_plane("z.usda", up_axis="Z", environment=sky_exr, segments=12, rings=6))
    R = meshes.up_rotation("Z")
    assert (y.up_axis, z.up_axis) == ("Y", "Z")
    for my, mz in zip(y.meshes, z.meshes):
        assert my.path == mz.path
        np.testing.assert_allclose(mz.points, my.points @ R.T, atol=1e-6)
        np.testing.assert_allclose(mz.normals, my.normals @ R.T, atol=1e-6)
        np.testing.assert_array_equal(mz.triangles, my.triangles)
    np.testing.assert_allclose(z.dome.to_world, R @ y.dome.to_world, atol=1e-6)
    dirs = np.random.default_rng(1).normal(size=(200, 3))
    np.testing.assert_array_equal(z.dome.radiance(dirs @ R.T), y.dome.radiance(dirs))
    np.testing.assert_allclose(z.cameras[0].camera_to_world[:3, :3],
                               R @ y.cameras[0].camera_to_world[:3, :3], atol=1e-9)
    # sky is above: world up sees the top row
    up = np.array([[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(z.dome.radiance(up), y.dome.radiance(np.array([[0.0, 1.0, 0.0]])))


def test_camera_and_stage_metadata(stage_builder):
    b = stage_builder(meters_per_unit=0.01)
    b.mesh("Floor", meshes.plane(1.0))
    b.camera(eye=(0, 1, 5), target=(0, 1, 0), focal_length=42.0)
    b.camera("Side", eye=(5, 0, 0), target=(0, 0, 0), primary=False)
    sc = read(b)
    assert sc.meters_per_unit == 0.01 and sc.up_axis == "Y"
    assert sc.primary_camera == "/World/Camera"
    cam = sc.cameras[0]
    assert cam.path == "/World/Camera" and cam.projection == "perspective"
    assert cam.focal_length == 42.0
    assert (cam.horizontal_aperture, cam.vertical_aperture) == G.CAMERA_APERTURE
    assert cam.clipping_range == pytest.approx((0.05, 1000.0))
    M = cam.camera_to_world
    np.testing.assert_allclose(M @ [0, 0, 0, 1], [0, 1, 5, 1], atol=1e-9)   # p_world = M @ [p, 1]
    np.testing.assert_allclose(M[:3, :3] @ [0, 0, -1], [0, 0, -1], atol=1e-9)
    side = sc.cameras[1].camera_to_world
    np.testing.assert_allclose(side[:3, :3] @ [0, 0, -1], [-1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(side[:3, :3] @ [0, 1, 0], [0, 1, 0], atol=1e-9)


def test_time_code_selects_samples(stage_builder):
    b = stage_builder()
    path = b.mesh("Floor", meshes.plane(1.0))
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath(path)).AddTranslateOp()
    op.Set(Gf.Vec3d(0, 0, 0), 1.0)
    op.Set(Gf.Vec3d(0, 3, 0), 2.0)
    p = b.save()
    at1, at2, default = read(p, time=1.0), read(p, time=2.0), read(p)
    assert (at1.time, at2.time, default.time) == (1.0, 2.0, None)
    np.testing.assert_allclose(at2.meshes[0].points - at1.meshes[0].points, [[0, 3, 0]] * 4)
    np.testing.assert_allclose(default.meshes[0].points, at1.meshes[0].points)  # held first sample


# -- composition -----------------------------------------------------------------------


def test_instanceable_placements_are_separate_meshes(stage_builder):
    b = stage_builder()
    b.stage.CreateClassPrim("/Proto")
    b.mesh("Geo", meshes.box(0.5), parent="/Proto", translate=(0, 0.5, 0), display_color=(0, 1, 0))
    b.xform("A", translate=(-2, 0, 0), instanceable=True, references=[(None, "/Proto")])
    b.xform("B", translate=(3, 0, 0), instanceable=True, references=[(None, "/Proto")])
    sc = read(b)
    a, bb = mesh_named(sc, "/World/A/Geo"), mesh_named(sc, "/World/B/Geo")
    assert len(sc.meshes) == 2                         # the class itself is not rendered
    assert (a.instance_root, bb.instance_root) == ("/World/A", "/World/B")
    assert a.instance_roots == ("/World/A",)
    local = meshes.box(0.5).points + [0, 0.5, 0]
    np.testing.assert_allclose(a.points, local + [-2, 0, 0], atol=F32)
    np.testing.assert_allclose(bb.points, local + [3, 0, 0], atol=F32)
    assert sc.materials[a.face_material[0]].source == "displayColor"


def test_nested_instances_list_every_root(stage_builder):
    b = stage_builder()
    b.stage.CreateClassPrim("/Leaf")
    b.mesh("Geo", meshes.box(0.5), parent="/Leaf")
    b.stage.CreateClassPrim("/Pair")
    b.xform("L", parent="/Pair", translate=(1, 0, 0), instanceable=True, references=[(None, "/Leaf")])
    b.xform("Outer", translate=(0, 0, 5), instanceable=True, references=[(None, "/Pair")])
    m = read(b).meshes[0]
    assert m.path == "/World/Outer/L/Geo"
    assert m.instance_roots == ("/World/Outer", "/World/Outer/L")
    assert m.instance_root == "/World/Outer/L"
    np.testing.assert_allclose(m.points.mean(0), [1, 0, 5], atol=F32)


def test_payloads_are_loaded(stage_builder, stage_dir):
    asset = stage_builder("asset.usda")
    asset.mesh("Rock", meshes.box(0.25), display_color=(0.5, 0.5, 0.5))
    asset.save()
    b = stage_builder()
    b.xform("Placed", translate=(0, 0, -4), payloads=[(stage_dir / "asset.usda", "/World")])
    assert "@./asset.usda@" in b.save().read_text()
    m = read(b).meshes[0]
    assert m.path == "/World/Placed/Rock"
    np.testing.assert_allclose(m.points.mean(0), [0, 0, -4], atol=F32)


def test_invisible_guide_and_proxy_meshes_are_skipped(stage_builder):
    b = stage_builder()
    b.mesh("Shown", meshes.box(0.5))
    b.mesh("Render", meshes.box(0.5), purpose="render")
    b.mesh("Hidden", meshes.box(0.5), visible=False)
    b.mesh("Guide", meshes.box(0.5), purpose="guide")
    b.mesh("Proxy", meshes.box(0.5), purpose="proxy")
    g = b.xform("HiddenGroup")
    UsdGeom.Imageable(b.stage.GetPrimAtPath(g)).CreateVisibilityAttr("invisible")
    b.mesh("Child", meshes.box(0.5), parent=g)
    sc = read(b)
    assert [m.path for m in sc.meshes] == ["/World/Shown", "/World/Render"]


def test_stage_object_is_accepted(stage_builder):
    b = stage_builder()
    b.mesh("Floor", meshes.plane(1.0))
    sc = S.read_scene(b.stage)                       # the builder's in-memory stage
    assert sc.stage_path.startswith("anon:") and len(sc.meshes) == 1


def test_double_sided_is_recorded(stage_builder):
    b = stage_builder()
    b.mesh("One", meshes.plane(1.0))
    b.mesh("Two", meshes.plane(1.0), double_sided=True)
    sc = read(b)
    assert [m.double_sided for m in sc.meshes] == [False, True]


# -- bad input ---------------------------------------------------------------------------


def test_missing_and_unparsable_files(stage_dir):
    with pytest.raises(PrtError, match="does not exist") as exc:
        S.read_scene(stage_dir / "nope.usda")
    assert "nope.usda" in str(exc.value)
    bad = stage_dir / "broken.usda"
    bad.write_text('#usda 1.0\ndef Mesh "M" {\n    int[] faceVertexCounts = [3,\n')
    with pytest.raises(PrtError, match="could not be read") as exc:
        S.open_stage(bad)
    assert "broken.usda" in str(exc.value) and "\n" not in str(exc.value)


def _bad_mesh(points, counts, indices):
    return meshes.MeshData(np.asarray(points, float), np.asarray(counts), np.asarray(indices))


TRI = [[0, 0, 0], [1, 0, 0], [0, 0, -1]]


@pytest.mark.parametrize("data, words", [
    (_bad_mesh([[0, 0, 0], [np.nan, 0, 0], [0, 0, -1]], [3], [0, 1, 2]), "NaN or infinite"),
    (_bad_mesh([[0, 0, 0], [np.inf, 0, 0], [0, 0, -1]], [3], [0, 1, 2]), "NaN or infinite"),
    (_bad_mesh(TRI, [3], [0, 1, 7]), "out of range"),
    (_bad_mesh(TRI, [3], [0, -1, 2]), "out of range"),
    (_bad_mesh(TRI, [3, 2], [0, 1, 2, 0, 1]), "at least 3"),
    (_bad_mesh(TRI, [3, 3], [0, 1, 2]), "summing to 6"),
])
def test_malformed_meshes_raise_naming_the_prim(stage_builder, data, words):
    b = stage_builder()
    b.mesh("Good", meshes.plane(1.0))
    b.mesh("Bad", data)
    with pytest.raises(PrtError, match="/World/Bad") as exc:
        read(b)
    assert words in str(exc.value)


def test_stage_without_renderable_mesh(stage_builder):
    b = stage_builder()
    b.mesh("Hidden", meshes.box(0.5), visible=False)
    b.dome()
    with pytest.raises(PrtError, match="no renderable mesh") as exc:
        read(b)
    assert "stage.usda" in str(exc.value)


def test_zero_area_faces_are_skipped_with_a_warning(stage_builder, recorder):
    pts = [[0, 0, 0], [1, 0, 0], [1, 0, -1], [0, 0, -1], [2, 0, 0], [3, 0, 0]]
    b = stage_builder()
    # face 1 is collinear (0, 4, 5): zero area; faces 0 and 2 are real
    b.mesh("Sheet", _bad_mesh(pts, [3, 3, 3], [0, 1, 2, 0, 4, 5, 0, 2, 3]))
    b.mesh("Flat", _bad_mesh([[0, 1, 0], [1, 1, 0], [2, 1, 0]], [3], [0, 1, 2]))
    sc = read(b, recorder)
    m = mesh_named(sc, "/World/Sheet")
    assert m.skipped_faces == 1 and m.tri_face.tolist() == [0, 2]
    assert m.face_vertex_counts.tolist() == [3, 3, 3]           # topology is kept
    assert [m.path for m in sc.meshes] == ["/World/Sheet"]      # all-degenerate mesh dropped
    assert any("1 zero-area face" in w and "/World/Sheet" in w for w in recorder.warnings)
    assert any("/World/Flat" in w and "skipped" in w for w in recorder.warnings)


# -- bundled stages ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["demo.usda", "demo_zup.usda"])
def test_bundled_demo_stages_read_clean(demo_stage, name):
    sc = S.read_scene(demo_stage.with_name(name))
    assert sc.warnings == []
    assert sc.up_axis == ("Z" if "zup" in name else "Y")
    floor = mesh_named(sc, "/World/Ground")
    assert floor.triangle_count == 2                             # minimally tessellated
    assert {m.path for m in sc.meshes} >= {"/World/Sphere", "/World/Box", "/World/Torus"}
    assert sc.dome.image is not None and sc.dome.image.shape == (64, 128, 3)
    assert sc.dome.image.max() > 20 * np.median(sc.dome.image)   # a sun
    assert sc.primary_camera == "/World/Camera"
    assert all(m.face_material.min() >= 0 for m in sc.meshes)
    assert len({sc.materials[m.face_material[0]].path for m in sc.meshes}) == 4


def test_bundled_stages_regenerate_identically():
    import subprocess
    import sys

    from conftest import REPO

    r = subprocess.run([sys.executable, str(REPO / "stages" / "generate.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
