"""A test stage as a Mitsuba 3 scene: an independent renderer to hold ``prtusd reference`` against.

Test-only: it imports ``mitsuba`` (the ``test`` extra installs it; its
``scalar_rgb`` variant runs on the CPU), and no other module imports it. :func:`mitsuba_scene` converts what the test
stages hold, and refuses the rest with a ``ValueError``:

- **Meshes**: every triangle of :func:`prtusd.usd.stage.read_scene`'s meshes
  in world space, three unshared vertices each with the corner's shading
  normal (what the reference interpolates), written as binary PLY files into
  ``folder``, one per (mesh, material).
- **Materials**: ``diffuse`` with ``reflectance = diffuseColor`` (the
  reference's ``model="diffuse"``: Lambertian albedo/π; what the full model
  adds to a dielectric, Schlick's specular and (1 − F) weight, is not
  converted); a **white metal** (``metallic`` 1, ``diffuseColor`` 1: F0 = 1,
  so Schlick's F is 1) → ``roughconductor`` with ``distribution`` ggx,
  ``alpha = roughness²`` (≥ :data:`prtusd.shmath.ggx.ALPHA_MIN`),
  ``material`` none (F = 1) and visible-normal sampling: Mitsuba's
  microfacet model is the separable Smith G₁·G₁ with the exact GGX G₁, so
  this is :mod:`prtusd.shmath.ggx`'s BRDF exactly. Other metals are refused
  (Mitsuba has no Schlick Fresnel). One-sided, as a one-sided USD mesh is to
  the reference's camera.
- **Light**: one DomeLight of constant radiance (``image`` None or
  constant) → ``constant`` emitter; Rect and Disk lights → ``rectangle`` and
  ``disk`` shapes with an ``area`` emitter of their radiance (one-sided along
  the light's −Z, as UsdLux says; the shapes are geometry to Mitsuba, so a
  test keeps them out of the camera's view and lights with them alone);
  textured domes, DistantLights and other area lights are refused.
- **Camera**: the rasterizer's (:func:`prtusd.usd.camera.choose_camera`,
  :func:`prtusd.usd.camera.view_setup`): a ``perspective`` sensor at the eye,
  looking along −Z of the camera frame with its +Y up, ``fov`` the
  horizontal field of view of the projection (symmetric frusta only), a box
  pixel filter (the reference's), ``independent`` samples.
- **Integrator**: ``path`` with ``max_depth`` 2 (direct light only, the
  reference's ``bounces=0``) and ``hide_emitters`` (the reference's
  ``background="black"``).
"""

from __future__ import annotations

import math
from pathlib import Path

import mitsuba as mi
import numpy as np

from prtusd.shmath import ggx
from prtusd.shmath.brdf import effective_metallic
from prtusd.usd.camera import choose_camera, image_size, view_setup
from prtusd.usd.rendersettings import view_request
from prtusd.usd.stage import open_stage, read_scene


def _write_ply(path: Path, positions: np.ndarray, normals: np.ndarray) -> None:
    """Binary little-endian PLY of unshared triangles: (T, 3, 3) positions and normals."""
    t = positions.shape[0]
    verts = np.concatenate([positions.reshape(-1, 3), normals.reshape(-1, 3)], axis=1).astype("<f4")
    faces = np.zeros(t, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = np.arange(3 * t, dtype=np.int32).reshape(t, 3)
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {3 * t}\nproperty float x\nproperty float y\nproperty float z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              f"element face {t}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(verts.tobytes())
        f.write(faces.tobytes())


def _bsdf(mat) -> dict:
    color = [float(c) for c in mat.diffuse_color]
    if effective_metallic(mat) == 0.0:
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": color}}
    if effective_metallic(mat) == 1.0 and color == [1.0, 1.0, 1.0]:
        return {"type": "roughconductor", "distribution": "ggx", "material": "none", "sample_visible": True,
                "alpha": float(ggx.alpha_of(mat.roughness))}
    raise ValueError("mitsuba_scene: only dielectrics (as Lambertian) and white metals are converted")


def _area_shape(light) -> dict:
    """A Rect or Disk light as Mitsuba's ``rectangle``/``disk`` (normal +Z, so turned about X onto −Z) with an
    ``area`` emitter of the light's radiance."""
    if light.shape not in ("rect", "disk"):
        raise ValueError("mitsuba_scene: only Rect and Disk lights are converted")
    half = (0.5 * light.width, 0.5 * light.height) if light.shape == "rect" else (light.radius, light.radius)
    m = np.asarray(light.to_world, np.float64) @ np.diag([half[0], half[1], 1.0, 1.0]) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return {"type": "rectangle" if light.shape == "rect" else "disk", "to_world": m.tolist(),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": light.radiance().tolist()}}}


def mitsuba_scene(stage_path, folder, *, width: int, height: int | None = None, spp: int = 64,
                  seed: int = 0) -> dict:
    """The Mitsuba 3 scene dictionary of a test stage (module docs); PLY files go into ``folder``.

    Returns a dict for ``mitsuba.load_dict`` (plain values; ``to_world`` as a
    4×4 nested list, converted by the caller's ``mitsuba.ScalarTransform4f``).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stage = open_stage(str(stage_path))
    scene = read_scene(stage)
    if scene.lights.distant:
        raise ValueError("mitsuba_scene: DistantLights are not converted")
    domes = scene.lights.domes
    if len(domes) != 1 and not (scene.lights.area and not domes):
        raise ValueError("mitsuba_scene: exactly one DomeLight (or area lights alone) is converted")
    out: dict = {"type": "scene", "integrator": {"type": "path", "max_depth": 2, "hide_emitters": True}}
    for dome in domes:
        radiance = np.broadcast_to(np.asarray(dome.scale, np.float64), (3,)).copy()
        if dome.image is not None:
            img = np.asarray(dome.image, np.float64)
            if np.ptp(img.reshape(-1, img.shape[-1])[:, :3], axis=0).max() > 0:
                raise ValueError("mitsuba_scene: only constant domes are converted")
            radiance *= img.reshape(-1, img.shape[-1])[0, :3]
        out["dome"] = {"type": "constant", "radiance": {"type": "rgb", "value": radiance.tolist()}}
    for j, light in enumerate(scene.lights.area):
        out[f"light{j}"] = _area_shape(light)
    for mi_, mesh in enumerate(scene.meshes):
        pos = mesh.triangle_positions()
        nrm = np.asarray(mesh.normals, np.float64)[mesh.triangles]
        tri_mat = np.asarray(mesh.face_material, np.int64)[mesh.tri_face]
        for mat_index in np.unique(tri_mat):
            sel = tri_mat == mat_index
            ply = folder / f"mesh{mi_}_{int(mat_index)}.ply"
            _write_ply(ply, pos[sel], nrm[sel])
            out[f"mesh{mi_}_{int(mat_index)}"] = {"type": "ply", "filename": str(ply), "face_normals": False,
                                                  "bsdf": _bsdf(scene.materials[int(mat_index)])}
    request = view_request(stage, None, width, height)
    cam = choose_camera(stage, scene, request.camera, request.aspect)
    w, h = image_size(cam, request.width, request.height)
    view = view_setup(cam, w, h, request.pixel_aspect)
    if view.orthographic or abs(view.proj[0, 2]) > 1e-12 or abs(view.proj[1, 2]) > 1e-12:
        raise ValueError("mitsuba_scene: only symmetric perspective cameras are converted")
    c2w = np.linalg.inv(view.view)
    eye, up = c2w[:3, 3], c2w[:3, 1]
    fov = math.degrees(2.0 * math.atan(1.0 / view.proj[0, 0]))
    out["sensor"] = {
        "type": "perspective", "fov": fov, "fov_axis": "x",
        "look_at": {"origin": eye.tolist(), "target": (eye + view.forward).tolist(), "up": up.tolist()},
        "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)},
        "film": {"type": "hdrfilm", "width": int(w), "height": int(h), "rfilter": {"type": "box"},
                 "pixel_format": "rgb"}}
    return out


def load(scene: dict):
    """``mitsuba.load_dict`` of :func:`mitsuba_scene`'s dict in the ``scalar_rgb`` variant."""
    mi.set_variant("scalar_rgb")
    d = dict(scene)
    sensor = dict(d["sensor"])
    la = sensor.pop("look_at")
    sensor["to_world"] = mi.ScalarTransform4f().look_at(origin=la["origin"], target=la["target"], up=la["up"])
    d["sensor"] = sensor
    for key, value in d.items():
        if isinstance(value, dict) and isinstance(value.get("to_world"), list):
            d[key] = dict(value, to_world=mi.ScalarTransform4f(value["to_world"]))
    return mi.load_dict(d)
