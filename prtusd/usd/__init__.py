"""The one door from USD into the pipeline and back: stage → plain scene data, overlay ← bake.

Reading is split by concern and assembled by :mod:`.stage`
(:func:`~prtusd.usd.stage.open_stage`, :func:`~prtusd.usd.stage.read_scene`,
the :class:`~prtusd.usd.stage.Scene` dataclass and the reading contract):
:mod:`.xform` turns ``GfMatrix4d`` into column-vector numpy matrices,
:mod:`.mesh` reads meshes (corners, fan triangles, world normals, UV
primvars), :mod:`.material` UsdPreviewSurface inputs, their diffuseColor
textures and the per-material table, :mod:`.light` the DomeLight (or the
default environment), :mod:`.lights` the DistantLight and the scene's light
set (:mod:`.luxinputs` the inputs every light has), :mod:`.camera` cameras, the view and projection
matrices and which camera a render uses, and :mod:`.primvars` inspects an
authored UV primvar against its topology. :mod:`.plugin` locates and
registers the schema plugin (and says why USD does not know it). Writing:
:mod:`.schema` (``PrtTransferAPI``: authoring and reading its records) and :mod:`.overlay` (the new layer of ``over`` prims that ``prtusd
uv`` and ``prtusd bake`` write). The layers above read a scene as the plain
arrays of these dataclasses. It may import :mod:`prtusd.shmath` and
:mod:`prtusd.core` only.
"""
