"""``bake --preview``: per baked prim, its diffuse look under the bake-time lights as a texture any viewer shows.

Per texel of a baked prim (the T0 texture's size, its G-buffer), the
outgoing diffuse radiance of ``prtusd render --method diffuse --sun prt``
(every light of the set in SH, suns as their exact caps; the default
``--sun auto`` draws small suns sharp, by shadow map, which a baked look
cannot hold):

    Lo = albedo · (Σ_i L'_i T_i + s · √(4π) · T1_00) / π

with ``L' = D(Rᵀ) L`` the light set's SH rotated into the prim's frame (an
object-frame record), T the texel's T0 (an analytic prim: the unshadowed
clamped cosine about its normal), the T1 term where a T1 texture is baked
(stored per unit light scale ``s``), and the albedo of the texel's material
(its constant ``diffuseColor``, or its ``UsdUVTexture`` at the texel's
``st``). Texels outside the charts are filled by dilation
(:func:`prtusd.geometry.gbuffer.dilate`), so a viewer's bilinear filter at
chart edges reads the look. The EXR (half, or float above :data:`HALF_LIMIT`; RGB ``R G B``, content-named
``<stem>.preview.<digest>.exr`` in OUT's folder) joins the bake's other
outputs: written to a temporary, renamed with them at the commit, listed in
the bake record (``previews``) and removed when no bake names it any more.
The material is :mod:`prtusd.usd.preview`'s.

What gets none: prims without a baked T0 texture or analytic record in OUT
(unbaked, missing), and asset-scope prims and instances a stage-scope bake
kept (their one prt layer serves copies in every orientation, so one look
cannot be right for all; viewers show their original material).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from prtusd.bake.work import BakePlan
from prtusd.core.output import OutputSet
from prtusd.geometry.gbuffer import dilate
from prtusd.shmath import zonal
from prtusd.shmath.lighting import light_coefficients
from prtusd.shmath.shrotation import rotate_coefficients
from prtusd.store import provenance
from prtusd.store.images import write_image
from prtusd.store.record import texture_name
from prtusd.store.textures import read_sh_texture
from prtusd.usd import material as materials
from prtusd.usd import mattable
from prtusd.usd import schema
from prtusd.usd.overlay import Overlay, make_editable
from prtusd.usd.preview import author_preview
from prtusd.usd.xform import prim_frame

#: The texture kind of a preview in its file name.
PREVIEW_KIND = "preview"
SQRT_4PI = math.sqrt(4.0 * math.pi)


def _texture(plan: BakePlan, written: dict, g: int, kind: str, rec: dict, key: str):
    got = written.get((g, kind))
    if got is not None and got.get("temp") is not None:
        path = Path(got["temp"]) if Path(got["temp"]).is_file() else Path(got["file"])
    elif rec.get(key):
        path = plan.out.parent / rec[key]
    else:
        return None
    return read_sh_texture(path, expect_kind=kind)


def _albedo(plan: BakePlan, mesh, gbuf, table) -> np.ndarray:
    """(R, R, 3) albedo of each texel's material (module docs)."""
    tri = np.where(gbuf.mask, gbuf.triangle, 0)
    mat = np.asarray(mesh.face_material, np.int64)[np.asarray(mesh.tri_face, np.int64)[tri]]
    albedo = table.albedo[mat].copy()
    for index, (tex, texels) in table.textures.items():
        sel = gbuf.mask & (mat == index)
        st = mesh.primvars.get(tex.st_primvar)
        if not sel.any() or st is None:
            continue
        corners = np.asarray(mesh.triangles, np.int64)[gbuf.triangle[sel]]
        at = (gbuf.bary[sel][..., None] * np.asarray(st, np.float64)[corners]).sum(axis=1)
        albedo[sel] = materials.sample_albedo(texels, tex, at)
    return albedo


def preview_image(plan: BakePlan, w, rec: dict, written: dict, light: np.ndarray, table) -> np.ndarray:
    """(R, R, 3) float32 outgoing diffuse radiance of ``w``'s texels (module docs)."""
    t0 = _texture(plan, written, w.g, "transfer", rec, "file")
    gbuf = plan.gbuffer(w.g)
    rotation = (prim_frame(np.asarray(w.mesh.local_to_world, np.float64)[:3, :3])[0]
                if rec.get("frame") == schema.FRAME_OBJECT else np.eye(3))
    if t0 is not None:
        coeffs = np.asarray(t0.data, np.float64)
        k = coeffs.shape[-1]
    else:                                           # analytic: the unshadowed cosine about the normal
        k = int(rec.get("bands") or 1) ** 2
        n = np.asarray(gbuf.normal, np.float64).reshape(-1, 3) @ rotation
        coeffs = zonal.rotate_zonal(zonal.clamped_cosine_zonal(int(math.isqrt(k))), n).reshape(
            gbuf.mask.shape + (k,))
    frame_light = light[:k] if np.allclose(rotation, np.eye(3)) else rotate_coefficients(light[:k], rotation.T)
    irradiance = coeffs @ frame_light                                      # (R, R, 3)
    t1 = _texture(plan, written, w.g, "interreflection", rec, "interreflection_file")
    if t1 is not None:
        scale = np.broadcast_to(np.asarray(plan.scene.lights.scale, np.float64), (3,))   # T1's unit
        irradiance = irradiance + scale * SQRT_4PI * np.asarray(t1.data, np.float64)[..., 0, :]
    look = np.maximum(_albedo(plan, w.mesh, gbuf, table) * irradiance / math.pi, 0.0)
    look = np.where(gbuf.mask[..., None], look, 0.0)
    filled, _mask = dilate(look, gbuf.mask)
    return np.asarray(filled, np.float32)


#: Largest radiance a half-float look holds (half's maximum is 65504); brighter looks are written as float.
HALF_LIMIT = 6.0e4


def preview_inputs(scene) -> dict[str, str]:
    """What every look of ``scene`` depends on besides its prim's textures and its orientation
    (:func:`preview_frame`): the lights' distribution, every light's scale (a look holds absolute radiance,
    unlike T1) and the materials (:mod:`prtusd.store.provenance`)."""
    scales = [np.broadcast_to(np.asarray(one.scale, np.float64), (3,)) for one in scene.lights.lights]
    return {"light": provenance.light_distribution_hash(scene.lights),
            "scale": provenance.digest("preview-scale", *scales)[:16],
            "materials": provenance.materials_hash(scene)}


def preview_frame(scene, mesh) -> str:
    """The lights' orientation relative to ``mesh`` (:func:`prtusd.store.lighthash.light_frame_hash`): a
    look is baked for it, so turning the prim (or a group of prims together) makes it stale."""
    return provenance.light_frame_hash(scene.lights, mesh)


def author_previews(plan: BakePlan, overlay: Overlay, outputs: OutputSet, written: dict,
                    records: dict[int, dict]) -> dict[str, dict]:
    """Write every baked prim's look and author its preview material in ``overlay`` (module docs).

    Returns ``{prim path: {"path": relative to OUT's folder, "bytes"}}`` for the bake record.
    """
    if not records or plan.settings.scope != "stage":
        return {}
    bands = max(int(rec.get("bands") or 1) for rec in records.values())
    light = light_coefficients(plan.scene.lights, bands)          # every light of the set, suns as SH caps
    table = mattable.material_table(plan.scene.materials, plan.report)
    made_from = preview_inputs(plan.scene)
    done = {}
    for w in plan.work:
        rec = records.get(w.g)
        if rec is None or w.uv is None:
            continue
        image = preview_image(plan, w, rec, written, light, table)
        temp = outputs.temp(plan.folder / texture_name(w.path, PREVIEW_KIND))
        write_image(temp, image, "color", half=float(np.max(image, initial=0.0)) <= HALF_LIMIT)
        data = temp.read_bytes()
        final = plan.folder / texture_name(w.path, PREVIEW_KIND, provenance.bytes_digest(data))
        if final.is_file() and final.read_bytes() == data:
            outputs.drop(temp)
        else:
            outputs.retarget(temp, final)
        asset = f"./{plan.folder.name}/{final.name}"
        make_editable(overlay, w.path)
        author_preview(overlay.stage, w.path, asset, rec["uv_primvar"], {
            **made_from, "prim": w.path, "frame": preview_frame(plan.scene, w.mesh),
            "transfer": rec.get("input_hash", ""), "interreflection": rec.get("interreflection_input_hash", "")})
        done[w.path] = {"path": asset, "bytes": len(data)}
    return done
