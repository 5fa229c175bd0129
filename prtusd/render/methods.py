"""The shading methods of a render, and the other choices a render takes: the one registry.

Each :class:`Method` is one value of ``prtusd render --method``: its name,
the ``METHOD`` value the shaders are compiled with (``glsl/prt.glsl``
switches on it; the ``METHOD_<NAME>`` constants are injected into every
shader from here by :mod:`prtusd.render.shaders`), whether it evaluates the
glossy triple product (and which buffer it reads for it), and the material
model of ``prtusd reference`` a frame of it is compared with (``prtusd
bench``). The CLI's choices, the
delegate, the benchmarks and the tests all read this table.

========  ======  ======  ==================================================
name      define  glossy  shading
========  ======  ======  ==================================================
diffuse   0       no      ``albedo/π · Σ_i L_i T_i``: every material Lambertian
tp        1       yes     the whole expression; the triple product summed over
                          the sparse tripling list per fragment, the light free
tpfl      2       yes     the same expression; the light folded into
                          ``M_jk = Σ_i C_ijk L_i`` on the CPU, ``Tᵀ M ρ`` per fragment
tpfl-     3       yes     TPFL in texture space: ``u_c = M_cᵀ T`` (and the diffuse
texture                   sum) per texel once per light change, ``Σ_k u_k ρ_k`` per
                          fragment (:mod:`prtusd.render.texspace`); per-fragment
                          TPFL where a texture has no single ``u``
========  ======  ======  ==================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from prtusd.core.errors import PrtError


@dataclass(frozen=True)
class Method:
    """One shading method (module docs).

    ``block`` is what it reads at ``BINDING_METHOD_BLOCK``: ``"none"``, the
    ``"tripling"`` storage buffer (TP) or the ``"tpfl"`` matrix block;
    ``glossy`` methods also read every coefficient of T1 (three channels),
    the diffuse one T1_00 alone.
    """

    name: str
    define: int
    glossy: bool
    reference_model: str
    block: str
    summary: str

    @property
    def define_name(self) -> str:
        """The GLSL constant of this method (``METHOD_TPFL``)."""
        return f"METHOD_{self.name.upper().replace('-', '_')}"


#: Every method, in ``--method`` order.
METHODS: tuple[Method, ...] = (
    Method("diffuse", 0, False, "diffuse", "none", "every material as Lambertian albedo/π"),
    Method("tp", 1, True, "full", "tripling", "triple product over the sparse tripling list, per fragment"),
    Method("tpfl", 2, True, "full", "tpfl", "triple product with the light folded in on the CPU (TPFL)"),
    Method("tpfl-texture", 3, True, "full", "tpfl",
           "TPFL in texture space: u = Mᵀ T per texel once per light change, u·ρ per fragment"),
)
#: Their names, for option choices.
METHOD_NAMES: tuple[str, ...] = tuple(m.name for m in METHODS)
#: The glossy ones.
GLOSSY_METHODS: tuple[str, ...] = tuple(m.name for m in METHODS if m.glossy)

LOBES = ("ggx", "phong")
"""``--lobe``: the glossy lobe of tp/tpfl, UsdPreviewSurface's GGX from its SH table or the cosⁿ lobe
about r (``LOBE_GGX``; :mod:`prtusd.render.glossy`)."""
SHADINGS = ("fragment", "vertex")
"""``--shading``: transfer fetched per fragment, or sampled per corner (the classic PRT baseline)."""
TEXTURE_PRECISIONS = {"float": "f4", "half": "f2"}
"""GPU texture formats of the transfer textures."""
BOUNCES = (0, 1)
"""``--bounces``: direct light only, or plus the one-bounce texture T1."""


def by_name(name: str) -> Method:
    """The :class:`Method` called ``name``; PrtError naming the choices otherwise."""
    for m in METHODS:
        if m.name == name:
            return m
    raise PrtError(f"unknown method {name!r}; choose {', '.join(METHOD_NAMES)}")


def shader_constants() -> dict[str, int]:
    """``{"METHOD_DIFFUSE": 0, ...}``: the constants every shader is compiled with."""
    return {m.define_name: m.define for m in METHODS}
