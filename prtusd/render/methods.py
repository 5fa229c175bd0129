"""TODO: prtusd.render.methods (from prtusd.render.delegate)."""

from __future__ import annotations

METHODS = {"diffuse": 0, "tp": 1, "tpfl": 2}
"""``--method`` → the ``METHOD`` define of glsl/common.glsl."""

IMPLEMENTED_METHODS = ("diffuse", "tp", "tpfl")
SHADINGS = ("fragment", "vertex")
TEXTURE_PRECISIONS = {"float": "f4", "half": "f2"}
BOUNCES = (0, 1)
