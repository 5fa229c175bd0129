"""Small USD stages written in code: for tests, samples and benchmarks.

:class:`StageBuilder` authors meshes, materials, the dome and cameras on a
new stage; :func:`sphere_over_plane` and :func:`demo` are ready-made
scenes. The mesh data and the latlong skies they author are
:mod:`prtusd.testing.meshes`' (:class:`~prtusd.testing.meshes.MeshData`
and its helpers, in Y-up coordinates with USD's ``rightHanded`` winding).

Conventions
-----------
- Z-up stages: the sample scenes place their Y-up data through
  :func:`prtusd.testing.meshes.up_rotation`, so the Z-up variant of a scene
  is its Y-up twin rotated by ``Rx(+90°)``, dome included
  (``xformOp:rotateX = 90``, what ``UsdLuxDomeLight.OrientToStageUpAxis``
  authors), and both render alike.
- :class:`StageBuilder` writes through the USD API (never text templates) and
  exports the root layer as ``.usda`` text: the same calls give the same
  bytes. Asset paths (textures, references, payloads) are authored absolute
  (so the in-memory stage composes) and written relative to the stage's
  folder (``./...``) when they lie below it.
- Matrices passed in are numpy *column-vector* matrices
  (``p_world = M @ [p, 1]``); USD's row-vector ``GfMatrix4d`` is their
  transpose, and the builder converts.
- Dome textures are latlong environments in the UsdLux / OpenEXR
  convention of :mod:`prtusd.shmath.latlong`
  (:func:`prtusd.testing.meshes.sky_image`,
  :func:`prtusd.testing.meshes.write_latlong_exr`).

The builders take a short list of knobs; anything unusual (odd primvars,
broken input for error tests) is easiest to author on ``builder.stage``
directly before :meth:`StageBuilder.save`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade, UsdUtils, Vt

from prtusd.testing.meshes import (
    MeshData,
    box,
    plane,
    rigid,
    rot_y,
    torus,
    up_rotation,
    uv_sphere,
)

#: The defaultPrim and parent of everything the builder writes.
WORLD = "/World"

#: Aperture of the builder's cameras (a 16:9 "36 mm" back), in tenths of a
#: scene unit as UsdGeomCamera wants.
CAMERA_APERTURE = (36.0, 20.25)


# --------------------------------------------------------------------------
# the builder


def _look_at(eye, target, up) -> np.ndarray:
    """(4, 4) column-vector camera-to-world: camera −Z toward target, +Y ≈ up."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, true_up, back, eye
    return m


class StageBuilder:
    """Author a small stage under ``/World`` and export it as ``.usda``.

    Parameters
    ----------
    path : path-like
        Where :meth:`save` writes the stage; relative asset paths are
        relative to its folder.
    up_axis : {"Y", "Z"}
    meters_per_unit : float
    root : str
        The defaultPrim, parent of every prim and of ``Looks`` (an asset file's
        ``/Crate``); :data:`WORLD` by default.
    kind : str, optional
        Model kind of the root (``component`` for an asset, ``assembly``).
    looks : bool
        Define the ``<root>/Looks`` scope (a geometry-only payload layer has none).
    """

    def __init__(self, path: str | os.PathLike, *, up_axis: str = "Y",
                 meters_per_unit: float = 1.0, root: str = WORLD, kind: str | None = None,
                 looks: bool = True) -> None:
        self.path = Path(path).absolute()
        self.up_axis = up_axis
        self.root = root
        self.stage = Usd.Stage.CreateInMemory()
        UsdGeom.SetStageUpAxis(self.stage, up_axis)
        UsdGeom.SetStageMetersPerUnit(self.stage, meters_per_unit)
        world = UsdGeom.Xform.Define(self.stage, root).GetPrim()
        self.stage.SetDefaultPrim(world)
        if kind is not None:
            Usd.ModelAPI(world).SetKind(kind)
        if looks:
            self.stage.DefinePrim(f"{root}/Looks", "Scope")

    # -- helpers
    def asset_path(self, file: str | os.PathLike) -> str:
        """``file`` as the builder authors it: absolute (relative ones are kept).

        Absolute paths let the in-memory stage compose references and
        payloads; :meth:`save` rewrites those below the stage's folder to
        ``./relative`` ones.
        """
        file = Path(file)
        return (file.absolute() if file.is_absolute() else file).as_posix()

    def relative_asset_path(self, asset: str) -> str:
        """``./rel`` for an absolute ``asset`` below the stage's folder, else ``asset``."""
        if not os.path.isabs(asset):
            return asset
        try:
            rel = Path(asset).resolve().relative_to(self.path.parent.resolve())
        except ValueError:
            return asset
        return "./" + rel.as_posix()

    def _child(self, parent: str | None, name: str) -> str:
        return f"{parent or self.root}/{name}"

    def _xform(self, prim, translate=None, rotate_xyz=None, scale=None, transform=None):
        x = UsdGeom.Xformable(prim)
        if transform is not None:
            m = np.asarray(transform, float).T  # column-vector → GfMatrix4d rows
            x.AddTransformOp().Set(Gf.Matrix4d(m.tolist()))
            return
        if translate is not None:
            x.AddTranslateOp().Set(Gf.Vec3d(*map(float, translate)))
        if rotate_xyz is not None:
            x.AddRotateXYZOp().Set(Gf.Vec3f(*map(float, rotate_xyz)))
        if scale is not None:
            s = np.broadcast_to(np.asarray(scale, float), (3,))
            x.AddScaleOp().Set(Gf.Vec3f(*map(float, s)))

    # -- prims
    def xform(self, name: str, *, parent: str | None = None, translate=None, rotate_xyz=None,
              scale=None, transform=None, instanceable: bool = False,
              references: Iterable[tuple[str | os.PathLike | None, str | None]] = (),
              payloads: Iterable[tuple[str | os.PathLike, str | None]] = ()) -> str:
        """An Xform, optionally instanceable, referencing or payloading other prims.

        ``references`` / ``payloads`` are ``(file, prim_path)`` pairs; a
        ``None`` file references ``prim_path`` inside this stage.
        """
        path = self._child(parent, name)
        prim = UsdGeom.Xform.Define(self.stage, path).GetPrim()
        self._xform(prim, translate, rotate_xyz, scale, transform)
        for file, target in references:
            tp = Sdf.Path(target) if target else Sdf.Path()
            if file is None:
                prim.GetReferences().AddInternalReference(tp)
            else:
                prim.GetReferences().AddReference(self.asset_path(file), tp)
        for file, target in payloads:
            prim.GetPayloads().AddPayload(self.asset_path(file), Sdf.Path(target) if target else Sdf.Path())
        if instanceable:
            prim.SetInstanceable(True)
        return path

    def material(self, name: str, *, diffuse_color: Sequence[float] = (0.18, 0.18, 0.18),
                 roughness: float = 0.5, metallic: float = 0.0, ior: float | None = None,
                 opacity: float | None = None, specular_color: Sequence[float] | None = None,
                 diffuse_texture: str | os.PathLike | None = None, st_primvar: str = "st",
                 texture_output: str = "rgb", source_color_space: str | None = None,
                 texture_scale: Sequence[float] | None = None,
                 texture_bias: Sequence[float] | None = None,
                 wrap: str | None = None, texture_fallback: Sequence[float] | None = None) -> str:
        """A UsdPreviewSurface material under ``<root>/Looks``; returns its path.

        ``diffuse_texture`` connects ``diffuseColor`` to a ``UsdUVTexture``
        output ``texture_output`` (rgb, r, g, b or a) reading ``st_primvar``
        through a ``UsdPrimvarReader_float2``; the constant ``diffuse_color``
        is still authored on the input (the reader's fallback when the file
        is missing). ``specular_color`` switches on the specular workflow.
        """
        path = f"{self.root}/Looks/{name}"
        mat = UsdShade.Material.Define(self.stage, path)
        sh = UsdShade.Shader.Define(self.stage, f"{path}/PreviewSurface")
        sh.CreateIdAttr("UsdPreviewSurface")
        dc = sh.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f)
        dc.Set(Gf.Vec3f(*map(float, diffuse_color)))
        sh.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(roughness))
        sh.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(metallic))
        if ior is not None:
            sh.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(float(ior))
        if opacity is not None:
            sh.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
        if specular_color is not None:
            sh.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(1)
            sh.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set(
                Gf.Vec3f(*map(float, specular_color)))
        mat.CreateSurfaceOutput().ConnectToSource(sh.ConnectableAPI(), "surface")
        if diffuse_texture is not None:
            rd = UsdShade.Shader.Define(self.stage, f"{path}/StReader")
            rd.CreateIdAttr("UsdPrimvarReader_float2")
            rd.CreateInput("varname", Sdf.ValueTypeNames.Token).Set(st_primvar)
            tex = UsdShade.Shader.Define(self.stage, f"{path}/DiffuseTexture")
            tex.CreateIdAttr("UsdUVTexture")
            tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(
                Sdf.AssetPath(self.asset_path(diffuse_texture)))
            tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
                rd.ConnectableAPI(), "result")
            if source_color_space is not None:
                tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(source_color_space)
            if wrap is not None:
                tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(wrap)
                tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(wrap)
            for nm, val in (("scale", texture_scale), ("bias", texture_bias),
                            ("fallback", texture_fallback)):
                if val is not None:
                    tex.CreateInput(nm, Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*map(float, val)))
            out_type = Sdf.ValueTypeNames.Float3 if texture_output == "rgb" else Sdf.ValueTypeNames.Float
            tex.CreateOutput(texture_output, out_type)
            dc.ConnectToSource(tex.ConnectableAPI(), texture_output)
        return path

    def mesh(self, name: str, data: MeshData, *, parent: str | None = None,
             material: str | None = None, translate=None, rotate_xyz=None, scale=None,
             transform=None, orientation: str | None = None, double_sided: bool = False,
             display_color: Sequence[float] | None = None, purpose: str | None = None,
             visible: bool = True,
             subsets: Sequence[tuple[str, Sequence[int], str | None]] = ()) -> str:
        """A UsdGeomMesh from ``data``; returns its path.

        ``subsets`` are ``(name, face_indices, material_path)`` GeomSubsets of
        family ``materialBind`` (``material_path`` None: no binding).
        """
        path = self._child(parent, name)
        m = UsdGeom.Mesh.Define(self.stage, path)
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(data.points, np.float32)))
        m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(data.face_vertex_counts, np.int32)))
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(data.face_vertex_indices, np.int32)))
        m.CreateSubdivisionSchemeAttr(data.subdivision_scheme)
        pts = np.asarray(data.points, float)
        lo, hi = pts.min(0), pts.max(0)
        m.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
        if orientation is not None:
            m.CreateOrientationAttr(orientation)
        if double_sided:
            m.CreateDoubleSidedAttr(True)
        pv = UsdGeom.PrimvarsAPI(m)
        if data.normals is not None:
            n = pv.CreatePrimvar("normals", Sdf.ValueTypeNames.Normal3fArray, data.normals_interpolation)
            n.Set(Vt.Vec3fArray.FromNumpy(np.asarray(data.normals, np.float32)))
        if data.st is not None:
            st = pv.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, data.st_interpolation)
            st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(data.st, np.float32)))
        if display_color is not None:
            m.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(
                Vt.Vec3fArray([Gf.Vec3f(*map(float, display_color))]))
        if purpose is not None:
            m.CreatePurposeAttr(purpose)
        if not visible:
            m.CreateVisibilityAttr(UsdGeom.Tokens.invisible)
        self._xform(m.GetPrim(), translate, rotate_xyz, scale, transform)
        if material is not None:
            api = UsdShade.MaterialBindingAPI.Apply(m.GetPrim())
            api.Bind(UsdShade.Material(self.stage.GetPrimAtPath(material)))
        for sub_name, faces, sub_mat in subsets:
            sub = UsdGeom.Subset.Define(self.stage, f"{path}/{sub_name}")
            sub.CreateElementTypeAttr(UsdGeom.Tokens.face)
            sub.CreateFamilyNameAttr("materialBind")
            sub.CreateIndicesAttr(Vt.IntArray([int(f) for f in faces]))
            if sub_mat is not None:
                api = UsdShade.MaterialBindingAPI.Apply(sub.GetPrim())
                api.Bind(UsdShade.Material(self.stage.GetPrimAtPath(sub_mat)))
        if subsets:
            UsdGeom.Subset.SetFamilyType(m, "materialBind", UsdGeom.Tokens.nonOverlapping)
        return path

    def dome(self, *, name: str = "DomeLight", intensity: float = 1.0, exposure: float = 0.0,
             color: Sequence[float] = (1.0, 1.0, 1.0), texture: str | os.PathLike | None = None,
             texture_format: str | None = None, color_temperature: float | None = None,
             rotate_xyz: Sequence[float] | None = None, pole_axis: str | None = None,
             orient_to_up_axis: bool = True) -> str:
        """A DomeLight (a ``DomeLight_1`` when ``pole_axis`` is given).

        On a Z-up stage a plain DomeLight gets ``xformOp:rotateX = 90``
        (``OrientToStageUpAxis``) unless ``orient_to_up_axis`` is False;
        ``rotate_xyz`` (degrees) is appended after it.
        """
        path = self._child(None, name)
        if pole_axis is None:
            light = UsdLux.DomeLight.Define(self.stage, path)
            if orient_to_up_axis and self.up_axis == "Z":
                light.OrientToStageUpAxis()
        else:
            light = UsdLux.DomeLight_1.Define(self.stage, path)
            light.CreatePoleAxisAttr(pole_axis)
        light.CreateIntensityAttr(float(intensity))
        if exposure:
            light.CreateExposureAttr(float(exposure))
        if tuple(color) != (1.0, 1.0, 1.0):
            light.CreateColorAttr(Gf.Vec3f(*map(float, color)))
        if color_temperature is not None:
            light.CreateEnableColorTemperatureAttr(True)
            light.CreateColorTemperatureAttr(float(color_temperature))
        if texture is not None:
            light.CreateTextureFileAttr(Sdf.AssetPath(self.asset_path(texture)))
            light.CreateTextureFormatAttr(texture_format or "latlong")
        elif texture_format is not None:
            light.CreateTextureFormatAttr(texture_format)
        if rotate_xyz is not None:
            UsdGeom.Xformable(light).AddRotateXYZOp().Set(Gf.Vec3f(*map(float, rotate_xyz)))
        return path

    def distant(self, *, name: str = "Sun", intensity: float = 1.0, exposure: float = 0.0,
                color: Sequence[float] = (1.0, 1.0, 1.0), angle: float = 0.53, normalize: bool = False,
                direction: Sequence[float] = (0.0, 0.0, 1.0), color_temperature: float | None = None,
                **inputs) -> str:
        """A DistantLight whose source lies toward the world ``direction`` (its +Z turned onto it).

        ``inputs`` are further ``inputs:`` floats/bools by name (``diffuse``, ``specular``, …).
        """
        path = self._child(None, name)
        light = UsdLux.DistantLight.Define(self.stage, path)
        light.CreateIntensityAttr(float(intensity))
        light.CreateAngleAttr(float(angle))
        if exposure:
            light.CreateExposureAttr(float(exposure))
        if normalize:
            light.CreateNormalizeAttr(True)
        if tuple(color) != (1.0, 1.0, 1.0):
            light.CreateColorAttr(Gf.Vec3f(*map(float, color)))
        if color_temperature is not None:
            light.CreateEnableColorTemperatureAttr(True)
            light.CreateColorTemperatureAttr(float(color_temperature))
        for key, value in inputs.items():
            kind = Sdf.ValueTypeNames.Bool if isinstance(value, bool) else Sdf.ValueTypeNames.Float
            light.GetPrim().CreateAttribute(f"inputs:{key}", kind).Set(value)
        rot = Gf.Rotation(Gf.Vec3d(0, 0, 1), Gf.Vec3d(*map(float, direction)))
        UsdGeom.Xformable(light).AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(rot.GetQuat())
        return path

    def light(self, kind: str, name: str) -> str:
        """Any other UsdLux light by schema name (``"SphereLight"``, …); defaults only."""
        path = self._child(None, name)
        self.stage.DefinePrim(path, kind)
        return path

    def camera(self, name: str = "Camera", *, eye: Sequence[float], target: Sequence[float],
               up: Sequence[float] | None = None, focal_length: float = 35.0,
               aperture: tuple[float, float] = CAMERA_APERTURE,
               clipping_range: tuple[float, float] = (0.05, 1000.0),
               primary: bool = True) -> str:
        """A perspective camera at ``eye`` looking at ``target``.

        ``up`` defaults to the stage's up axis. ``primary`` records the camera
        in the root layer's ``customLayerData["primaryCamera"]`` (USD core has
        no primary-camera metadata; :func:`prtusd.usd.stage.read_scene` reads it).
        """
        path = self._child(None, name)
        cam = UsdGeom.Camera.Define(self.stage, path)
        upv = up if up is not None else up_rotation(self.up_axis) @ [0.0, 1.0, 0.0]
        self._xform(cam.GetPrim(), transform=_look_at(eye, target, upv))
        cam.CreateFocalLengthAttr(float(focal_length))
        cam.CreateHorizontalApertureAttr(float(aperture[0]))
        cam.CreateVerticalApertureAttr(float(aperture[1]))
        cam.CreateClippingRangeAttr(Gf.Vec2f(*map(float, clipping_range)))
        if primary:
            layer = self.stage.GetRootLayer()
            data = dict(layer.customLayerData)
            data["primaryCamera"] = path
            layer.customLayerData = data
        return path

    def save(self) -> Path:
        """Export the root layer to :attr:`path` (usda text); returns the path.

        Asset paths below the stage's folder become ``./relative``.
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        out = Sdf.Layer.CreateAnonymous(".usda")
        out.TransferContent(self.stage.GetRootLayer())
        UsdUtils.ModifyAssetPaths(out, self.relative_asset_path)
        if not out.Export(str(self.path)):
            raise OSError(f"cannot write {self.path}")
        # A layer with this identifier already open elsewhere would shadow the
        # new file for later Usd.Stage.Open calls: reload it from disk.
        layer = Sdf.Layer.Find(str(self.path))
        if layer is not None:
            layer.Reload(force=True)
        return self.path


# --------------------------------------------------------------------------
# ready-made scenes


def sphere_over_plane(path: str | os.PathLike, *, radius: float = 0.5, height: float = 1.0,
                      half_size: float = 2.0, up_axis: str = "Y",
                      radiance: float | Sequence[float] = 1.0,
                      environment: str | os.PathLike | None = None,
                      sphere_color: Sequence[float] = (0.8, 0.8, 0.8),
                      floor_color: Sequence[float] = (0.8, 0.8, 0.8),
                      roughness: float = 0.5, metallic: float = 0.0,
                      segments: int = 32, rings: int = 16, floor_quad: bool = False,
                      camera: bool = True, meters_per_unit: float = 1.0) -> Path:
    """The paper's test scene: a floating sphere over a 2-triangle floor.

    The floor (``/World/Floor``, half-size ``half_size``) lies in the ground
    plane through the origin; the sphere (``/World/Sphere``, smooth vertex
    normals) has its centre ``height`` above it. Lit by a DomeLight
    (``/World/DomeLight``) of constant radiance ``radiance`` (a scalar is
    the intensity, an RGB triple the colour) or, with ``environment``, that
    latlong EXR scaled by ``radiance``. The Z-up variant is the Y-up one
    rotated by :func:`up_rotation` (dome included). A camera
    ``/World/Camera`` looks at the sphere from the +z side (Y-up layout).
    """
    R = up_rotation(up_axis)
    b = StageBuilder(path, up_axis=up_axis, meters_per_unit=meters_per_unit)
    floor_mat = b.material("FloorMat", diffuse_color=floor_color, roughness=roughness,
                           metallic=0.0)
    sphere_mat = b.material("SphereMat", diffuse_color=sphere_color, roughness=roughness,
                            metallic=metallic)
    b.mesh("Floor", plane(half_size, up_axis=up_axis, quad=floor_quad), material=floor_mat)
    b.mesh("Sphere", uv_sphere(radius, segments=segments, rings=rings).transformed(R),
           material=sphere_mat, translate=R @ [0.0, height, 0.0])
    if np.ndim(radiance) == 0:
        b.dome(intensity=float(radiance), texture=environment)
    else:
        b.dome(color=radiance, texture=environment)
    if camera:
        target = np.array([0.0, 0.5 * height, 0.0])
        eye = target + np.array([0.0, 1.2, 2.0]) * (1.4 * half_size)
        b.camera(eye=R @ eye, target=R @ target)
    return b.save()


def demo(path: str | os.PathLike, *, up_axis: str = "Y",
         environment: str | os.PathLike | None = None) -> Path:
    """The bundled sample: the setup of the paper's figures.

    A floating sphere, a box standing on the floor and a torus lying on it,
    over a 2-triangle ground plane (half-size 3), under a DomeLight with the
    latlong ``environment``, seen by ``/World/Camera`` (the primary camera).
    """
    R = up_rotation(up_axis)
    b = StageBuilder(path, up_axis=up_axis, meters_per_unit=1.0)
    m_floor = b.material("Floor", diffuse_color=(0.6, 0.6, 0.6), roughness=0.9)
    m_sphere = b.material("Sphere", diffuse_color=(0.8, 0.25, 0.2), roughness=0.35)
    m_box = b.material("Box", diffuse_color=(0.2, 0.35, 0.75), roughness=0.6)
    m_torus = b.material("Torus", diffuse_color=(0.95, 0.75, 0.35), roughness=0.3, metallic=1.0)
    b.mesh("Ground", plane(3.0, up_axis=up_axis), material=m_floor)
    b.mesh("Sphere", uv_sphere(0.5, segments=24, rings=12).transformed(R), material=m_sphere,
           translate=R @ [-0.8, 0.9, 0.0])
    b.mesh("Box", box(0.35), material=m_box,
           transform=rigid(R @ rot_y(30.0), R @ [0.8, 0.35, -0.4]))
    b.mesh("Torus", torus(0.4, 0.15, segments=20, sides=10).transformed(R), material=m_torus,
           translate=R @ [0.5, 0.15, 0.9])
    b.dome(intensity=1.0, texture=environment)
    b.camera(eye=R @ [0.0, 2.2, 5.0], target=R @ [0.0, 0.45, 0.0])
    return b.save()


# --------------------------------------------------------------------------
# a set built from a production-shaped asset

#: Root prim (defaultPrim, kind ``component``) of the crate asset and its payload layer.
CRATE = "/Crate"

#: Variants of the crate's ``look`` variant set: the material each binds to ``Geom/Body``.
CRATE_LOOKS = {"wood": (0.55, 0.36, 0.2), "painted": (0.15, 0.5, 0.45)}

#: The bundled set's copies of the crate: (name, translate, rotateXYZ degrees, instanceable, look or
#: None for the asset's default ``wood``). The wood instances share one prototype, the painted one
#: has its own, so the set has 2 prototypes.
SET_COPIES = (
    ("Crate_1", (-1.5, 0.0, 0.5), (0.0, 0.0, 0.0), True, None),
    ("Crate_2", (-0.1, 0.0, -0.9), (0.0, 35.0, 0.0), True, None),
    ("Crate_3", (1.4, 0.0, 0.4), (0.0, -60.0, 0.0), True, "painted"),
    ("Crate_4", (0.2, 0.0, 1.3), (0.0, 90.0, 0.0), False, None),
    ("Crate_5", (1.5, 0.0, -1.1), (0.0, 150.0, 0.0), False, "painted"),
)


def crate_asset(path: str | os.PathLike, *, payload: str | os.PathLike | None = None) -> Path:
    """An asset file shaped like production assets: kind, payload, variant set.

    ``path`` gets ``/Crate`` (the defaultPrim, kind ``component``) with its
    materials under ``/Crate/Looks``, a **payload** on ``payload`` (default
    ``<stem>_payload.usda`` beside it) holding the geometry ``/Crate/Geom/Body``
    (a 0.7 × 0.6 × 0.7 box standing on y = 0) and ``/Crate/Geom/Knob`` (a
    small sphere off-centre on its top, so rotations show), and a **variant
    set** ``look`` (:data:`CRATE_LOOKS`, selection ``wood``) whose variants
    bind ``Body`` to another material. Returns ``path``.
    """
    path = Path(path).absolute()
    payload = Path(payload).absolute() if payload is not None else path.with_name(f"{path.stem}_payload.usda")
    g = StageBuilder(payload, root=CRATE, looks=False)
    geom = g.xform("Geom")
    g.mesh("Body", box((0.35, 0.3, 0.35)), parent=geom, translate=(0.0, 0.3, 0.0))
    g.mesh("Knob", uv_sphere(0.12, segments=10, rings=5), parent=geom, translate=(0.17, 0.64, 0.12))
    g.save()
    b = StageBuilder(path, root=CRATE, kind="component")
    looks = {name: b.material(name.capitalize(), diffuse_color=c, roughness=0.7)
             for name, c in CRATE_LOOKS.items()}
    metal = b.material("Metal", diffuse_color=(0.9, 0.8, 0.55), roughness=0.3, metallic=1.0)
    root = b.stage.GetPrimAtPath(CRATE)
    root.GetPayloads().AddPayload(b.asset_path(payload), Sdf.Path(CRATE))
    knob = b.stage.GetPrimAtPath(f"{CRATE}/Geom/Knob")
    UsdShade.MaterialBindingAPI.Apply(knob).Bind(UsdShade.Material(b.stage.GetPrimAtPath(metal)))
    vset = root.GetVariantSets().AddVariantSet("look")
    for name, material in looks.items():
        vset.AddVariant(name)
        vset.SetVariantSelection(name)
        with vset.GetVariantEditContext():
            body = b.stage.OverridePrim(f"{CRATE}/Geom/Body")
            UsdShade.MaterialBindingAPI.Apply(body).Bind(UsdShade.Material(b.stage.GetPrimAtPath(material)))
    vset.SetVariantSelection("wood")
    return b.save()


def crate_set(path: str | os.PathLike, *, asset: str | os.PathLike,
              environment: str | os.PathLike | None = None) -> Path:
    """A set referencing the :func:`crate_asset` file ``asset`` once per :data:`SET_COPIES` entry.

    ``/World`` (kind ``assembly``) holds ``/World/Floor`` (a 2-triangle
    plane, half-size 3), the copies ``/World/Crate_N`` (each a reference to
    the asset's defaultPrim with its own translation and rotation; some
    ``instanceable``, some with the ``painted`` look selected), a DomeLight with the latlong
    ``environment`` and the primary camera ``/World/Camera``. Y-up.
    """
    b = StageBuilder(path, kind="assembly")
    floor = b.material("Floor", diffuse_color=(0.6, 0.6, 0.6), roughness=0.9)
    b.mesh("Floor", plane(3.0), material=floor)
    for name, translate, rotate, instanceable, look in SET_COPIES:
        prim = b.stage.GetPrimAtPath(b.xform(name, translate=translate, rotate_xyz=rotate,
                                             instanceable=instanceable, references=[(asset, None)]))
        if look is not None:
            prim.GetVariantSets().GetVariantSet("look").SetVariantSelection(look)
    b.dome(intensity=1.0, texture=environment)
    b.camera(eye=(0.0, 2.6, 5.0), target=(0.0, 0.35, 0.0))
    return b.save()
