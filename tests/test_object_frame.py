"""Transfer in the prim's own frame, and hashes and ray keys from content (docs/conventions.md).

- the kernel: a prim-frame T0 is the world-frame closed form rotated by ``D(Rᵀ)``; R = I is the
  world computation bit for bit;
- T1's secondary surfaces: a neighbour's prim-frame T0 shaded with the light rotated into its frame
  equals the world-frame shading of the same T0 rotated back;
- a whole baked scene rotated and moved by Q gives the same texels (the directions are drawn in
  the prim frame: identical up to the float rounding of the rotated G-buffer);
- hashes: rigid motion keeps a mesh's geometry hash and content key, a scale or a mirror changes
  it, the path never enters; the record and the EXR header say ``object``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pxr import Usd

from prtusd.bake import interreflection as ir
from prtusd.bake import transfer
from prtusd.bake.pipeline import bake_stage
from prtusd.bake.settings import BakeSettings
from prtusd.geometry.raytrace import Tracer
from prtusd.geometry.uv_atlas import default_padding
from prtusd.shmath import sampling, sh, zonal
from prtusd.store import provenance, record, textures
from prtusd.testing.meshes import box as box_data
from prtusd.testing.meshes import uv_sphere
from prtusd.testing.reachscene import grid_uvs, write_reach_scene
from prtusd.testing.scenes import cap_transfer, make_scene, plane, sphere
from prtusd.testing.stages import StageBuilder
from prtusd.usd import schema, xform
from prtusd.usd.stage import open_stage, read_scene


def rotation(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


Q = rotation([0.3, -1.0, 0.7], 2.0)


def moved(mesh, m3, t=(0.0, 0.0, 0.0)):
    """``mesh`` carried by the rigid motion (m3, t): world points, normals and its local_to_world."""
    l2w = np.eye(4)
    l2w[:3, :3], l2w[:3, 3] = m3, t
    n64 = (mesh.normals if mesh.normals64 is None else mesh.normals64).astype(np.float64) @ m3.T
    return replace(mesh, points=mesh.points @ m3.T + t, normals=n64.astype(np.float32), normals64=n64,
                   local_to_world=l2w @ mesh.local_to_world)


def test_prim_frame_transfer_is_the_rotated_closed_form():
    """A floor under a sphere, both carried by Q: T0 in the floor's frame is D(Qᵀ)·(world closed form)."""
    bands, samples, center, radius = 3, 256, np.array([0.0, 1.0, 0.0]), 0.5
    scene = make_scene(moved(plane(3.0), Q), moved(sphere(center, radius), Q))
    pts = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, -0.3], [-0.7, 0.0, 0.2]])
    n = np.array([0.0, 1.0, 0.0])
    z = zonal.clamped_cosine_zonal(bands)
    nw = np.tile(Q @ n, (len(pts), 1))
    got = transfer.transfer_tile(Tracer(scene), pts @ Q.T, nw, nw, np.arange(3, dtype=np.int64), samples, bands,
                                 0, 7, z, frame=Q)[:, :bands * bands].astype(np.float64)
    c = zonal.rotate_zonal(z, n[None])[0]
    for p, g in zip(pts, got):
        occ, var = cap_transfer(p, n, center, radius, bands)
        # the unrotated scene's closed form is the prim-frame one (Qᵀ maps the moved scene back)
        tol = 5 * np.sqrt(var / samples) + 1e-5
        assert np.all(np.abs(g - (c - occ)) <= tol), (g - (c - occ), tol)


def test_identity_frame_is_the_world_computation_bit_for_bit():
    scene = make_scene(plane(3.0), sphere([0.0, 1.0, 0.0], 0.5, 16, 32))
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-1, 1, 40), np.zeros(40), rng.uniform(-1, 1, 40)]
    n = np.tile([0.0, 1.0, 0.0], (40, 1))
    tracer, z, texels = Tracer(scene), zonal.clamped_cosine_zonal(3), np.arange(40, dtype=np.int64)
    for tol in (None, 0.05):
        a = transfer.transfer_tile(tracer, pts, n, n, texels, 64, 3, 0, 5, z, tolerance=tol)
        b = transfer.transfer_tile(tracer, pts, n, n, texels, 64, 3, 0, 5, z, tolerance=tol, frame=np.eye(3))
        assert np.array_equal(a, b)


def test_neighbour_t0_is_shaded_in_its_own_frame():
    """A secondary surface whose T0 is in frame R (light rotated into it) radiates as the world-frame
    shading of D(R)·T0 with the world light, to rounding."""
    bands = 3
    k = bands * bands
    rng = np.random.default_rng(3)
    floor = plane(2.0)
    floor.primvars["st"] = np.tile([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0]], (2, 1)).astype(np.float32)
    scene = make_scene(floor)
    r = rotation([1.0, 0.2, -0.4], 0.9)
    light = rng.normal(size=(k, 3))
    local = rng.normal(size=(4, 4, k)).astype(np.float64)
    world = local @ sh.rotation_matrix(r, bands).T               # D(R) T_local per texel
    uvs = [floor.primvars["st"].astype(np.float64)]
    framed = ir.SecondarySurfaces(scene, [local.astype(np.float32)], uvs, light, bands, frames=[r])
    plain = ir.SecondarySurfaces(scene, [world.astype(np.float32)], uvs, light, bands)
    h = 50
    prim = rng.integers(0, 2, h)
    u, v = rng.uniform(0, 0.5, h), rng.uniform(0, 0.5, h)
    dirs = sampling.uniform_sphere(rng.uniform(size=(h, 2)))
    dirs[:, 1] = -np.abs(dirs[:, 1])                             # rays from above hit the floor's front
    ng = np.tile([0.0, 1.0, 0.0], (h, 1))
    a = framed.radiance(np.zeros(h, np.int64), prim, u, v, ng, dirs)
    b = plain.radiance(np.zeros(h, np.int64), prim, u, v, ng, dirs)
    assert np.any(a > 0) and np.allclose(a, b, rtol=1e-5, atol=1e-5)


def test_geometry_hash_and_key_follow_content():
    m = sphere([0.3, 0.2, 0.1], 0.5, 8, 16)
    h = provenance.mesh_geometry_hash(m)
    rigid = moved(m, Q, (4.0, -1.0, 2.5))
    assert provenance.mesh_geometry_hash(rigid) == h
    assert provenance.mesh_geometry_hash(replace(m, path="/Elsewhere/Asset")) == h
    assert provenance.content_key(m) == provenance.content_key(rigid) == provenance.content_key(
        replace(m, path="/Other"))
    scaled = moved(m, np.diag([1.0, 1.3, 1.0]))
    mirrored = moved(m, np.diag([1.0, 1.0, -1.0]))
    for other in (scaled, mirrored):
        got = provenance.mesh_geometry_hash(other)
        assert got != h and got.split(".")[1] != h.split(".")[1]     # S changed: the scale part differs


def _bake(root, world):
    scene = read_scene(write_reach_scene(root / "plain.usda"))
    uvs = {m.path: (grid_uvs(m, 16), 16, default_padding(16)) for m in scene.meshes}
    stage = write_reach_scene(root / "scene.usda", uvs=uvs, world=world)
    out = root / "out" / "baked.usda"
    bake_stage(str(stage), str(out), BakeSettings.fixed(resolution=16, samples=32, bands=3, bounces=1,
                                                       precision="float"))
    return out


def test_rotated_scene_bakes_the_same_texels(tmp_path):
    """The whole scene (dome included) rotated by Q and moved: T0 and T1 texels equal to float rounding.

    The rays are drawn about the prim-frame normal, so both bakes trace the same prim-frame
    directions; only the float32 rounding of the rotated G-buffer differs (axis-aligned faces included:
    :data:`prtusd.shmath.sampling.FRAME_BRANCH_TOLERANCE`). One ray flipping would move a coefficient
    by up to π/N·max|y| ≈ 0.03 at N = 32: the bound below is far under that, so no ray flips."""
    world = np.eye(4)
    world[:3, :3], world[:3, 3] = Q, (2.0, -3.0, 1.0)
    a, b = _bake(tmp_path / "a", None), _bake(tmp_path / "b", world)
    files_a, files_b = record.texture_files(a), record.texture_files(b)
    assert set(files_a) == set(files_b) and files_a
    for key in files_a:
        ta, tb = textures.read_sh_texture(files_a[key]), textures.read_sh_texture(files_b[key])
        assert ta.frame == tb.frame == "object"
        assert np.abs(ta.data - tb.data).max() <= 2e-6, (key, np.abs(ta.data - tb.data).max())
    stage = open_stage(str(b))
    assert schema.read_transfer(stage.GetPrimAtPath("/World/Floor")).frame == schema.FRAME_OBJECT


def test_unauthored_frame_reads_as_world():
    stage = Usd.Stage.CreateInMemory()
    prim = stage.DefinePrim("/M", "Mesh")
    args = dict(file="t.exr", bands=2, uv_primvar="st", samples=4, seed=0, input_hash="h", precision="half",
                settings="{}")
    schema.apply_transfer(prim, **args)
    assert schema.read_transfer(prim).frame == "world"
    schema.apply_transfer(prim, **args, frame="object")
    assert schema.read_transfer(prim).frame == "object"
    prim.GetAttribute(schema.TRANSFER_FRAME).Clear()
    assert schema.read_transfer(prim).frame == "world"
    with pytest.raises(ValueError):
        schema.apply_transfer(prim, **args, frame="camera")


@pytest.mark.parametrize("linear", [np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0]),
                                    np.diag([-1.0, 1.5, 1.0]), np.diag([2.0, 0.5, 3.0]), np.eye(3)])
def test_prim_frame_turns_with_the_prim_mirrors_included(linear):
    """R·S = linear, det R = +1, and a rotation Q of the prim gives (Q·R, S): the same S, so rotating a
    mirrored or scaled prim keeps its hash, and R turns with it (a pure reflection has no preferred axis)."""
    r0, s0 = xform.prim_frame(linear)
    assert np.isclose(np.linalg.det(r0), 1.0) and np.allclose(r0 @ s0, linear)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        r, s = xform.prim_frame(q @ linear)
        np.testing.assert_allclose(s, s0, atol=1e-12)
        np.testing.assert_allclose(r, q @ r0, atol=1e-12)


def test_read_copies_keep_their_hash_at_any_rotation(tmp_path):
    """Float32 authored points and normals, read at seven rotations about tilted axes: one geometry
    hash per mesh (the hash reads float64 positions and normals with cell edges off the float32 grid)."""
    asset = StageBuilder(tmp_path / "asset.usda", root="/A", kind="component")
    asset.mesh("S", uv_sphere(0.7, segments=64, rings=32), translate=(0.1, 0.2, 0.3))
    asset.mesh("B", box_data((0.3, 0.2, 0.5)), translate=(0.4, 0.1, -0.2), rotate_xyz=(10, 35, 0))
    asset.save()
    shot = StageBuilder(tmp_path / "set.usda")
    for i, angle in enumerate((0.0, 17.0, 35.0, 90.0, 123.4, 200.0, 271.0)):
        shot.xform(f"C{i}", translate=(3.1 * i, 0.7 * i, -1.3 * i), rotate_xyz=(0.3 * angle, angle, 0.1 * angle),
                   references=[(tmp_path / "asset.usda", None)])
    shot.save()
    hashes: dict[str, set] = {}
    for mesh in read_scene(str(tmp_path / "set.usda")).meshes:
        hashes.setdefault(mesh.path.rsplit("/", 1)[1], set()).add(provenance.mesh_geometry_hash(mesh))
    assert {k: len(v) for k, v in hashes.items()} == {"S": 1, "B": 1}
