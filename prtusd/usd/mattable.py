"""The per-material table of vectorized CPU shading: constants and textures of every material input.

:func:`material_table` reads each material's textures once (:func:`prtusd.usd.material.load_albedo_texture`,
one load per file and colour space) and packs a :class:`MaterialTable`;
:meth:`MaterialTable.values` evaluates an input (albedo, roughness, metallic, opacity, emission) at
points with their ``st``, the textures where read, the constants elsewhere. The bake's T1, the
reference and the tracer's cutouts (:mod:`prtusd.geometry.raytrace`) call it, so they sample every
input the same way the renderer does (docs/materials.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from prtusd.core.progress import ensure
from prtusd.shmath.brdf import effective_metallic, fresnel_f0_dielectric
from prtusd.usd.material import load_albedo_texture, sample_input


@dataclass
class MaterialTable:
    """Per-material arrays for vectorized shading (index = ``Scene.materials`` index).

    ``albedo`` (m, 3) constant diffuseColor, ``f0`` (m, 3) dielectric F0,
    ``metallic`` (m,) effective metallic, ``textures`` {index: (UVTexture,
    (H, W, 4) texels)} for readable diffuseColor textures; ``roughness``,
    ``opacity``, ``threshold`` (m,) and ``emission`` (m, 3) the constants,
    ``inputs`` {index: {input: (UVTexture, texels)}} the other readable
    textures, ``specular`` (m,) bool the specular workflow (metallic 0). An
    empty material list gives one 0.18-grey dielectric entry.
    """

    albedo: np.ndarray
    f0: np.ndarray
    metallic: np.ndarray
    textures: dict
    roughness: np.ndarray = None
    opacity: np.ndarray = None
    threshold: np.ndarray = None
    emission: np.ndarray = None
    specular: np.ndarray = None
    inputs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        m = len(self.metallic)
        for name, value in (("roughness", 0.5), ("opacity", 1.0), ("threshold", 0.0)):
            if getattr(self, name) is None:
                setattr(self, name, np.full(m, value))
        if self.emission is None:
            self.emission = np.zeros((m, 3))
        if self.specular is None:
            self.specular = np.zeros(m, bool)

    def textured(self, index: int) -> bool:
        """Does material ``index`` read any texture?"""
        return index in self.textures or bool(self.inputs.get(index))

    def values(self, mat: np.ndarray, st: np.ndarray, name: str) -> np.ndarray:
        """Input ``name`` (albedo, roughness, metallic, opacity, emission) at points of materials ``mat``
        (N,) with their materials' ``st`` (N, 2): the constants, textures where read."""
        const = {"albedo": self.albedo, "roughness": self.roughness, "metallic": self.metallic,
                 "opacity": self.opacity, "emission": self.emission}[name]
        out = np.array(const[mat], np.float64)
        key = {"albedo": None, "emission": "emissiveColor"}.get(name, name)
        for mi in np.unique(mat):
            mi = int(mi)
            found = self.textures.get(mi) if key is None else self.inputs.get(mi, {}).get(key)
            if found is None:
                continue
            sel = mat == mi
            got = sample_input(found[1], found[0], st[sel], 1 if out.ndim == 1 else 3)
            if name == "metallic":
                got = 0.0 if self.specular[mi] else np.clip(got, 0.0, 1.0)
            out[sel] = got
        return out

    def normals(self, mat: np.ndarray, st: np.ndarray) -> np.ndarray | None:
        """(N, 3) tangent-space normals of normal-mapped materials ((0, 0, 1) elsewhere), None if none."""
        if not any("normal" in v for v in self.inputs.values()):
            return None
        out = np.tile([0.0, 0.0, 1.0], (len(mat), 1))
        for mi, found in self.inputs.items():
            if "normal" in found:
                sel = mat == mi
                if sel.any():
                    out[sel] = sample_input(found["normal"][1], found["normal"][0], st[sel], 3)
        return out


def material_table(materials, report=None, *, fallback: str = "using its constant diffuseColor") -> MaterialTable:
    """The :class:`MaterialTable` of ``materials``; unreadable textures are warned about."""
    report = ensure(report)
    materials = list(materials or [])
    m = max(len(materials), 1)
    table = MaterialTable(np.full((m, 3), 0.18), np.full((m, 3), 0.04), np.zeros(m), {})
    loaded: dict = {}

    def load(tex):
        key = (tex.file, tex.source_color_space)
        if key not in loaded:
            loaded[key] = load_albedo_texture(tex)
        return loaded[key]

    for i, mat in enumerate(materials):
        table.albedo[i] = np.broadcast_to(np.asarray(mat.diffuse_color, np.float64), (3,))
        table.f0[i] = fresnel_f0_dielectric(mat)
        table.metallic[i] = effective_metallic(mat)
        table.roughness[i] = float(mat.roughness)
        table.opacity[i] = float(mat.opacity)
        table.threshold[i] = float(getattr(mat, "opacity_threshold", 0.0))
        table.emission[i] = np.broadcast_to(np.asarray(getattr(mat, "emissive_color", 0.0), np.float64), (3,))
        table.specular[i] = bool(mat.use_specular_workflow)
        tex = mat.diffuse_texture
        if tex is not None:
            texels = load(tex)
            if texels is None:
                report.warn(f"material {mat.path}: cannot read diffuseColor texture {tex.file}; {fallback}.")
            else:
                table.textures[i] = (tex, texels)
        for name, tex in getattr(mat, "textures", {}).items():
            texels = load(tex)
            if texels is None:
                report.warn(f"material {mat.path}: cannot read {name} texture {tex.file}; using its fallback.")
            else:
                table.inputs.setdefault(i, {})[name] = (tex, texels)
    return table
