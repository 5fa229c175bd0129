"""Applying the per-prim policy: a traced prim's decisions, their reasons, and its texture written.

:mod:`prtusd.bake.choices` holds the rules as pure functions over arrays;
this module applies them to a :class:`~prtusd.bake.work.BakePlan`'s prims once
their texels are all traced (the :class:`~prtusd.bake.executor.Assembler`
calls it from its writer thread):

- :func:`bake_light` — the light every decision is judged with, once per
  plan: the light set at bake time at the trace bands, with and without its scale
  (T1 is stored per unit scale), and its :func:`light_description` (the dome's
  texture as authored and its content hash, never a resolved path; the suns).
- :func:`decide_transfer` — a prim's T0: ``samples`` (mean rays, share of
  the cap saved), ``mode`` (``analytic`` when no coefficient departs from the
  unshadowed cosine by more than :func:`analytic_tolerance`), ``bands``
  (forced, or :func:`prtusd.bake.choices.choose_bands` with the heaviest band
  weights of the prim's materials) and the coefficients to store.
- :func:`decide_interreflection` — a prim's T1, cut to its T0's bands, or
  dropped when its share of the unshadowed direct light (measured against
  the unit light) stays under ``band_error`` and analytic prims are on.
- :func:`store_texture` — dilation (:data:`prtusd.bake.settings.DILATE_TEXELS`
  rings), the precision choice (:func:`prtusd.bake.choices.choose_precision`,
  float where half would overflow) and the EXR write.

Every decision is a JSON-able entry ``{"value", "reason", figures…}`` as
``prt:bake:decisions`` records it (docs/conventions.md, "Per-prim
decisions"); decisions are outputs of the bake, not inputs of its hashes.
"""

from __future__ import annotations

import os
import time

import numpy as np
from pxr import Usd

from prtusd.bake import choices, transfer
from prtusd.bake.settings import DILATE_TEXELS, BakeSettings
from prtusd.bake.work import BakePlan
from prtusd.core.progress import Reporter
from prtusd.geometry import gbuffer
from prtusd.shmath import lighting, sh
from prtusd.store import provenance, textures

# --------------------------------------------------------------------------
# light


def light_description(dome, asset: str | None = None) -> dict:
    """What light a decision assumed, for the layer's record.

    ``asset`` is the dome's ``inputs:texture:file`` as the stage authors it
    (:func:`authored_texture`); without it the file's name stands for it. No
    resolved path enters the description, so the same bake from another
    folder records the same bytes; the file is identified by its content.

    Returns
    -------
    dict
        ``{"kind": "dome", "path", "texture": the authored asset path or None,
        "textureHash": the first 16 hex digits of the SHA-256 of its bytes (with
        a texture), "scale": [r, g, b], "text"}`` for an authored DomeLight,
        ``{"kind": "constant", "path": None, "texture": None, "scale", "text"}``
        for the default environment (no dome on the stage: constant radiance
        ``scale``).
    """
    scale = [float(s) for s in np.broadcast_to(np.asarray(dome.scale, dtype=np.float64), (3,))]
    grey = scale[0] == scale[1] == scale[2]
    amount = f"{scale[0]:g}" if grey else "(" + ", ".join(f"{s:g}" for s in scale) + ")"
    if getattr(dome, "is_default", False):
        return {"kind": "constant", "path": None, "texture": None, "scale": scale,
                "text": f"no DomeLight: the default constant environment of radiance {amount}"}
    file = dome.texture_file if dome.image is not None else None
    texture = (asset or os.path.basename(file)) if file else None
    what = f"latlong {texture}" if texture else ("its image" if dome.image is not None else "constant radiance")
    found = {"kind": "dome", "path": dome.path, "texture": texture, "scale": scale,
             "text": f"DomeLight {dome.path}: {what} times {amount}"}
    digest = provenance.file_digest(file) if file else "missing"
    if digest != "missing":
        found["textureHash"] = digest[:16]
    return found


def authored_texture(stage, dome_path: str | None, time: float | None) -> str | None:
    """The dome's ``inputs:texture:file`` asset path as authored (not resolved), None when unauthored."""
    prim = stage.GetPrimAtPath(dome_path) if stage is not None and dome_path else None
    attr = prim.GetAttribute("inputs:texture:file") if prim else None
    value = attr.Get(Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))) if attr else None
    return value.path if value is not None and value.path else None


# ----------------------------------------------------------------- per-prim decisions

def bake_light(plan: BakePlan) -> dict:
    """The light the decisions assume (the stage's dome at bake time), once per plan.

    ``{"sh": (k, 3) world-space SH at the trace bands, scale applied, "unit": the same without the
    dome's scale (what T1 is stored against), "description": dict}``.
    """
    cached = plan.light
    if cached is None:
        lights, dome = plan.scene.lights, plan.scene.dome
        cached = {"sh": lighting.light_coefficients(lights, plan.settings.trace_bands()),
                  "unit": lighting.light_coefficients(lights, plan.settings.trace_bands(), unit=True),
                  "description": _with_suns(light_description(
                      dome, authored_texture(plan.stage, dome.path, plan.settings.time)), lights)}
        plan.light = cached
    return cached


def _with_suns(found: dict, lights) -> dict:
    """The dome's description with every sun of the set added (``"suns"``, and the text); only suns: theirs."""
    suns = [{"path": s.path, "angle": float(s.angle_deg), "normalize": bool(s.normalize),
             "illuminance": [float(v) for v in s.illuminance()]} for s in lights.distant]
    if not suns:
        return found
    text = "; ".join(f"DistantLight {s['path']}: angle {s['angle']:g}°, illuminance "
                     f"{max(s['illuminance']):g}" for s in suns)
    if not lights.domes:
        return {"kind": "distant", "path": suns[0]["path"], "texture": None, "scale": found["scale"],
                "suns": suns, "text": text}
    return {**found, "suns": suns, "text": f"{found['text']}; {text}"}


def _band_weights(plan: BakePlan, w, light: dict) -> np.ndarray:
    """Per band, the largest weight among the materials ``w`` is bound to (:func:`prtusd.bake.choices.band_weights`)."""
    b = plan.settings.trace_bands()
    mats = plan.scene.materials
    used = np.unique(np.asarray(w.mesh.face_material)) if len(w.mesh.face_material) else np.array([-1])
    # T0 is in the prim's frame: weigh it against the light rotated into that frame (L(R ω)).
    frame = transfer.prim_rotation(provenance.mesh_frame(w.mesh)[0])
    sh_light = light["sh"] if frame is None else sh.rotation_matrix(frame.T, b) @ light["sh"]
    weights = [choices.band_weights(mats[int(i)] if 0 <= int(i) < len(mats) else None, sh_light, b)
               for i in used]
    return np.max(np.stack(weights), axis=0)


def decide_transfer(plan: BakePlan, w, img: np.ndarray, light: dict, *, analytic: bool = True) -> dict:
    """Mode, bands and samples of one prim's T0 from its traced texels (``img``: (R², k + B + 1)).

    ``analytic`` False (a two-sided mesh, whose back side needs its texture) keeps the texture mode.

    Returns ``{"mode", "bands", "precision", "decisions", "rays", "data"}``
    with ``data`` the (R², bands²) coefficients to store, None when analytic.
    """
    s = plan.settings
    b = s.trace_bands()
    coeffs, noise, rays = transfer.split_tile(img, b)
    covered = plan.covered(w.g)
    cov_coeffs, cov_noise, cov_rays = coeffs[covered], noise[covered], rays[covered]
    decisions = {}
    mean = float(cov_rays.mean()) if len(covered) else 0.0
    total = int(cov_rays.sum())
    saved = 1.0 - mean / s.samples if s.samples else 0.0
    if s.tolerance:
        reason = (f"{mean:.1f} rays per texel on average (cap {s.samples}): texels stop once every coefficient's "
                  f"standard error is under {s.tolerance:g}; {saved:.0%} of the cap's rays saved")
    else:
        reason = f"fixed: {s.samples} rays per texel (--tolerance 0)"
    decisions["samples"] = {"value": round(mean, 3), "cap": int(s.samples), "tolerance": float(s.tolerance),
                            "saved": round(saved, 4), "rays": total, "reason": reason}
    mode = "texture"
    if s.analytic and analytic and len(covered):
        normals = plan.gbuffer(w.g).normal.reshape(-1, 3)[covered]
        frame = transfer.prim_rotation(provenance.mesh_frame(w.mesh)[0])
        normals = normals if frame is None else normals.astype(np.float64) @ frame   # Rᵀn: T0's frame
        dev = float(choices.unshadowed_deviation(cov_coeffs, normals, b))
        limit = analytic_tolerance(s)
        if dev <= limit:
            mode = "analytic"
            decisions["mode"] = {"value": mode, "deviation": dev, "tolerance": limit,
                                 "reason": f"nothing occludes it: its transfer is the unshadowed clamped cosine "
                                           f"within {dev:.2g} ≤ {limit:g} everywhere; no texture, the renderer "
                                           "evaluates it from the normal"}
        else:
            decisions["mode"] = {"value": mode, "deviation": dev, "tolerance": limit,
                                 "reason": f"occluded: its transfer departs from the unshadowed cosine by up to "
                                           f"{dev:.3g} (> {limit:g})"}
    else:
        decisions["mode"] = {"value": mode, "reason": "analytic prims off (--no-analytic)" if not s.analytic
                             else "two-sided: its back faces have a T0 of their own" if not analytic
                             else "no covered texel"}
    if s.bands:
        bands = int(s.bands)
        decisions["bands"] = {"value": bands, "light": light["description"], "reason": f"forced (--bands {bands})"}
    elif not len(covered):
        bands = 1
        decisions["bands"] = {"value": bands, "light": light["description"], "reason": "no covered texel"}
    else:
        choice = choices.choose_bands(cov_coeffs, cov_noise, _band_weights(plan, w, light), target=s.band_error,
                                       max_bands=b)
        bands = int(choice.bands)
        decisions["bands"] = {"value": bands, "max": b, "target": float(s.band_error),
                              "light": light["description"], "reason": choice.reason}
        below = choice.errors.get(bands - 1)
        if bands == b and below is not None and below > s.band_error:
            # At the cap: the bands beyond it were not traced, so its own error is not measured.
            decisions["bands"].update(capped=True, errorBelowCap=float(below))
        else:
            decisions["bands"]["error"] = float(choice.error)
    data = None if mode == "analytic" else np.ascontiguousarray(coeffs[:, :bands * bands])
    return {"mode": mode, "bands": bands, "precision": "half" if s.precision == "auto" else s.precision,
            "decisions": decisions, "rays": total, "data": data}


#: Largest coefficient deviation from the unshadowed cosine an analytic prim may have when
#: sampling is fixed (``tolerance`` 0): about what one occluded ray in 256 moves T_00 by (0.0035).
ANALYTIC_TOLERANCE = 0.005


def analytic_tolerance(settings: BakeSettings) -> float:
    """Largest coefficient deviation from the unshadowed cosine an analytic prim may have."""
    return float(settings.tolerance) if settings.tolerance else ANALYTIC_TOLERANCE


def decide_interreflection(plan: BakePlan, w, img: np.ndarray, light: dict, bands: int) -> dict:
    """One prim's T1 cut to its T0's bands, or dropped when its light changes nothing (``data`` None)."""
    s = plan.settings
    k = bands * bands
    data = np.ascontiguousarray(img[:, :k])
    covered = plan.covered(w.g)
    # T1 is stored per unit light scale: measured against the unit light.
    share = float(choices.interreflection_share(data[covered], light["unit"][:k], bands)) if len(covered) else 0.0
    keep = share >= s.band_error or not s.analytic
    reason = (f"secondary light reaches {share:.2%} of the unshadowed direct light "
              f"({'≥' if share >= s.band_error else '<'} the {s.band_error:g} target)")
    if not keep:
        reason += ": it changes nothing, no texture"
    elif share < s.band_error:
        reason += "; kept (--no-analytic stores every texture)"
    decisions = {"interreflection": {"value": bool(keep), "share": share, "target": float(s.band_error),
                                     "reason": reason}}
    return {"mode": "texture", "bands": bands, "precision": "half" if s.precision == "auto" else s.precision,
            "decisions": decisions, "rays": int(len(covered)) * int(s.samples), "data": data if keep else None}


def store_texture(path, data: np.ndarray, mask: np.ndarray, bands: int, kind: str, mode: str, prim: str,
                  report: Reporter, seconds: dict | None = None) -> tuple[str, str]:
    """Dilate and write one SH texture at the precision ``mode`` asks for; (precision, why).

    ``seconds`` (optional) receives the wall seconds of ``dilate``, ``precision`` and ``exr``
    (added to what it holds)."""
    seconds = {} if seconds is None else seconds
    t = [time.perf_counter()]

    def lap(name: str) -> None:
        now = time.perf_counter()
        seconds[name] = seconds.get(name, 0.0) + now - t[0]
        t[0] = now

    data, _ = gbuffer.dilate(data, mask, texels=DILATE_TEXELS)
    lap("dilate")
    precision, why = choices.choose_precision(data, mask, mode)
    if precision == "half" and textures.needs_float(data):
        report.warn(f"{prim}: {kind} values exceed the half-float range; stored as 32-bit float")
        precision, why = "float", "half was asked but values exceed the half-float range"
    lap("precision")
    textures.write_sh_texture_to(path, data, bands=bands, kind=kind, precision=precision, frame="object")
    lap("exr")
    return precision, why
